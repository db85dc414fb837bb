"""fapkit.face.geometry: pure functions over (n, 3, 3) triangle arrays, checked on hand-made
triangles with known answers."""
import numpy as np
import pytest

from fapkit.face import geometry

# one right triangle in the z = 0 plane, counter-clockwise seen from +z, and one degenerate
TRI = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
FLAT = np.array([[[0.0, 0, 0], [1, 1, 1], [2, 2, 2]]])


def test_cross_is_twice_the_area_along_the_normal():
    assert np.array_equal(geometry.cross(TRI), [[0.0, 0.0, 1.0]])
    assert np.array_equal(geometry.cross(TRI * 2.0), [[0.0, 0.0, 4.0]])


def test_normals_are_unit_and_zero_for_degenerate_triangles():
    n = geometry.normals(np.concatenate([TRI * 3.0, FLAT, TRI[:, ::-1]]))
    assert np.array_equal(n, [[0, 0, 1.0], [0, 0, 0], [0, 0, -1.0]])


def test_vertex_normals_weight_by_area():
    # a roof: two faces meeting on the edge (0, 1); the bigger one (normal +z) pulls harder
    verts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0, -1, -1], [5, 5, 5]])
    faces = np.array([[0, 1, 2], [1, 0, 3]])
    n = geometry.vertex_normals(faces, verts[faces], len(verts))
    big, small = geometry.cross(verts[faces])
    expect = (big + small) / np.linalg.norm(big + small)
    assert np.allclose(n[0], expect) and np.allclose(n[1], expect)
    assert np.allclose(n[2], [0, 0, 1]) and np.allclose(n[3], small / np.linalg.norm(small))
    assert np.array_equal(n[4], [0, 0, 0])          # in no triangle


def test_signed_volume_of_a_tetrahedron():
    verts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])   # outward
    assert geometry.signed_volume(verts[faces]) == pytest.approx(1 / 6)
    assert geometry.signed_volume(verts[faces[:, ::-1]]) == pytest.approx(-1 / 6)


def test_points_from_barycentric():
    p = geometry.points_from_barycentric(np.repeat(TRI, 2, axis=0), [[1, 0, 0], [0.2, 0.3, 0.5]])
    assert np.allclose(p, [[0, 0, 0], [0.3, 0.5, 0]])


@pytest.mark.parametrize("point, expect_q, expect_b", [
    ((0.2, 0.3, 5.0), (0.2, 0.3, 0.0), (0.5, 0.2, 0.3)),       # above the inside
    ((2.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),      # beyond corner b
    ((0.5, -3.0, 1.0), (0.5, 0.0, 0.0), (0.5, 0.5, 0.0)),      # beyond edge ab
    ((1.0, 1.0, -2.0), (0.5, 0.5, 0.0), (0.0, 0.5, 0.5)),      # beyond edge bc
])
def test_closest_point_inside_on_edges_and_corners(point, expect_q, expect_b):
    q, b = geometry.closest_point(TRI, np.array(point))
    assert np.allclose(q, [expect_q]) and np.allclose(b, [expect_b])
    assert np.allclose(geometry.points_from_barycentric(TRI, b), q)


@pytest.mark.xfail(strict=True, reason="known: a zero-area triangle counts as 'inside' and gives its "
                   "corner a (the behaviour both former copies had; kept bit-identical for now)")
def test_closest_point_on_a_degenerate_triangle_is_on_its_segment():
    q, b = geometry.closest_point(FLAT, np.array([3.0, 3.0, 3.0]))
    assert np.allclose(q, [[2, 2, 2]]) and np.allclose(b.sum(), 1) and (b >= 0).all()


def test_nearest_triangle_picks_the_closest_one():
    tris = np.concatenate([TRI + [0, 0, 5.0], TRI, TRI - [0, 0, 1.0]])
    k, b = geometry.nearest_triangle(tris, np.array([0.25, 0.25, 0.4]))
    assert k == 1 and np.allclose(b, [0.5, 0.25, 0.25])
