"""The per-frame loop of FAP deformation that numpy runs slowly: a weighted rotation of a set of
vertices (jaw, head), compiled with numba. Everything else in deform.py is numpy."""
from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def blend_rotate(v, idx, w, M, pivot):
    """In place: ``v[i] += w[k] * (M @ (v[i] - pivot))`` for ``i = idx[k]``.

    ``M`` is ``R - I`` (3, 3) so that ``w = 1`` is the rigid rotation ``R`` about ``pivot`` and
    ``0 < w < 1`` blends towards the unmoved vertex (linear blend, as in the neck and cheeks).
    v float64 (V, 3), idx int64 (k,), w float64 (k,), M float64 (3, 3), pivot float64 (3,).
    """
    for k in range(idx.shape[0]):
        i = idx[k]
        x = v[i, 0] - pivot[0]
        y = v[i, 1] - pivot[1]
        z = v[i, 2] - pivot[2]
        wk = w[k]
        v[i, 0] += wk * (M[0, 0] * x + M[0, 1] * y + M[0, 2] * z)
        v[i, 1] += wk * (M[1, 0] * x + M[1, 1] * y + M[1, 2] * z)
        v[i, 2] += wk * (M[2, 0] * x + M[2, 1] * y + M[2, 2] * z)
