"""The speech producer's one hot loop: energy, windowed autocorrelation and Levinson-Durbin
for many blocks in one compiled pass (numba), without the (blocks x samples) temporaries of
the numpy formulation in features.py, which stays the readable reference (a test compares).
Benchmark: tools/bench_speech.py.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def block_lpc(signal, emphasised, bounds, windows, order, floor_rel, floor_abs,
              energy, lpc, refl):
    """Fill energy (n,), lpc (n, order), refl (n, order) for blocks [bounds[i], bounds[i+1]).

    signal, emphasised : float64 (N,); bounds : int64 (n + 1,), block lengths L or L + 1;
    windows : float64 (2, L + 1), row 0 the Hamming window of length L (zero-padded), row 1
    that of length L + 1. Same arithmetic as features.block_features(compiled=False), with
    reductions that the compiler may reorder (fastmath reassoc), so results agree to ~1e-13.
    """
    n = len(bounds) - 1
    Lmin = windows.shape[1] - 1
    buf = np.empty(windows.shape[1], np.float64)
    r = np.empty(order + 1, np.float64)
    a = np.empty(order, np.float64)
    tmp = np.empty(order, np.float64)
    for i in range(n):
        s, e = bounds[i], bounds[i + 1]
        L = e - s
        row = 0 if L == Lmin else 1
        acc = 0.0
        for j in range(L):
            v = signal[s + j]
            acc += v * v
            buf[j] = emphasised[s + j] * windows[row, j]
        energy[i] = acc / L                                   # eq. 8
        for k in range(order + 1):
            acc = 0.0
            for j in range(L - k):
                acc += buf[j] * buf[j + k]
            r[k] = acc
        r[0] = r[0] * (1.0 + floor_rel) + floor_abs
        err = r[0]
        for m in range(order):                                # Levinson-Durbin
            acc = r[m + 1]
            for j in range(m):
                acc += a[j] * r[m - j]
            k = -acc / err
            for j in range(m):
                tmp[j] = a[j] + k * a[m - 1 - j]
            for j in range(m):
                a[j] = tmp[j]
            a[m] = k
            refl[i, m] = k
            err = err * (1.0 - k * k)
        for j in range(order):
            lpc[i, j] = a[j]


# The pause detector's (vad.py) per-sample steps around its FFTs, compiled so that no
# (blocks x samples) temporaries are made. Plain IEEE arithmetic in the order of the numpy
# formulation (no fastmath), so the results are bit for bit those of numpy.

@njit(cache=True, nogil=True)
def windowed_blocks(x, starts, window, out):
    """out[i, :L] = x[starts[i]:starts[i] + L] * window (L = len(window)), float32; the rest
    of each row of ``out`` is left as it is (zeros: the FFT padding)."""
    L = len(window)
    for i in range(len(starts)):
        s = starts[i]
        for j in range(L):
            out[i, j] = x[s + j] * window[j]


@njit(cache=True, nogil=True)
def peak_normalised(r, lo, hi, rw, out):
    """out[i] = max over lags k in [lo, hi] of (r[i, k] / max(r[i, 0], 1e-20)) / rw[k - lo],
    in float64 (r float32, widened first)."""
    for i in range(r.shape[0]):
        r0 = max(np.float64(r[i, 0]), 1e-20)
        best = -np.inf
        for k in range(lo, hi + 1):
            q = np.float64(r[i, k]) / r0 / rw[k - lo]
            if q > best or q != q:            # a nan wins, as in np.max
                best = q
                if q != q:
                    break
        out[i] = best
