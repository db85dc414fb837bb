"""Users' heads: a mesh plus feature points animates with its own FAPU; CANDIDE .wfm reading."""
import io

import numpy as np
import pytest
import trimesh

from fapkit import spec
from fapkit.errors import DecodeError, FaceModelError, FapkitWarning, FormatWarning
from fapkit.face import generic_head, load_head, read_wfm
from fapkit.io.fdp import FeaturePointSet, write_feature_points
from fapkit.stream import FapSequence

# Where the FAPU points go on a made-up face (model units: cm, to show units don't matter):
# ES0 6, IRISD0 1.2, ENS0 4.5, MNS0 2, MW0 4.8.
TARGETS = {"3.5": (3.0, 2.0), "3.6": (-3.0, 2.0), "3.1": (3.0, 2.6), "3.3": (3.0, 1.4),
           "3.2": (-3.0, 2.6), "3.4": (-3.0, 1.4), "9.15": (0.0, -2.5), "2.2": (0.0, -4.5),
           "2.3": (0.0, -5.0), "8.3": (2.4, -4.8), "8.4": (-2.4, -4.8), "2.1": (0.0, -7.5),
           "2.4": (2.2, -4.7), "2.5": (-2.2, -4.7), "4.3": (3.0, 3.8)}


def sphere_head():
    """A sphere of radius 9 cm with feature points at the vertices nearest the targets."""
    m = trimesh.creation.icosphere(subdivisions=4, radius=9.0)
    V = np.asarray(m.vertices)
    pts, idx = {}, {}
    used = set()
    for name, (x, y) in TARGETS.items():
        z = np.sqrt(81 - x * x - y * y)
        d = np.linalg.norm(V - [x, y, z], axis=1)
        d[list(used)] = np.inf
        i = int(np.argmin(d))
        used.add(i)
        pts[name], idx[name] = V[i], i
    pts["7.1"] = np.array([0.0, -3.0, -2.0])
    return m, pts, idx


