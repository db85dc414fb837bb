"""Speech / pause detection per block for real recordings (a noise-floor tracker, streaming).

Why not the energy rule alone: ``postprocess.detect_pauses`` calls a block a pause when its
energy is below -55 dBFS or 35 dB under the running peak. Real recordings have a noise floor
(room noise, hum, a fan, codec artefacts) well above that, breaths, and reverberation tails;
there the mouth stayed open in pauses. This detector decides per block of ``1 / fps`` s (the
network's blocks, features.block_boundaries) from measurements of one FFT of the block
(Hann window, the block's own samples):

* **energy** ``e`` (dB re full scale) of the block above ``HIGHPASS_HZ`` (150 Hz; mains hum
  at 50/60 Hz and room rumble carry little speech), by Parseval from the spectrum;
* **noise floor** ``f``: minimum statistics, the minimum over the last ``FLOOR_WINDOW_S``
  seconds of ``e`` averaged (in power) over ``FLOOR_SMOOTH`` blocks (the minimum of single
  blocks sits under a steady noise, whose block energies scatter). Where the energy in the
  window spans ``STATIONARY_DB`` or more (not a steady noise alone), the floor is kept
  ``FLOOR_BELOW_LEVEL_DB`` under the running peak of ``e`` (falling ``LEVEL_FALL_DB`` per
  block), so that speech from the first block on is not taken for the floor;
* **voicing** ``v``: the largest normalised autocorrelation at lags of pitch 80-400 Hz of the
  block's band ``HIGHPASS_HZ``-``VOICING_BAND_HZ``, spectrally tilted by ``1 - WHITEN z^-1``
  (so that low-pass noise such as a fan is not periodic) and corrected for the window: a
  periodic block scores near 1, noise near 0.

With ``V`` the running peak of ``e`` over voiced blocks: a block is **loud** when
``e > f + LOUD_DB``, ``e > ABS_FLOOR_DB`` and (once ``V`` is known) ``e > V - QUIET_DB``;
**voiced** when ``e > f + VOICED_DB`` and ``v > VOICING``, or loud and ``e > V - STRONG_DB``
(a vowel in heavy noise, where the periodicity is masked). A block is **speech** when it is
voiced, or loud and within ``HANGOVER`` blocks after a voiced block (word-final fricatives and
stops) or right before one (``lookahead=1``: a word-initial consonant). Unvoiced sound away
from voicing (breaths, clicks, fan and codec noise, the diffuse end of a reverberation tail),
sound far under the speech level and anything near the floor are pauses. Every threshold is
relative to the floor or to the speech level, so speech opens at any level from -40 to
0 dBFS. The rule, its thresholds (chosen on the ``train`` clips of the Drascula corpus under
added recording conditions) and the comparison with webrtcvad are in
``fapkit/speech/weights/MODEL_CARD.md`` ("Pauses").

Limits: in continuous speech without a pause for longer than the floor window, the deepest
troughs between syllables can become the floor and count as pauses (the mouth closes there);
a steady periodic hum louder than the speech's troughs is speech-like and is only told apart
by the floor (it is there all the time).

Latency: with ``lookahead=1`` the decision for block ``i`` is made when block ``i + 1`` is
complete, inside the estimator's budget (the context network waits for block ``i + 1``
anyway); ``lookahead=0`` is causal.

API
---
``speech_mask(samples16, fps=30.0) -> bool (n_blocks,)``: one call on a whole signal
(16 kHz float samples, full scale +-1); ``True`` = speech. ``n_blocks`` is the number of
complete blocks (corpus.n_blocks), the same frames as the estimator and the training targets.

``SpeechDetector(fps=30.0, lookahead=1)``: streaming; ``feed(samples16) -> bool (k,)``
returns the decisions that became final (in block order, from block 0 on), ``flush() -> bool
(k,)`` the rest. Feeding in chunks of any size gives the same flags as ``speech_mask``.
``SpeechDetector.detail`` (after ``keep_detail=True``) keeps the per-block energy, floor and
voicing for plots and tests.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy import fft as sfft

from ..errors import ArgumentError
from ._blocks import peak_normalised, windowed_blocks
from .features import block_boundaries, fps_fraction

RATE = 16000
#: High-pass corner of the analysed signal, Hz (hum and rumble out, speech in).
HIGHPASS_HZ = 150.0
#: Minimum-statistics window, s.
FLOOR_WINDOW_S = 1.5
#: Blocks averaged (power) before the minimum is taken.
FLOOR_SMOOTH = 3
#: The floor stays this far under the running speech level, dB (speech from the first block).
FLOOR_BELOW_LEVEL_DB = 15.0
#: ... but only when the energy in the window spans this much, dB (not steady noise or hum).
STATIONARY_DB = 6.0
#: Fall of the running level per block, dB.
LEVEL_FALL_DB = 0.1
#: A block is loud this far above the floor, dB.
LOUD_DB = 8.0
#: A periodic block counts as voiced this far above the floor, dB.
VOICED_DB = 4.0
#: Absolute floor, dB re full scale (below: digital silence, dither).
ABS_FLOOR_DB = -80.0
#: Voicing threshold (normalised autocorrelation peak, pitch 80-400 Hz).
VOICING = 0.55
#: Pitch range searched, Hz.
PITCH_HZ = (80.0, 400.0)
#: Band of the voicing autocorrelation, Hz (from HIGHPASS_HZ up).
VOICING_BAND_HZ = 4000.0
#: Loud unvoiced blocks after a voiced one that still count as speech.
HANGOVER = 4
#: Spectral tilt of the voicing band, ``1 - WHITEN z^-1`` (0 = none).
WHITEN = 0.7
#: A loud block this close to the voiced level is speech even without periodicity, dB.
STRONG_DB = 10.0
#: Blocks further than this under the voiced level are never loud, dB.
QUIET_DB = 25.0


class SpeechDetector:
    """Streaming speech / pause decisions per block (module doc).

    Parameters
    ----------
    fps : float
        Blocks per second (the estimator's frame rate).
    lookahead : int
        0 (causal) or 1 (decide block ``i`` when block ``i + 1`` is complete).
    keep_detail : bool
        Keep the per-block measurements in ``detail`` (dict of lists of float, one value per
        analysed block: ``energy_db``, ``floor_db``, ``voicing``).
    """

    def __init__(self, fps=30.0, lookahead: int = 1, keep_detail: bool = False):
        fps_fraction(fps)
        if lookahead not in (0, 1):
            raise ArgumentError(f"SpeechDetector: lookahead must be 0 or 1, got {lookahead!r}")
        self.fps, self.lookahead = fps, int(lookahead)
        self._buf = np.zeros(0, np.float32)      # samples from _start on (not yet in a block)
        self._start = 0
        self._block = 0                          # next block to analyse
        self._win = max(1, int(round(FLOOR_WINDOW_S * float(fps))))
        self._hist = np.zeros(0, np.float64)     # the last _win - 1 smoothed block energies
        self._recent = np.zeros(0, np.float64)   # the last FLOOR_SMOOTH - 1 block powers
        self._level = -np.inf                    # running peak (dB) before the next block
        self._vlevel = -np.inf                   # the same over voiced blocks
        self._last_voiced = -(1 << 40)           # block index of the last voiced block
        self._pending = None                     # (loud, voiced) of the block not yet decided
        self._decided = 0
        self._cache = {}
        self._next_end = None                    # end sample of block _block (when known)
        self.keep_detail = keep_detail
        self.detail = {"energy_db": [], "floor_db": [], "voicing": []}

    @property
    def blocks_decided(self) -> int:
        return self._decided

    # ------------------------------------------------------------------ measurements
    def _plan(self, L: int) -> dict:
        """Per block length: Hann window, FFT size, band bins, whitening weights, the
        window's own normalised autocorrelation at the pitch lags (module doc)."""
        if L not in self._cache:
            # long enough for no wrap-around at the longest lag, a size of 2^k or 3 * 2^k
            need = L + RATE / PITCH_HZ[0] + 1
            nfft = min(1 << int(np.ceil(np.log2(need))), 3 << int(np.ceil(np.log2(need / 3))))
            k0 = int(np.ceil(HIGHPASS_HZ * nfft / RATE))
            ktop = int(VOICING_BAND_HZ * nfft / RATE)
            sub = RATE * 2 * ktop / nfft                 # rate of the band autocorrelation
            lo, hi = int(np.floor(sub / PITCH_HZ[1])), int(np.ceil(sub / PITCH_HZ[0]))
            w = np.hanning(L + 2)[1:-1]
            om = np.pi * np.arange(ktop + 1) / (nfft / 2)
            tilt = 1.0 + WHITEN ** 2 - 2.0 * WHITEN * np.cos(om)     # |1 - a e^-jw|^2
            tilt[:k0] = 0.0
            pw = np.abs(np.fft.rfft(w, nfft)[:ktop + 1]) ** 2
            rw = np.fft.irfft(pw, 2 * ktop)
            # Parseval: sum (w x)^2 = (|X_0|^2 + 2 sum |X_k|^2 + |X_N/2|^2) / N
            scale = np.full(nfft // 2 + 1, 2.0)
            scale[0] = scale[-1] = 1.0
            scale[:k0] = 0.0
            self._cache[L] = {"w": w.astype(np.float32), "nfft": nfft, "ktop": ktop, "lags": (lo, hi),
                              "tilt": tilt, "rw": rw[lo:hi + 1] / rw[0],
                              "escale": scale / (nfft * np.sum(w * w))}
        return self._cache[L]

    def _measure(self, x: np.ndarray, b: np.ndarray) -> tuple:
        """Energy (dB, above HIGHPASS_HZ) of the blocks with boundaries ``b`` (relative to x),
        from one FFT per block, and a function ``voicing(mask)`` giving the voicing of the
        blocks where ``mask`` is True (nan elsewhere) from the same spectra."""
        lengths = np.diff(b)
        n = len(lengths)
        e = np.empty(n)
        groups = []
        for L in np.unique(lengths):
            sel = np.flatnonzero(lengths == L)
            p = self._plan(int(L))
            L = int(L)
            # the windowed blocks written into a zero-padded buffer: scipy.fft pads an
            # rfft(a, n) input by a slow copy of its own (the same numbers, about 2x the time)
            frames = np.zeros((len(sel), p["nfft"]), np.float32)
            windowed_blocks(x, b[sel].astype(np.int64), p["w"], frames)
            # single precision (scipy.fft keeps it; about 3x faster than numpy's double FFT
            # here) is far finer than the thresholds
            spec = sfft.rfft(frames, axis=1, overwrite_x=True)
            del frames
            power = spec.real ** 2 + spec.imag ** 2
            del spec
            e[sel] = 10.0 * np.log10(power.astype(np.float64) @ p["escale"] + 1e-12)
            groups.append((sel, p, power))

        def voicing(mask: np.ndarray) -> np.ndarray:
            v = np.full(n, np.nan)
            for sel, p, power in groups:
                keep = mask[sel]
                if not keep.any():
                    continue
                rows = sel[keep]
                pw = power[keep, :p["ktop"] + 1] if not keep.all() else power[:, :p["ktop"] + 1]
                r = sfft.irfft(pw * p["tilt"].astype(np.float32), 2 * p["ktop"], axis=1)
                lo, hi = p["lags"]
                out = np.empty(len(rows))
                peak_normalised(r, lo, hi, p["rw"], out)
                v[rows] = out
            return v

        return e, voicing

    def _floor(self, e: np.ndarray) -> np.ndarray:
        """Minimum statistics over the window, under the running level (module doc)."""
        # the minimum of single blocks sits a few dB under a steady noise or hum (their block
        # energies scatter): take it over the mean power of FLOOR_SMOOTH blocks
        pw = np.concatenate([self._recent, 10.0 ** (e / 10.0)])
        m = FLOOR_SMOOTH
        csum = np.concatenate([[0.0], np.cumsum(pw)])
        idx = np.arange(len(self._recent), len(pw))
        lo = np.maximum(idx - (m - 1), 0)
        es = 10.0 * np.log10((csum[idx + 1] - csum[lo]) / (idx + 1 - lo))
        self._recent = pw[-(m - 1):] if m > 1 else pw[:0]
        h = np.concatenate([self._hist, es])
        k = len(self._hist)
        short = max(0, self._win - 1 - k)
        windows = np.lib.stride_tricks.sliding_window_view(
            np.concatenate([np.full(short, np.nan), h]), self._win)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)     # all-nan start windows
            mins = np.nanmin(windows, axis=1)
            spread = np.nanmax(windows, axis=1) - mins
        self._hist = h[-(self._win - 1):] if self._win > 1 else h[:0]
        t = np.arange(1, len(e) + 1)
        # level_i = max(level_before - fall * i, max_{j <= i} e_j - fall * (i - j))
        acc = np.maximum.accumulate(np.concatenate([[self._level], e + LEVEL_FALL_DB * t]))
        level = acc[1:] - LEVEL_FALL_DB * t
        self._level = float(level[-1]) if len(e) else self._level
        # the cap only where the window is not stationary: steady noise or hum alone must not
        # be taken for speech because no quieter block has been seen yet
        cap = np.where(spread >= STATIONARY_DB, level - FLOOR_BELOW_LEVEL_DB, np.inf)
        return np.minimum(mins, cap), level

    def _voiced_level(self, ev: np.ndarray) -> np.ndarray:
        """Running peak of ``ev`` (dB; -inf where not voiced), falling LEVEL_FALL_DB per block."""
        t = np.arange(1, len(ev) + 1)
        acc = np.maximum.accumulate(np.concatenate([[self._vlevel], ev + LEVEL_FALL_DB * t]))
        vl = acc[1:] - LEVEL_FALL_DB * t
        if len(ev):
            self._vlevel = float(vl[-1])
        return vl

    # ------------------------------------------------------------------ decisions
    def _decide(self, loud: np.ndarray, voiced: np.ndarray, final: bool) -> np.ndarray:
        """Speech flags for the blocks now decidable (state carried across calls)."""
        if self._pending is not None:
            loud = np.concatenate([[self._pending[0]], loud])
            voiced = np.concatenate([[self._pending[1]], voiced])
            self._pending = None
        n = len(loud)
        if n == 0:
            return np.zeros(0, bool)
        idx = self._decided + np.arange(n)
        lastv = np.maximum.accumulate(np.where(voiced, idx, -(1 << 40)))
        lastv = np.maximum(lastv, self._last_voiced)
        speech = voiced | (loud & (idx - lastv <= HANGOVER))
        m = n
        if self.lookahead:
            nxt = np.zeros(n, bool)
            nxt[:-1] = voiced[1:]
            speech = speech | (loud & nxt)
            if not final:
                m = n - 1                      # the last block waits for its successor
                self._pending = (bool(loud[-1]), bool(voiced[-1]))
        if m > 0:
            self._last_voiced = int(lastv[m - 1])
        self._decided += m
        return speech[:m]

    def _analyse(self, final: bool) -> np.ndarray:
        end = self._start + len(self._buf)
        per = float(RATE / self.fps)
        k = max(0, int((end - self._start) / per) + 2)
        b = block_boundaries(self._block, self._block + k, self.fps, RATE)
        k = int(np.searchsorted(b, end, side="right")) - 1
        if k <= 0:
            return self._decide(np.zeros(0, bool), np.zeros(0, bool), final)
        b = b[:k + 1] - self._start
        e, voicing = self._measure(self._buf, b)
        floor, level = self._floor(e)
        audible = e > ABS_FLOOR_DB
        loud = (e > floor + LOUD_DB) & audible
        # the voicing is used only here: measured only where it can decide (all for detail)
        maybe = (e > floor + VOICED_DB) & audible
        v = voicing(np.ones(len(e), bool) if self.keep_detail else maybe)
        voiced = maybe & (v > VOICING)
        vl = self._voiced_level(np.where(voiced, e, -np.inf))
        known = np.isfinite(vl)              # no voiced block yet: no speech level to compare
        loud &= ~known | (e > vl - QUIET_DB)
        voiced |= loud & known & (e > vl - STRONG_DB)
        if self.keep_detail:
            self.detail["energy_db"].extend(e.tolist())
            self.detail["floor_db"].extend(floor.tolist())
            self.detail["voicing"].extend(v.tolist())
        cut = int(b[-1])
        self._buf = self._buf[cut:]
        self._start += cut
        self._block += k
        return self._decide(loud, voiced, final)

    #: Inputs longer than this are analysed in pieces (bounded temporaries).
    PIECE = 1 << 18

    def feed(self, samples16) -> np.ndarray:
        """Push float (n,) samples at 16 kHz; return the speech flags now final, bool (k,)."""
        x = np.asarray(samples16, np.float32).reshape(-1)
        if len(x) > self.PIECE:
            return np.concatenate([self.feed(x[i:i + self.PIECE])
                                   for i in range(0, len(x), self.PIECE)])
        if len(x):
            self._buf = np.concatenate([self._buf, x])
        if self._next_end is None:
            self._next_end = int(block_boundaries(self._block, self._block + 1, self.fps, RATE)[1])
        if self._start + len(self._buf) < self._next_end:
            return np.zeros(0, bool)           # no block completed (small streaming chunks)
        self._next_end = None
        return self._analyse(final=False)

    def flush(self) -> np.ndarray:
        """End of input: the flags of the blocks still undecided (a partial block is dropped)."""
        return self._analyse(final=True)


def speech_mask(samples16, fps=30.0, lookahead: int = 1) -> np.ndarray:
    """Speech (True) or pause per complete block of a 16 kHz signal, bool (n_blocks,).

    Parameters
    ----------
    samples16 : array_like, float (n,)
        Mono samples at 16 kHz, full scale +-1.
    fps : float
        Blocks per second (blocks as features.block_boundaries).
    lookahead : int
        See ``SpeechDetector`` (the result is the same for 0 and 1 except that 1 also
        opens the block before a voiced one).
    """
    det = SpeechDetector(fps, lookahead)
    return np.concatenate([det.feed(samples16), det.flush()])
