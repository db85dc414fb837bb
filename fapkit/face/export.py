"""Write a head out for other tools: the mesh (GLB, OBJ or PLY with vertex colours, through
trimesh) and its feature points as a fapkit feature-point file (``.fpt``) beside it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceModelError
from .._files import atomic_output

EXPORT_TYPES = {".glb": "glb", ".obj": "obj", ".ply": "ply"}


def export_head(head, path, vertices=None, feature_points=True) -> list:
    """Write ``head`` (neutral, or ``vertices``) to ``path``.

    Parameters
    ----------
    head : HeadModel
    path : str or Path, ending in .glb, .obj or .ply
    vertices : float64 (V, 3), optional
        A deformed pose to write instead of the neutral face (feature points still neutral).
    feature_points : bool
        Also write ``<path stem>.fpt`` (fapkit feature-point file, spec/feature-point-file.md)
        with every feature point's neutral position and vertex index.

    Returns
    -------
    list of Path
        The files written (each atomically).
    """
    import trimesh
    from ..io.fdp import FeaturePointSet, write_feature_points
    path = Path(path)
    kind = EXPORT_TYPES.get(path.suffix.lower())
    if kind is None:
        raise FaceModelError(f"{path}: export writes {', '.join(EXPORT_TYPES)}, not {path.suffix or 'no extension'}")
    verts = head.vertices if vertices is None else np.asarray(vertices, np.float64)
    rgba = np.concatenate([np.clip(np.rint(head.colors * 255), 0, 255),
                           np.full((len(verts), 1), 255)], axis=1).astype(np.uint8)
    mesh = trimesh.Trimesh(verts, head.faces, vertex_colors=rgba, process=False)
    data = mesh.export(file_type=kind)
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_output(path) as f:
        f.write(data)
    written = [path]
    if feature_points:
        fpt = path.with_suffix(".fpt")
        fps = FeaturePointSet.from_points(head.feature_points, vertex_indices=head.fp_vertex,
                                          source=f"{head.name}, exported by fapkit")
        write_feature_points(fps, fpt)
        written.append(fpt)
    return written
