"""Export the generic head and load it back; the ``fapkit face`` command."""
import numpy as np
import pytest

from fapkit.cli.main import main
from fapkit.errors import FaceModelError
from fapkit.face import export_head, generic_head, load_head
from fapkit.io.fdp import read_fdp


@pytest.mark.parametrize("ext,tol", [("obj", 1e-6), ("ply", 1e-4), ("glb", 1e-4)])
def test_export_then_reload_gives_the_same_head(tmp_path, ext, tol):
    head = generic_head()
    written = export_head(head, tmp_path / f"head.{ext}")
    assert [p.name for p in written] == [f"head.{ext}", "head.fpt"]
    back = load_head(tmp_path / f"head.{ext}")
    assert back.n_vertices == head.n_vertices
    np.testing.assert_allclose(back.vertices, head.vertices, atol=tol)   # float32 in PLY/GLB
    np.testing.assert_array_equal(back.faces, head.faces)
    np.testing.assert_allclose(back.colors, head.colors, atol=1 / 255)
    fps = read_fdp(tmp_path / "head.fpt")
    assert set(fps.points) == set(head.feature_points)
    assert fps.vertex_indices == head.fp_vertex
    for k in ("ES", "MNS", "MW", "IRISD", "ENS"):
        assert getattr(back.fapu, k) == pytest.approx(getattr(head.fapu, k), rel=1e-6)


def test_export_rejects_other_types(tmp_path):
    with pytest.raises(FaceModelError, match="export writes"):
        export_head(generic_head(), tmp_path / "head.stl")


def test_cli_face_export_and_info(tmp_path, capsys):
    out = tmp_path / "h.glb"
    assert main(["face", "export", "-o", str(out)]) == 0
    assert out.exists() and (tmp_path / "h.fpt").exists()
    capsys.readouterr()
    assert main(["face", "info"]) == 0
    text = capsys.readouterr().out
    head = generic_head()
    assert f"vertices: {head.n_vertices}" in text and f"triangles: {head.n_faces}" in text
    assert "ES0 = 62" in text and "feature points: 84 of 84" in text
    assert main(["face", "info", str(out)]) == 0
    assert f"triangles: {head.n_faces}" in capsys.readouterr().out
    assert main(["face", "export", "-o", str(tmp_path / "h.stl")]) == 2
    assert "export writes" in capsys.readouterr().err
