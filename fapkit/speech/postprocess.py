"""Post-processing of the network output (paper section 5) and conversion to FAPU.

1. Speech pauses are detected from the block energy (``detect_pauses``): a block is a pause
   when its energy is below an absolute floor or far below the running speech peak.
2. In pauses the parameters decay towards the neutral face (0): ``p_t = p_s * d**(t - s)``
   where ``s`` is the last speech block and ``d = exp(-1 / (fps * tau))`` ("the animation
   parameters are slowly decreased to zero", section 5). Written with the exponent from the
   last speech block, so chunked (streaming) and one-shot runs do the same arithmetic.
   (Before the decay, with weights whose ``meta["bilabial_closure"]`` is set, open_jaw is
   scaled down where the viseme head says /p b m/: ``bilabial_closure``.)
3. The low-pass filter ``h = [1/4, 1/2, 1/4]`` (eq. 9) removes the block-to-block jitter of
   the independent per-block estimates; the ends are padded by repeating the first/last frame.
4. The halved normalised outputs are doubled, limited to each FAP's typical range
   (spec/faps.csv typical_min/typical_max) and scaled to FAPU (``stream.normalization_scale``).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import spec
from ..stream import normalization_scale
from .network import OUTPUT_FAPS

#: Eq. 9.
LOWPASS = (0.25, 0.5, 0.25)
#: Default pause detector: below -55 dB full scale, or 35 dB under the running peak.
PAUSE_FLOOR_DB = -55.0
PAUSE_RELATIVE_DB = 35.0
#: Default decay time constant in pauses, seconds.
PAUSE_TAU = 0.03


def detect_pauses(energy_db, peak_db, floor_db: float = PAUSE_FLOOR_DB,
                  relative_db: float = PAUSE_RELATIVE_DB) -> np.ndarray:
    """Pause flag per block, bool (n,).

    Parameters
    ----------
    energy_db : ndarray, float (n,)
        Block energy (eq. 8) in dB re full scale.
    peak_db : ndarray, float (n,)
        Running speech peak (features.PeakTracker), dB.
    """
    e = np.asarray(energy_db, np.float64)
    return e < np.maximum(floor_db, np.asarray(peak_db, np.float64) - relative_db)


def decay_factor(fps: float, tau: float = PAUSE_TAU) -> float:
    """Per-frame decay ``exp(-1 / (fps * tau))`` (tau in seconds; 0 -> immediate neutral)."""
    return float(np.exp(-1.0 / (fps * tau))) if tau > 0 else 0.0


class PauseDecay:
    """Causal pause decay (module doc, step 2), with state for streaming.

    Parameters
    ----------
    d : float
        Per-frame factor in [0, 1).
    """

    def __init__(self, d: float):
        self.d = float(d)
        self.base = None        # value at the last speech frame, float64 (k,)
        self.last = -1          # global index of the last speech frame (-1: none yet)
        self.t = 0              # global index of the next frame

    def apply(self, y: np.ndarray, pause: np.ndarray) -> np.ndarray:
        """y float (n, k) network outputs, pause bool (n,) -> decayed float64 (n, k)."""
        y = np.asarray(y, np.float64)
        n = len(y)
        if self.base is None:
            self.base = np.zeros(y.shape[1])    # the neutral face before any speech
        if n == 0:
            return y.copy()
        t = self.t + np.arange(n)
        speech = ~np.asarray(pause, bool)
        last_local = np.maximum.accumulate(np.where(speech, np.arange(n), -1))
        last = np.where(last_local >= 0, self.t + last_local, self.last)
        base = np.where((last_local >= 0)[:, None], y[np.maximum(last_local, 0)], self.base)
        k = (t - last).astype(np.float64)
        # d**k underflows to subnormal numbers after a few hundred frames, which are slow:
        # below 1e-30 the face is neutral anyway
        with np.errstate(under="ignore"):
            factor = np.where(k * np.log(max(self.d, 1e-300)) < -69.0, 0.0, self.d ** np.minimum(k, 1e4))
        out = np.where(speech[:, None], y, base * factor[:, None])
        if speech.any():
            j = int(np.flatnonzero(speech)[-1])
            self.base, self.last = y[j].copy(), self.t + j
        self.t += n
        return out


def bilabial_closure(y: np.ndarray, p_pp: np.ndarray, strength: float) -> np.ndarray:
    """Close the jaw on /p b m/: open_jaw (column 0) times ``clip(1 - strength * p_pp, 0, 1)``.

    The five FAPs of the paper cannot press the lips together; on the head the lips close
    when the jaw is nearly shut and FAP 1 says PP (whose target presses them). So where the
    viseme head gives PP a probability ``p_pp``, the jaw is brought towards closed.

    y : float (n, 5) network outputs; p_pp : float (n,) in [0, 1]. Returns float64 (n, 5).
    """
    out = np.array(y, np.float64, copy=True)
    out[:, 0] *= np.clip(1.0 - float(strength) * np.asarray(p_pp, np.float64), 0.0, 1.0)
    return out


def lowpass(p: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Eq. 9 filter over rows of ``p`` given the row before the first and after the last.

    p : float (n, k); before, after : float (k,). Returns float64 (n, k).
    """
    pad = np.concatenate([np.asarray(before, np.float64)[None], np.asarray(p, np.float64),
                          np.asarray(after, np.float64)[None]])
    h0, h1, h2 = LOWPASS
    return h0 * pad[:-2] + h1 * pad[1:-1] + h2 * pad[2:]


@lru_cache(maxsize=None)
def _limits() -> tuple:
    idx = [spec.fap(n).index for n in OUTPUT_FAPS]
    scale = normalization_scale()[idx]
    lo = spec.bound_column("typical_min")[idx] / scale
    hi = spec.bound_column("typical_max")[idx] / scale
    return scale, lo, hi


def halved_to_normalised(y: np.ndarray) -> np.ndarray:
    """Undo the training halving and limit to the typical range: float64 (n, 5) in [-1, 1]."""
    _, lo, hi = _limits()
    return np.clip(2.0 * np.asarray(y, np.float64), lo, hi)


def normalised_to_fapu(normalised: np.ndarray) -> np.ndarray:
    """Normalised (n, 5) FAPs 3, 6, 7, 12, 13 -> int32 (n, 5) FAPU (rounded)."""
    scale, _, _ = _limits()
    return np.rint(np.asarray(normalised, np.float64) * scale).astype(np.int32)
