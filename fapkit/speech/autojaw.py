"""``auto``'s open_jaw: a linear combination of the phonetic and the network estimates of a frame,
fitted by least squares to forced-alignment references of real speech.

The two estimators err differently (a misheard phone against a smooth acoustic guess). A fixed
blend of their jaws (0.4 network) gained open_jaw r 0.824 -> 0.842 on Drascula val; a linear
function of everything both give for a frame gains more (val 0.827 -> 0.840, train 0.798 ->
0.814, with the /p b m/ closures of this version), because the lip FAPs and the visemes of each
say something about the jaw the jaw column alone does not (an /m/ recognised next to an open
vowel, a network viseme that disagrees with the phone). ``tools/fit_auto_jaw.py`` fits the
weights (``weights/auto_jaw.npz``, its command and corpus in the model card).

Features of a frame (``features``): the phonetic FAPs of ``phonetic.OUTPUT_FAPS`` and the
network's five (FAPU / ``SCALE``), the FAP 1 viseme_select1 of each as a one-hot of the 15
visemes, and 1. Frames where the phonetic jaw is closed (pauses, /p b m/: ``closed``) keep it,
so the combination never opens a pause or a bilabial.
"""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np

from .. import spec
from ..errors import FapkitError

#: FAPU per feature unit (keeps the features near 1 for the ridge term).
SCALE = 500.0
#: The shipped weights (fapkit/speech/weights/).
FILE = "auto_jaw.npz"
#: Ridge term of the fit (frames weigh ~10^5 against it: it only tames unused one-hot columns).
RIDGE = 10.0
#: open_jaw at or under this share of its typical maximum is closed (pauses, /p b m/, the closure
#: ramps): those frames keep the phonetic jaw.
CLOSED_SHARE = 0.02


def n_features(n_phonetic: int, n_network: int) -> int:
    return n_phonetic + n_network + 2 * spec.NUM_VISEMES + 1


def features(phonetic_values, phonetic_viseme, network_values, network_viseme) -> np.ndarray:
    """The features of ``n`` frames, float64 (n, ``n_features``).

    Parameters
    ----------
    phonetic_values : float (n, p) FAPU, the phonetic estimator's OUTPUT_FAPS columns
    phonetic_viseme : int (n,), its viseme_select1
    network_values : float (n, 5) FAPU, the network's FAPs 3, 6, 7, 12, 13
    network_viseme : int (n,), its viseme_select1
    """
    pv = np.asarray(phonetic_values, np.float64)
    nv = np.asarray(network_values, np.float64)
    eye = np.eye(spec.NUM_VISEMES)
    one_hot = lambda v: eye[np.clip(np.asarray(v, np.int64), 0, spec.NUM_VISEMES - 1)]  # noqa: E731
    return np.hstack([pv / SCALE, nv / SCALE, one_hot(phonetic_viseme), one_hot(network_viseme),
                      np.ones((len(pv), 1))])


def fit(X, y, ridge: float = RIDGE) -> np.ndarray:
    """Least-squares weights (ridge ``ridge``) of ``y`` (n,) on the features ``X`` (n, k)."""
    X = np.asarray(X, np.float64)
    return np.linalg.solve(X.T @ X + ridge * np.eye(X.shape[1]), X.T @ np.asarray(y, np.float64))


def closed(phonetic_jaw) -> np.ndarray:
    """Frames whose phonetic jaw is closed (pauses, /p b m/, the closure ramps), bool (n,)."""
    return np.asarray(phonetic_jaw, np.float64) <= CLOSED_SHARE * spec.fap("open_jaw").typical_max


def combine(phonetic_jaw, X, w) -> np.ndarray:
    """open_jaw (FAPU, float64 (n,)): ``X @ w`` (not below 0), the phonetic jaw where it is closed."""
    p = np.asarray(phonetic_jaw, np.float64)
    return np.where(closed(p), p, np.maximum(np.asarray(X, np.float64) @ w, 0.0))


@lru_cache(maxsize=1)
def weights() -> np.ndarray:
    """The shipped weights, float64 (k,) (read once)."""
    src = resources.files("fapkit.speech") / "weights" / FILE
    try:
        with src.open("rb") as fh, np.load(fh, allow_pickle=False) as z:
            w = z["w"].astype(np.float64)
    except (FileNotFoundError, KeyError, ValueError, OSError) as exc:
        raise FapkitError(f"{src}: cannot read auto's jaw weights ({exc})") from None
    w.flags.writeable = False
    return w


def save(path, w, meta: dict) -> None:
    """Write weights and their provenance (``meta``, JSON) to ``path`` (temp file renamed)."""
    from .._files import atomic_output
    with atomic_output(path) as f:
        np.savez(f, w=np.asarray(w, np.float64), meta=np.array(json.dumps(meta, sort_keys=True)))