def test_custom_mesh_with_feature_points_animates(tmp_path):
    m, pts, idx = sphere_head()
    m.export(tmp_path / "ball.obj")
    fps = FeaturePointSet.from_points(pts, vertex_indices=idx)
    write_feature_points(fps, tmp_path / "ball.fpt")
    head = load_head(tmp_path / "ball.obj")            # finds ball.fpt beside it
    assert head.n_vertices == len(m.vertices)
    assert head.fapu == FeaturePointSet.from_points(pts).fapu
    assert head.fapu.ES * 1024 == pytest.approx(pts["3.5"][0] - pts["3.6"][0])
    for name, value in (("stretch_l_cornerlip", 300), ("raise_l_m_eyebrow", -200), ("lower_t_midlip", 150)):
        f = spec.fap(name)
        a = np.zeros(68)
        a[f.index] = value
        v = head.deform(a, contact=False)
        i = head.fp_vertex[f.feature_points[0]]
        np.testing.assert_allclose(v[i] - head.vertices[i],
                                   value * getattr(head.fapu, f.unit) * np.array(f.direction_vector), atol=1e-9)
        moved = np.linalg.norm(v - head.vertices, axis=1)
        assert 1 < np.sum(moved > 1e-9) < head.n_vertices / 2      # a region, not the whole head
    w = head.rig.weights
    np.testing.assert_allclose(np.asarray(w.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    # the ball has no eyeballs: a sent eyeball FAP is ignored, with a warning (once)
    a = np.zeros(68)
    a[spec.fap("yaw_l_eyeball").index] = 10000
    with pytest.warns(FapkitWarning, match="cannot show yaw_l_eyeball"):
        v = head.deform(a)
    np.testing.assert_array_equal(v, head.vertices)
    assert "yaw_l_eyeball" in head.info()["unsupported_faps"]


def test_same_stream_animates_two_heads_in_their_own_units(tmp_path):
    m, pts, idx = sphere_head()
    m.export(tmp_path / "ball.ply")
    ball = load_head(tmp_path / "ball.ply", feature_points={**pts, **{}})
    gen = generic_head()
    seq = FapSequence.from_tracks({"open_jaw": np.array([400]), "stretch_l_cornerlip": np.array([200])}, fps=25)
    frame = next(iter(seq))
    for head in (ball, gen):
        v = head.deform_frame(frame)
        i = head.fp_vertex["2.4"]
        assert (v[i, 0] - head.vertices[i, 0]) / head.fapu.MW == pytest.approx(200, rel=0.05)


def test_dict_of_vertex_indices_and_snap_warning(tmp_path):
    m, pts, idx = sphere_head()
    m.export(tmp_path / "ball.off")
    head = load_head(tmp_path / "ball.off", feature_points={**idx, "7.1": pts["7.1"]})
    assert head.fp_vertex["2.2"] == idx["2.2"]
    far = dict(pts)
    far["4.3"] = pts["4.3"] + [0, 0, 1.0]   # 1 cm off the surface
    with pytest.warns(FormatWarning, match="4.3 lies"):
        load_head(tmp_path / "ball.off", feature_points=far)


def test_missing_7_1_is_placed_with_a_warning(tmp_path):
    m, pts, idx = sphere_head()
    m.export(tmp_path / "ball.obj")
    pts.pop("7.1")
    with pytest.warns(FormatWarning, match="7.1"):
        head = load_head(tmp_path / "ball.obj", feature_points=pts)
    assert "7.1" in head.feature_points


def test_loader_errors(tmp_path):
    m, pts, idx = sphere_head()
    m.export(tmp_path / "ball.obj")
    with pytest.raises(FaceModelError, match="needs its MPEG-4 feature points"):
        load_head(tmp_path / "ball.obj")
    with pytest.raises(FaceModelError, match="not a mesh"):
        load_head(tmp_path / "ball.xyz", feature_points=pts)
    bad = dict(idx)
    bad["2.1"] = 10 ** 6
    with pytest.raises(FaceModelError, match="2.1 is vertex 1000000"):
        load_head(tmp_path / "ball.obj", feature_points=bad)
    few = {k: v for k, v in pts.items() if k != "8.3"}
    with pytest.raises(FaceModelError, match="8.3"):
        load_head(tmp_path / "ball.obj", feature_points=few)


# A made-up CANDIDE-style wireframe (not CANDIDE itself): a square pyramid with one animation
# unit and one shape unit, written the way .wfm files lay out their sections.
WFM = """# a synthetic wireframe written for fapkit's tests
# VERTEX LIST:
5
0.0 0.0 0.0
1.0 0.0 0.0
1.0 1.0 0.0
0.0 1.0 0.0
0.5 0.5 1.0

# FACE LIST:
6
0 2 1
0 3 2
0 1 4
1 2 4
2 3 4
3 0 4

# ANIMATION UNITS LIST:
1
# AUV0 lift apex
1
4 0.0 0.0 0.25

# SHAPE UNITS LIST:
1
# widen
2
1 0.1 0.0 0.0
2 0.1 0.0 0.0

# END OF FILE
"""


def test_read_wfm():
    w = read_wfm(io.BytesIO(WFM.encode()))
    assert w["vertices"].shape == (5, 3) and w["faces"].shape == (6, 3)
    np.testing.assert_array_equal(w["vertices"][4], [0.5, 0.5, 1.0])
    name, ids, disp = w["animation_units"][0]
    assert name == "AUV0 lift apex" and ids.tolist() == [4]
    np.testing.assert_array_equal(disp, [[0, 0, 0.25]])
    assert len(w["shape_units"]) == 1 and w["shape_units"][0][1].tolist() == [1, 2]


def test_read_wfm_errors():
    short = WFM.replace("5\n0.0 0.0 0.0\n", "7\n0.0 0.0 0.0\n")
    with pytest.raises(DecodeError, match="says 7 entries but has 5"):
        read_wfm(io.BytesIO(short.encode()))
    bad = WFM.replace("1.0 1.0 0.0", "1.0 oops 0.0")
    with pytest.raises(DecodeError, match=r"line 6: expected 3 numbers"):
        read_wfm(io.BytesIO(bad.encode()))
    with pytest.raises(DecodeError, match="VERTEX LIST"):
        read_wfm(io.BytesIO(b"hello\n"))
    odd = WFM.replace("# AUV0 lift apex\n1\n4 0.0 0.0 0.25", "# AUV0 lift apex\n3\n4 0.0 0.0 0.25")
    with pytest.warns(FormatWarning, match="animation units list"):
        w = read_wfm(io.BytesIO(odd.encode()))
    assert w["animation_units"] == []


def test_load_head_from_wfm(tmp_path):
    # scale the pyramid into a "face" big enough to carry plausible FAPU points at its vertices
    (tmp_path / "face.wfm").write_text(WFM)
    w = read_wfm(tmp_path / "face.wfm")
    V = w["vertices"]
    # feature points by coordinates (off the tiny mesh: they snap, with warnings)
    pts = {k: np.array([x, y, 1.0]) for k, (x, y) in TARGETS.items()}
    pts["7.1"] = np.zeros(3)
    with pytest.warns(FormatWarning):
        head = load_head(tmp_path / "face.wfm", feature_points=pts)
    assert head.n_vertices == len(V) and head.n_faces == 6
    assert head.fapu.problems() == []


def test_xface_fdp_indices_with_its_fapu(tmp_path):
    m, pts, idx = sphere_head()
    m.export(tmp_path / "ball.obj")
    fapu = FeaturePointSet.from_points(pts).fapu.distances()
    # bind only some points: the FAPU come from the file's <fapu> element
    elems = "\n".join(f'  <fdp name="{k}" index="{idx[k]}" affects="ball.wrl_0"/>'
                      for k in ("2.1", "2.2", "2.3", "2.4", "2.5", "3.5", "3.6", "4.3"))
    xml = (f'<?xml version="1.0"?>\n<xfdp>\n <head>\n  <file version="0.2"/>\n'
           f'  <fapu ES0="{fapu["ES0"]}" IRISD0="{fapu["IRISD0"]}" ENS0="{fapu["ENS0"]}" '
           f'MNS0="{fapu["MNS0"]}" MW0="{fapu["MW0"]}"/>\n </head>\n{elems}\n</xfdp>\n')
    (tmp_path / "ball.fdp").write_text(xml)
    with pytest.warns(FormatWarning) as record:
        head = load_head(tmp_path / "ball.obj")      # ball.fdp beside it
    text = " ".join(str(r.message) for r in record)
    assert "holds one mesh" in text and "7.1" in text
    assert head.fp_vertex["2.4"] == idx["2.4"]
    assert head.fapu.MW == pytest.approx(fapu["MW0"] / 1024)
    a = np.zeros(68)
    a[spec.fap("stretch_l_cornerlip").index] = 100
    v = head.deform(a)
    i = idx["2.4"]
    assert v[i, 0] - head.vertices[i, 0] == pytest.approx(100 * head.fapu.MW)


def test_glb_scene_transforms_are_applied(tmp_path):
    m, pts, idx = sphere_head()
    T = np.eye(4)
    T[:3, 3] = [0.0, 5.0, -1.0]
    scene = trimesh.Scene()
    scene.add_geometry(m, node_name="ball", geom_name="ball", transform=T)
    (tmp_path / "ball.glb").write_bytes(scene.export(file_type="glb"))
    moved = {k: v + T[:3, 3] for k, v in pts.items()}
    head = load_head(tmp_path / "ball.glb", feature_points={**moved, **{}})
    np.testing.assert_allclose(head.vertices, np.asarray(m.vertices) + T[:3, 3], atol=1e-5)
    assert head.fp_vertex["2.2"] == idx["2.2"]


def test_missing_mesh_file_is_named(tmp_path):
    _, pts, _ = sphere_head()
    with pytest.raises(FaceModelError, match="nope.obj: no such mesh file"):
        load_head(tmp_path / "nope.obj", feature_points=pts)


# ---------------------------------------------------------------------- issue 12, item 10

def test_a_non_utf8_mesh_is_not_reported_as_a_missing_module(tmp_path):
    path = tmp_path / "garbage.obj"
    path.write_bytes(bytes(range(128, 256)) * 30)
    with pytest.raises(FaceModelError) as e:
        load_head(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: trimesh cannot read this mesh")
    assert "module" not in msg.lower() and "charset" not in msg


def test_a_mesh_with_non_finite_vertices_is_refused_naming_the_file(tmp_path, capsys):
    from fapkit.cli.main import main
    m, pts, idx = sphere_head()
    m.vertices[:] = np.nan
    path = tmp_path / "nan.obj"
    m.export(path)
    write_feature_points(FeaturePointSet.from_points({}, vertex_indices=idx), tmp_path / "nan.fpt")
    with pytest.raises(FaceModelError, match=rf"nan.obj: {len(m.vertices)} of {len(m.vertices)} "
                                             r"vertices have coordinates that are not finite "
                                             r"numbers \(first: vertex 0\)"):
        load_head(path)
    assert main(["face", "info", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"fapkit: error: {path}: ") and err.count("\n") == 1
