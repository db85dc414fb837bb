"""Per-block speech features: energy (paper eq. 8) and 10 LPC coefficients.

Blocks
------
The paper divides the 16 kHz signal into non-overlapping blocks of ``M = rate / fps`` samples
(section 4; T = 33.33 ms at 30 fps). ``M`` is rarely whole (533.33 at 30 fps), so block ``i``
covers samples ``[b(i), b(i + 1))`` with ``b(i) = floor(i * rate / fps + 1/2)`` computed in exact
integer arithmetic (fps as a fraction), so blocks are 533 or 534 samples long, tile the
signal without gaps and never drift, however long the input.

Energy
------
``e_i = (1 / M_i) * sum s(j)**2`` over the block's own samples (eq. 8, ``M_i`` its length), of the
signal as given (no pre-emphasis, no window). The network sees it in decibels (full scale = 0 dB)
relative to a slowly falling running peak (``PeakTracker``), so that the input does not depend
on the recording level; the decibel value itself drives pause detection (postprocess.py).

LPC
---
Autocorrelation method on the pre-emphasised signal ``s'(j) = s(j) - 0.97 s(j - 1)`` (the
filter runs continuously across blocks, so block edges are not special), each block multiplied
by a Hamming window of its own length. Lags 0..10 of the windowed block give the normal
equations, solved by Levinson-Durbin for ``A(z) = 1 + a_1 z^-1 + ... + a_10 z^-10``. A white
noise floor (lag 0 raised by 1e-4 relative plus 1e-10 absolute) keeps silent or tonal blocks
well conditioned: a block of zeros gives all ``a_k = 0``.

All blocks are analysed at once (the block lengths take only two values, so the signal is
framed into two 2-D arrays) and Levinson-Durbin runs over all blocks in parallel.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np

from ..errors import ArgumentError

LPC_ORDER = 10
PRE_EMPHASIS = 0.97
#: Relative and absolute white-noise floor added to lag 0 (conditioning, see module doc).
NOISE_FLOOR_REL = 1e-4
NOISE_FLOOR_ABS = 1e-10
#: Energy floor for the decibel scale (-100 dB full scale).
ENERGY_FLOOR = 1e-10
#: Number of network inputs per block (energy + LPC_ORDER coefficients; paper section 4).
N_FEATURES = 1 + LPC_ORDER


def fps_fraction(fps) -> Fraction:
    """fps as an exact fraction (29.97 -> 2997/100); refuses non-positive rates."""
    if not np.isfinite(fps) or fps <= 0:
        raise ArgumentError(f"frame rate must be a positive number, got {fps}")
    return Fraction(fps).limit_denominator(100000)


def block_boundaries(start: int, stop: int, fps, rate: int) -> np.ndarray:
    """Sample index where blocks ``start .. stop`` begin, int64 (stop - start + 1,).

    ``b(i) = floor(i * rate / fps + 1/2)``, exact (integer arithmetic); block ``i`` covers
    samples ``[b(i), b(i + 1))`` at ``rate`` Hz.
    """
    f = fps_fraction(fps)
    p, q = f.numerator, f.denominator
    i = np.arange(start, stop + 1, dtype=np.int64)
    return (2 * i * int(rate) * q + p) // (2 * p)


def levinson(r: np.ndarray) -> tuple:
    """Levinson-Durbin recursion for many autocorrelation sequences at once.

    Parameters
    ----------
    r : ndarray, float64 (n, p + 1)
        Autocorrelation lags 0..p of n blocks (lag 0 > 0).

    Returns
    -------
    a : ndarray, float64 (n, p)
        Predictor coefficients a_1..a_p of ``A(z) = 1 + sum a_k z^-k`` (so that
        ``s(j) ~ -sum a_k s(j - k)``); they solve ``toeplitz(r[:p]) a = -r[1:]``.
    err : ndarray, float64 (n,)
        Final prediction error power.
    refl : ndarray, float64 (n, p)
        Reflection coefficients k_1..k_p (each in (-1, 1) for a valid autocorrelation).
    """
    r = np.asarray(r, dtype=np.float64)
    n, p1 = r.shape
    p = p1 - 1
    a = np.zeros((n, p), np.float64)
    err = r[:, 0].copy()
    refl = np.zeros((n, p), np.float64)
    for m in range(p):
        # k_m = -(r[m+1] + sum_{j<m} a_j r[m-j]) / err   (reflection coefficient)
        acc = r[:, m + 1] + np.einsum("ij,ij->i", a[:, :m], r[:, m:0:-1]) if m else r[:, 1].copy()
        k = -acc / err
        if m:
            a[:, :m] = a[:, :m] + k[:, None] * a[:, m - 1::-1]
        a[:, m] = k
        refl[:, m] = k
        err = err * (1.0 - k * k)
    return a, err, refl


def _autocorr(frames: np.ndarray, order: int) -> np.ndarray:
    """Lags 0..order of each row, float64 (n, order + 1)."""
    L = frames.shape[1]
    return np.stack([np.einsum("ij,ij->i", frames[:, :L - k], frames[:, k:])
                     for k in range(order + 1)], axis=1)


def block_features(signal: np.ndarray, emphasised: np.ndarray, bounds: np.ndarray,
                   compiled: bool = True) -> tuple:
    """Energy and LPC of consecutive blocks.

    Parameters
    ----------
    signal : ndarray, float (N,)
        The samples (16 kHz) from ``bounds[0]`` on.
    emphasised : ndarray, float (N,)
        The same samples after pre-emphasis.
    bounds : ndarray, int64 (n + 1,)
        Block boundaries relative to the start of ``signal`` (``bounds[0] == 0``).
    compiled : bool
        Use the compiled kernel (_blocks.py); False runs the numpy reference below.

    Returns
    -------
    energy : ndarray, float64 (n,)
        e_i of eq. 8 (mean square, full scale 1).
    lpc : ndarray, float64 (n, 10)
        a_1..a_10 per block.
    refl : ndarray, float64 (n, 10)
        The reflection coefficients k_1..k_10 of the same recursion.
    """
    n = len(bounds) - 1
    energy = np.zeros(max(n, 0), np.float64)
    lpc = np.zeros((max(n, 0), LPC_ORDER), np.float64)
    refl = np.zeros((max(n, 0), LPC_ORDER), np.float64)
    if n <= 0:
        return energy, lpc, refl
    lengths = np.diff(bounds)
    if compiled and lengths.max() - lengths.min() <= 1:
        from ._blocks import block_lpc

        lmin = int(lengths.min())
        win = np.zeros((2, lmin + 1), np.float64)
        win[0, :lmin] = np.hamming(lmin)
        win[1] = np.hamming(lmin + 1)
        block_lpc(np.ascontiguousarray(signal, np.float64),
                  np.ascontiguousarray(emphasised, np.float64), np.asarray(bounds, np.int64),
                  win, LPC_ORDER, NOISE_FLOOR_REL, NOISE_FLOOR_ABS, energy, lpc, refl)
        return energy, lpc, refl
    for L in np.unique(lengths):
        sel = np.flatnonzero(lengths == L)
        idx = bounds[sel][:, None] + np.arange(L)[None, :]
        raw = signal[idx].astype(np.float64)
        energy[sel] = np.mean(raw * raw, axis=1)                        # eq. 8
        win = emphasised[idx].astype(np.float64) * np.hamming(L)[None, :]
        r = _autocorr(win, LPC_ORDER)
        r[:, 0] = r[:, 0] * (1.0 + NOISE_FLOOR_REL) + NOISE_FLOOR_ABS
        lpc[sel], _, refl[sel] = levinson(r)
    return energy, lpc, refl


def energy_db(energy: np.ndarray) -> np.ndarray:
    """10 log10(e + 1e-10): block energy in dB re full scale, float64 (n,)."""
    return 10.0 * np.log10(np.asarray(energy, np.float64) + ENERGY_FLOOR)


class PeakTracker:
    """A running peak of the block energy (dB) that falls by ``fall_db`` per block.

    ``peak_t = max(initial_db - fall_db * t, max_{k <= t} (e_k - fall_db * (t - k)))``, causal,
    computed for many blocks at once; the state carries across calls (streaming).

    Parameters
    ----------
    initial_db : float
        Peak assumed before the first block (a typical speech level, dB re full scale).
    fall_db : float
        Fall per block, dB.
    """

    def __init__(self, initial_db: float = -15.0, fall_db: float = 0.05):
        self.fall = float(fall_db)
        self._best = float(initial_db)   # max of (e_k + fall * k) so far
        self._t = 0

    def update(self, e_db: np.ndarray) -> np.ndarray:
        """Peaks for the next blocks, float64 (n,) dB."""
        e_db = np.asarray(e_db, np.float64)
        t = self._t + np.arange(len(e_db))
        acc = np.maximum.accumulate(np.concatenate([[self._best], e_db + self.fall * t]))[1:]
        if len(e_db):
            self._best = float(acc[-1])
        self._t += len(e_db)
        return acc - self.fall * t


class FeatureExtractor:
    """Streaming block features: push 16 kHz samples, get the features of complete blocks.

    Parameters
    ----------
    fps : float
        Blocks per second (the output frame rate).
    rate : int
        Sample rate of the pushed samples (16000).
    peak_initial_db, peak_fall_db : float
        See ``PeakTracker``.
    """

    #: Inputs longer than this many samples are processed in pieces of this size.
    PIECE = 1 << 16

    def __init__(self, fps=30.0, rate: int = 16000, peak_initial_db: float = -15.0,
                 peak_fall_db: float = 0.05):
        self.fps, self.rate = fps, int(rate)
        fps_fraction(fps)
        self._raw = np.zeros(0, np.float64)     # samples from _start on (not yet in a block)
        self._emph = np.zeros(0, np.float64)
        self._last = 0.0                        # last raw sample (pre-emphasis memory)
        self._start = 0                         # global index of _raw[0]
        self._block = 0                         # index of the next block
        self.peak = PeakTracker(peak_initial_db, peak_fall_db)

    @property
    def blocks_done(self) -> int:
        return self._block

    def _next_len(self) -> int:
        b = block_boundaries(self._block, self._block + 1, self.fps, self.rate)
        return int(b[1] - self._start)

    def _empty(self) -> dict:
        z1, z10 = np.zeros(0), np.zeros((0, LPC_ORDER))
        return {"energy": z1, "energy_db": z1, "peak_db": z1, "lpc": z10, "reflection": z10,
                "inputs": np.zeros((0, N_FEATURES)), "inputs_reflection": np.zeros((0, N_FEATURES))}

    def feed(self, samples) -> dict:
        """Push float (n,) samples; return features of the blocks completed.

        Returns
        -------
        dict with
            ``energy`` float64 (k,) eq. 8; ``energy_db`` float64 (k,) dB re full scale;
            ``peak_db`` float64 (k,) running peak; ``lpc`` float64 (k, 10);
            ``reflection`` float64 (k, 10) k_1..k_10;
            ``inputs`` float64 (k, 11) the paper's network inputs (energy_db - peak_db, a_1..a_10);
            ``inputs_reflection`` float64 (k, 11) the same with k_1..k_10 instead of a_1..a_10.
        """
        x = np.asarray(samples, dtype=np.float32)
        if len(x) > self.PIECE:
            # Long inputs go through in pieces: the same result (the extractor is streaming),
            # but temporaries stay in cache instead of paging through hundreds of MB.
            parts = [self.feed(x[i:i + self.PIECE]) for i in range(0, len(x), self.PIECE)]
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        if len(x):
            # float64 so the first sample of a chunk (which uses the previous chunk's last
            # sample) is rounded exactly like every other sample
            x64 = x.astype(np.float64)
            emph = np.empty_like(x64)
            emph[0] = x64[0] - PRE_EMPHASIS * self._last
            emph[1:] = x64[1:] - PRE_EMPHASIS * x64[:-1]
            self._last = float(x64[-1])
            self._raw = np.concatenate([self._raw, x64])
            self._emph = np.concatenate([self._emph, emph])
        end = self._start + len(self._raw)
        if end - self._start < self._next_len():
            return self._empty()
        # How many whole blocks fit: b(i) grows by about rate/fps per block.
        per = float(self.rate / self.fps)
        k = max(0, int((end - self._start) / per) + 2)
        b = block_boundaries(self._block, self._block + k, self.fps, self.rate)
        k = int(np.searchsorted(b, end, side="right")) - 1
        b = b[:k + 1] - self._start
        energy, lpc, refl = block_features(self._raw, self._emph, b)
        cut = int(b[-1]) if k > 0 else 0
        self._raw, self._emph = self._raw[cut:], self._emph[cut:]
        self._start += cut
        self._block += max(k, 0)
        e_db = energy_db(energy)
        peak = self.peak.update(e_db)
        return {"energy": energy, "energy_db": e_db, "peak_db": peak, "lpc": lpc,
                "reflection": refl,
                "inputs": np.concatenate([(e_db - peak)[:, None], lpc], axis=1),
                "inputs_reflection": np.concatenate([(e_db - peak)[:, None], refl], axis=1)}


def features(samples, fps=30.0, rate: int = 16000) -> dict:
    """Features of every complete block of a 16 kHz signal (see ``FeatureExtractor.feed``).

    A trailing partial block (shorter than one block) is not analysed.
    """
    return FeatureExtractor(fps, rate).feed(samples)
