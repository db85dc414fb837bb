"""Bring your own head: any mesh trimesh reads (OBJ, PLY, GLB/GLTF, OFF, STL) plus its feature
points, or a CANDIDE-3 ``.wfm`` file the user has.

The feature points come from a fapkit feature-point file (``.fpt``) or an Xface ``.fdp`` file
(``fapkit.io.fdp.read_fdp`` reads both), a ``FeaturePointSet`` or a plain dict. The head's FAPU
follow from its own points, so the same FAP stream animates a different face unchanged (the
paper's figure 3). fapkit never ships a CANDIDE model (no licence grant); it only reads one.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from .. import spec
from ..errors import DecodeError, FaceModelError, FormatWarning, MissingDependencyError
from .._files import open_source
from .model import HeadModel

MESH_EXTENSIONS = (".obj", ".ply", ".glb", ".gltf", ".off", ".stl")
FP_EXTENSIONS = (".fpt", ".fdp")
#: A feature point given by coordinates is snapped to the nearest vertex; farther than this
#: fraction of ES0 away, a warning says so.
SNAP_WARN_ES0 = 0.05


def read_wfm(path_or_file) -> dict:
    """Read a CANDIDE-3 ``.wfm`` wireframe file.

    The file is text in sections headed by ``# VERTEX LIST:``, ``# FACE LIST:``,
    ``# ANIMATION UNITS LIST:``, ``# SHAPE UNITS LIST:`` (and parameter/texture sections, which
    are skipped); each list starts with its count. Vertices are ``x y z``, faces three 0-based
    indices, and each unit is a count followed by ``vertex dx dy dz`` lines (comment lines
    starting with ``#`` name the unit).

    Returns
    -------
    dict with ``vertices`` float64 (V, 3) (the file's units), ``faces`` int32 (F, 3),
    ``animation_units`` and ``shape_units``: lists of (name, int (k,), float64 (k, 3)).

    Raises
    ------
    DecodeError
        With the line number, when a list is shorter than its count or a number is malformed.
    """
    source = str(path_or_file) if isinstance(path_or_file, (str, os.PathLike)) else getattr(
        path_or_file, "name", "<stream>")
    with open_source(path_or_file) as f:
        data = f.read()
    text = data.decode("utf-8", errors="replace") if isinstance(data, bytes) else data
    lines = text.splitlines()
    sections = {}
    current = None
    for i, ln in enumerate(lines, 1):
        s = ln.strip()
        if s.startswith("#") and s.upper().rstrip(":").endswith(("LIST", "PARAMETERS", "TEXTURE", "END OF FILE")):
            current = s.lstrip("#").strip().rstrip(":").upper()
            sections[current] = []
            continue
        if current is not None:
            sections[current].append((i, ln))
    if "VERTEX LIST" not in sections or "FACE LIST" not in sections:
        raise DecodeError("not a CANDIDE .wfm file: expected '# VERTEX LIST:' and '# FACE LIST:' sections",
                          source=source)

    def data_lines(key):
        return [(i, ln.split("#")[0].split()) for i, ln in sections[key] if ln.split("#")[0].strip()]

    def numbers(i, words, n, kind, what):
        if len(words) < n:
            raise DecodeError(f"expected {n} numbers for {what}, got {len(words)}", source=source, line=i)
        try:
            return [kind(w) for w in words[:n]]
        except ValueError:
            raise DecodeError(f"expected {n} numbers for {what}, got {' '.join(words)!r}",
                              source=source, line=i) from None

    def read_list(key, width, kind, what):
        rows = data_lines(key)
        if not rows:
            raise DecodeError(f"the {key.lower()} has no count", source=source)
        (i0, w0), body = rows[0], rows[1:]
        count = numbers(i0, w0, 1, int, f"the {key.lower()} count")[0]
        if len(body) < count:
            line = body[-1][0] if body else i0
            raise DecodeError(f"the {key.lower()} says {count} entries but has {len(body)}", source=source, line=line)
        return np.array([numbers(i, w, width, kind, what) for i, w in body[:count]]).reshape(-1, width)

    vertices = read_list("VERTEX LIST", 3, float, "a vertex").astype(np.float64)
    faces = read_list("FACE LIST", 3, int, "a face").astype(np.int32)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise DecodeError(f"a face refers to vertex {int(faces.max())} but there are {len(vertices)}", source=source)
    units = {}
    for key in ("ANIMATION UNITS LIST", "SHAPE UNITS LIST"):
        out = []
        if key in sections:
            names = [ln.strip().lstrip("#").strip() for _, ln in sections[key] if ln.strip().startswith("#")]
            rows = data_lines(key)
            try:
                count = int(rows[0][1][0]) if rows else 0
                k = 1
                for u in range(count):
                    n = int(rows[k][1][0])
                    body = rows[k + 1:k + 1 + n]
                    if len(body) < n:
                        raise IndexError
                    idx = np.array([int(w[0]) for _, w in body], np.int64)
                    disp = np.array([[float(x) for x in w[1:4]] for _, w in body]).reshape(-1, 3)
                    out.append((names[u] if u < len(names) else f"unit {u}", idx, disp))
                    k += 1 + n
            except (IndexError, ValueError):
                warnings.warn(f"{source}: the {key.lower()} is not in the expected form; skipped",
                              FormatWarning, stacklevel=2)
                out = []
        units[key] = out
    return {"vertices": vertices, "faces": faces, "animation_units": units["ANIMATION UNITS LIST"],
            "shape_units": units["SHAPE UNITS LIST"]}


def _read_mesh(path):
    """Vertices, faces, colours (or None), uv, texture, and submesh offsets of a mesh file."""
    try:
        import trimesh
    except ImportError:  # pragma: no cover - trimesh is a core dependency
        raise MissingDependencyError("trimesh", "all", "reading meshes") from None
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many kinds
        raise FaceModelError(f"{path}: trimesh cannot read this mesh ({exc})") from exc
    if isinstance(loaded, trimesh.Scene):
        # place each instance by its scene-graph transform (GLB/GLTF nodes), keeping its name
        geoms = []
        for node in loaded.graph.nodes_geometry:
            T, gname = loaded.graph[node]
            g = loaded.geometry.get(gname)
            if isinstance(g, trimesh.Trimesh):
                if not np.allclose(T, np.eye(4)):
                    g = g.copy()
                    g.apply_transform(T)
                geoms.append((gname, g))
    elif isinstance(loaded, trimesh.Trimesh):
        geoms = [(Path(path).name, loaded)]
    else:
        raise FaceModelError(f"{path}: no triangle mesh in this file (got {type(loaded).__name__})")
    if not geoms:
        raise FaceModelError(f"{path}: the file holds no triangle mesh")
    verts, faces, colors, offsets = [], [], [], {}
    uv = texture = None
    n = 0
    for name, g in geoms:
        offsets[name] = n
        verts.append(np.asarray(g.vertices, np.float64))
        faces.append(np.asarray(g.faces, np.int64) + n)
        c = None
        vis = g.visual
        if getattr(vis, "kind", None) == "vertex":
            c = np.asarray(vis.vertex_colors, np.float32)[:, :3] / 255.0
        elif getattr(vis, "kind", None) == "texture" and len(geoms) == 1:
            if getattr(vis, "uv", None) is not None:
                uv = np.asarray(vis.uv, np.float32)
            img = getattr(getattr(vis, "material", None), "baseColorTexture", None) or \
                getattr(getattr(vis, "material", None), "image", None)
            if img is not None and uv is not None:
                texture = np.asarray(img.convert("RGB"), np.uint8)
        colors.append(c if c is not None else np.tile(np.array([0.86, 0.66, 0.55], np.float32), (len(g.vertices), 1)))
        n += len(g.vertices)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(colors), uv, texture, offsets


def _feature_points(fp, source_hint):
    from ..io.fdp import FeaturePointSet, read_fdp
    if fp is None:
        for ext in FP_EXTENSIONS:
            cand = Path(source_hint).with_suffix(ext)
            if cand.exists():
                return read_fdp(cand)
        raise FaceModelError(f"{source_hint}: a head needs its MPEG-4 feature points; give a feature-point "
                             f"file (.fpt or Xface .fdp), or put one beside the mesh with the same name")
    if isinstance(fp, FeaturePointSet):
        return fp
    if isinstance(fp, dict):
        pts = {k: v for k, v in fp.items() if not isinstance(v, (int, np.integer))}
        idx = {k: int(v) for k, v in fp.items() if isinstance(v, (int, np.integer))}
        return FeaturePointSet.from_points(pts, vertex_indices=idx)
    return read_fdp(fp)


def load_head(path, feature_points=None, name=None) -> HeadModel:
    """Load a user's head.

    Parameters
    ----------
    path : str or Path
        A mesh trimesh reads (.obj, .ply, .glb, .gltf, .off, .stl) or a CANDIDE-3 ``.wfm`` file.
    feature_points : path, FeaturePointSet or dict, optional
        Where the feature points are: a fapkit ``.fpt`` or Xface ``.fdp`` file, a
        ``FeaturePointSet``, or a dict FP -> (x, y, z) or FP -> vertex index. Default: a file
        with the mesh's name and extension ``.fpt`` or ``.fdp`` beside it.
    name : str, optional

    Returns
    -------
    HeadModel
        In the file's own units; FAPU from its feature points.

    Raises
    ------
    FaceModelError
        Unreadable mesh, missing FAPU points, a vertex index beyond the mesh, or an unknown
        submesh name.

    Warns
    -----
    FormatWarning
        A point given by coordinates lies far from every vertex; 7.1 is missing and was placed
        from the other points.
    """
    path = Path(path)
    if path.suffix.lower() != ".wfm" and path.suffix.lower() not in MESH_EXTENSIONS:
        raise FaceModelError(f"{path}: not a mesh fapkit reads (expected one of {', '.join(MESH_EXTENSIONS)} "
                             "or .wfm)")
    if not path.is_file():
        # Say it in our words before trimesh says "string is not a file".
        raise FaceModelError(f"{path}: " + ("is a folder, not a mesh file" if path.is_dir()
                                            else "no such mesh file"))
    if path.suffix.lower() == ".wfm":
        w = read_wfm(path)
        V, F = w["vertices"], w["faces"]
        C, uv, tex, offsets = None, None, None, {path.name: 0}
    else:
        V, F, C, uv, tex, offsets = _read_mesh(path)
    fps = _feature_points(feature_points, path)
    fp_vertex = {}
    warned_single = False
    for fp_name, i in fps.vertex_indices.items():
        mesh_name = fps.meshes.get(fp_name) if hasattr(fps, "meshes") else None
        off = 0
        if mesh_name and mesh_name not in offsets and len(offsets) == 1:
            # one mesh in the file (e.g. an Xface head exported as a single OBJ): the indices can
            # only refer to it
            if not warned_single:
                warnings.warn(f"{fps.source}: feature points refer to submesh {mesh_name!r}, but "
                              f"{path.name} holds one mesh; its vertex indices are used",
                              FormatWarning, stacklevel=2)
                warned_single = True
            mesh_name = None
        if mesh_name:
            if mesh_name not in offsets:
                raise FaceModelError(f"{fps.source}: feature point {fp_name} refers to submesh {mesh_name!r}, "
                                     f"but {path.name} has {', '.join(offsets)}")
            off = offsets[mesh_name]
        if not 0 <= off + int(i) < len(V):
            raise FaceModelError(f"{fps.source}: feature point {fp_name} is vertex {i}, but {path.name} has "
                                 f"{len(V)} vertices")
        fp_vertex[fp_name] = off + int(i)
    points = {k: np.asarray(v, np.float64) for k, v in fps.points.items()}
    # FAPU need coordinates: take them from the vertices where the file gave indices only
    for k, i in fp_vertex.items():
        points.setdefault(k, V[i])
    from ..fapu import FapuValues
    needed = sorted({getattr(spec.fapu(n), end) for n in ("IRISD", "ES", "ENS", "MNS", "MW")
                     for end in ("point_a", "point_b")})
    missing = [p for p in needed if p not in points]
    fapu = None
    if missing:
        if fps.fapu is None:
            raise FaceModelError(f"{fps.source}: the FAPU need feature points {', '.join(missing)}")
        fapu = fps.fapu          # an Xface file's <fapu> line stands in for the missing points
    else:
        own = FapuValues.from_feature_points(points)
        if fps.fapu is not None and not np.allclose(
                [getattr(own, n) for n in ("IRISD", "ES", "ENS", "MNS", "MW")],
                [getattr(fps.fapu, n) for n in ("IRISD", "ES", "ENS", "MNS", "MW")], rtol=1e-3):
            warnings.warn(f"{fps.source}: the file's FAPU differ from those of its feature points on "
                          f"{path.name}; the points' FAPU (the standard's definition) are used",
                          FormatWarning, stacklevel=2)
    es0 = (fapu or FapuValues.from_feature_points(points)).ES * spec.fapu("ES").divisor
    for k, p in points.items():
        if k in fp_vertex or k == "7.1":
            continue
        d = np.linalg.norm(V - p, axis=1)
        i = int(np.argmin(d))
        if d[i] > SNAP_WARN_ES0 * es0:
            warnings.warn(f"{fps.source}: feature point {k} lies {d[i]:.3g} model units from the nearest vertex "
                          f"of {path.name}; it moves that vertex", FormatWarning, stacklevel=2)
        fp_vertex[k] = i
    if "7.1" not in points:
        # Centre of head rotation (top of the spine, data-model.md section 8): midway between the
        # eyes (else the mesh's middle) in x, at nose-base height (else the middle), at the depth
        # of the mesh's middle.
        mid = 0.5 * (V.min(axis=0) + V.max(axis=0))
        x = 0.5 * (points["3.5"][0] + points["3.6"][0]) if "3.5" in points and "3.6" in points else mid[0]
        y = points["9.15"][1] if "9.15" in points else mid[1]
        p = np.array([x, y, mid[2]])
        warnings.warn(f"{fps.source}: feature point 7.1 (centre of head rotation) is missing; placed at "
                      f"{np.round(p, 3).tolist()} from the eyes, nose and mesh bounds", FormatWarning,
                      stacklevel=2)
        points["7.1"] = p
    return HeadModel(V, F, points, fp_vertex=fp_vertex, colors=C, uv=uv, texture=tex,
                     name=name or path.stem, fapu=fapu)
