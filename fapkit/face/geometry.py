"""Geometry of triangles as pure functions over arrays: triangles in, arrays out.

A triangle array is float64 ``(n, 3, 3)``: triangle, corner (a, b, c), axis (x, y, z), in model
units (millimetres for the generic head). ``vertices[faces]`` gives one. Nothing here knows about
heads or feature points; the head model, the video markers and the generic head's builder all use
these functions, so each formula is written once.
"""
from __future__ import annotations

import numpy as np

__all__ = ["cross", "normals", "vertex_normals", "signed_volume", "points_from_barycentric",
           "closest_point", "nearest_triangle"]


def cross(triangles) -> np.ndarray:
    """``(b - a) x (c - a)`` of each triangle.

    Parameters
    ----------
    triangles : array_like float64 (n, 3, 3), model units

    Returns
    -------
    ndarray float64 (n, 3), model units squared
        Points out of the side from which the corners run counter-clockwise; its length is
        twice the triangle's area.
    """
    t = np.asarray(triangles, np.float64)
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def normals(triangles) -> np.ndarray:
    """Unit normals of triangles.

    Parameters
    ----------
    triangles : array_like float64 (n, 3, 3), model units

    Returns
    -------
    ndarray float64 (n, 3), unitless
        Unit vectors along :func:`cross`; zero for degenerate (zero-area) triangles.
    """
    n = cross(triangles)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def vertex_normals(faces, triangles, n_vertices: int) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    faces : array_like int (n, 3)
        Vertex index of each corner of ``triangles``.
    triangles : array_like float64 (n, 3, 3), model units
        The triangles ``vertices[faces]``.
    n_vertices : int
        Number of vertices (rows of the result).

    Returns
    -------
    ndarray float64 (n_vertices, 3), unitless
        Sum of the cross products of the triangles at each vertex (the area weighting), made
        unit; zero for vertices in no (or only degenerate) triangles.
    """
    faces = np.asarray(faces)
    face_cross = cross(triangles)
    out = np.zeros((int(n_vertices), 3))
    for corner in range(3):
        np.add.at(out, faces[:, corner], face_cross)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def signed_volume(triangles) -> float:
    """Volume enclosed by a closed triangle surface (divergence theorem).

    Parameters
    ----------
    triangles : array_like float64 (n, 3, 3), model units

    Returns
    -------
    float, model units cubed
        Positive when the triangles run counter-clockwise seen from outside (outward normals).
    """
    t = np.asarray(triangles, np.float64)
    return np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0


def points_from_barycentric(triangles, bary) -> np.ndarray:
    """Points given by barycentric coordinates on triangles (the paper's eq. 4).

    Parameters
    ----------
    triangles : array_like float64 (m, 3, 3), model units
    bary : array_like float64 (m, 3), rows summing to one

    Returns
    -------
    ndarray float64 (m, 3), model units
    """
    return np.einsum("mk,mka->ma", bary, triangles)


def closest_point(triangles, point) -> tuple:
    """The point of each triangle closest to ``point``.

    Projects the point on each triangle's plane; where the projection falls outside the
    triangle, the closest point lies on one of its three edges.

    Parameters
    ----------
    triangles : array_like float64 (n, 3, 3), model units
    point : array_like float64 (3,) or (n, 3), model units

    Returns
    -------
    points : ndarray float64 (n, 3), model units
    bary : ndarray float64 (n, 3)
        Barycentric coordinates of ``points`` on their triangles (non-negative, summing to one).
    """
    t = np.asarray(triangles, np.float64)
    p = np.asarray(point, np.float64)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    # barycentric coordinates of the projection from the Gram matrix of the two edges
    d00 = np.einsum("ij,ij->i", ab, ab)
    d01 = np.einsum("ij,ij->i", ab, ac)
    d11 = np.einsum("ij,ij->i", ac, ac)
    d20 = np.einsum("ij,ij->i", ap, ab)
    d21 = np.einsum("ij,ij->i", ap, ac)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) < 1e-300, 1e-300, den)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    u = 1 - v - w
    bary = np.stack([u, v, w], axis=1)
    inside = (bary >= 0).all(axis=1)
    best_q = a + v[:, None] * ab + w[:, None] * ac
    best_d = np.where(inside, np.einsum("ij,ij->i", best_q - p, best_q - p), np.inf)
    best_w = bary.copy()
    # edges: (a,b) -> (1-s, s, 0), (a,c) -> (1-s, 0, s), (b,c) -> (0, 1-s, s)
    for e0, e1, i0, i1 in ((a, b, 0, 1), (a, c, 0, 2), (b, c, 1, 2)):
        e = e1 - e0
        s = np.clip(np.einsum("ij,ij->i", p - e0, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300), 0, 1)
        q = e0 + s[:, None] * e
        d = np.einsum("ij,ij->i", q - p, q - p)
        better = ~inside & (d < best_d)
        best_d = np.where(better, d, best_d)
        best_q[better] = q[better]
        on_edge = np.zeros_like(bary)
        on_edge[:, i0] = 1 - s
        on_edge[:, i1] = s
        best_w[better] = on_edge[better]
    return best_q, best_w


def nearest_triangle(triangles, point) -> tuple:
    """Which of the triangles comes closest to ``point``, and where.

    Parameters
    ----------
    triangles : array_like float64 (n, 3, 3), model units; n >= 1
    point : array_like float64 (3,), model units

    Returns
    -------
    index : int
        Row of ``triangles`` (the first one on a tie).
    bary : ndarray float64 (3,)
        Barycentric coordinates of the closest point on that triangle.
    """
    p = np.asarray(point, np.float64)
    q, bary = closest_point(triangles, p)
    d = np.einsum("ij,ij->i", q - p, q - p)
    k = int(np.argmin(d))
    return k, bary[k]
