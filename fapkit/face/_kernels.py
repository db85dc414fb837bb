"""The per-frame loops of FAP deformation that numpy runs slowly, compiled (ahead of time at
install, else by numba's JIT: ``fapkit/_jit.py``): a weighted rotation of a set of vertices (jaw,
head), the teeth guard of the contact step (lips and cheeks kept in front of the dental arches)
and the rig's sparse products. Everything else in deform.py is numpy."""
from __future__ import annotations

import numpy as np

from .._jit import F8_1, F8_2, I4_1, I8_1, kernel


@kernel(F8_2, I8_1, F8_1, F8_2, F8_1)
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


@kernel(F8_2, I8_1, F8_1, F8_2, F8_1, "f8", "f8", "f8")
def keep_in_front(v, idx, margin, arches, pivot, theta, glide, arch_end):
    """In place: each vertex ``v[idx[k]]`` that lies within a dental arch's reach and less than
    ``margin[k]`` in front of its front surface moves forward (+z) to that margin.

    An arch row is (front z, half width hw, depth d, lowest y, highest y, turns with the jaw):
    front surface ``z = front - d (1 - sqrt(1 - (x / hw)^2))`` for ``|x| < hw sin(arch_end)``.
    An arch that turns with the jaw is checked in the jaw's frame (the vertex turned back by
    ``theta`` about the x axis through ``pivot``, after taking off the jaw's forward ``glide``)
    and the push turned forward again.
    v float64 (V, 3), idx int64 (k,), margin float64 (k,), arches float64 (a, 6), pivot (3,).
    """
    reach_x = 0.0
    for a in range(arches.shape[0]):
        fz, hw, dep, y0, y1, jaw = arches[a, 0], arches[a, 1], arches[a, 2], arches[a, 3], arches[a, 4], arches[a, 5]
        reach_x = hw * np.sin(arch_end)
        turn = jaw != 0.0 and theta != 0.0
        c, s = np.cos(theta), np.sin(theta)
        for k in range(idx.shape[0]):
            i = idx[k]
            x, y, z = v[i, 0], v[i, 1], v[i, 2]
            if turn:
                # turn back by -theta about +x through the pivot: y' = c y + s z, z' = -s y + c z
                qy, qz = y - pivot[1], z - glide - pivot[2]
                y = pivot[1] + c * qy + s * qz
                z = pivot[2] - s * qy + c * qz
            if abs(x) >= reach_x or y <= y0 or y >= y1:
                continue
            u = x / hw
            front = fz - dep * (1.0 - np.sqrt(max(0.0, 1.0 - u * u)))
            push = margin[k] - (z - front)
            if push <= 0.0:
                continue
            if turn:
                # a push along the jaw frame's z, turned forward by theta: (0, -s, c) * push
                v[i, 1] -= s * push
                v[i, 2] += c * push
            else:
                v[i, 2] += push


@kernel(I4_1, I4_1, F8_1, F8_1, F8_1)
def csr_matvec(indptr, indices, data, x, y):
    """``y = A @ x`` for a CSR matrix ``A``: each row's products summed in the order of its
    entries, starting from 0, as scipy's ``csr_matvec`` does (and, with the column indices of
    each row increasing, its ``csc_matvec``): the same float64 numbers.
    indptr int32 (R + 1,), indices int32 (nnz,), data float64 (nnz,), x float64 (C,),
    y float64 (R,) output.
    """
    for i in range(y.shape[0]):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[indices[k]]
        y[i] = s
