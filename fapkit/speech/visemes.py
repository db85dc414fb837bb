"""Visemes for the speech producer: phone -> viseme, viseme mouth targets, coarticulation,
and FAP 1 (viseme_select1/2, viseme_blend) from estimated mouth FAPs.

Viseme numbers and names are the standard's (spec/visemes.csv, data-model.md section 6). The
mouth shape of each viseme in the five FAPs the network estimates is fapkit's own choice
(``VISEME_TARGETS``; the standard gives no numbers), in the paper's normalised units
(fraction of each FAP's typical range, stream.normalization_scale). The same table makes the
synthetic training targets (tools/make_speech_corpus.py) and classifies estimates back into
visemes, so the two stay consistent.

FAP 1 from speech, two ways: when the weights carry a viseme classifier head (a second small
network on the same inputs, trained by cross-entropy on the frame's viseme from the phone
timings; ``fap1_from_probabilities``), the two most probable visemes and their probability
ratio; otherwise (``fap1_from_mouth``) the nearest two viseme targets to the estimated
(normalised) mouth FAPs, by Euclidean distance in (open_jaw, mean stretch, mean raise), the
nearer one weighted by inverse distance. viseme_blend 63 = only viseme_select1
(data-model.md section 5). In speech pauses the viseme is ``sil``.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import spec

# (open_jaw, stretch_cornerlip, raise_cornerlip) as fractions of the typical range; stretch and
# raise are the same for the left and right corner (FAPs 6/7 and 12/13, positive = outwards /
# upwards per spec/faps.csv direction). fapkit's own values, chosen from the viseme examples.
VISEME_TARGETS = {
    "sil": (0.00, 0.00, 0.00),
    "PP": (0.02, -0.05, 0.00),
    "FF": (0.08, 0.00, 0.05),
    "TH": (0.12, 0.05, 0.00),
    "DD": (0.14, 0.08, 0.02),
    "kk": (0.18, 0.05, 0.00),
    "CH": (0.12, -0.20, 0.00),
    "SS": (0.06, 0.12, 0.03),
    "nn": (0.12, 0.06, 0.02),
    "RR": (0.14, -0.15, 0.00),
    "aa": (0.55, 0.08, 0.00),
    "E": (0.35, 0.20, 0.05),
    "ih": (0.22, 0.28, 0.10),
    "oh": (0.42, -0.25, -0.05),
    "ou": (0.20, -0.35, -0.05),
}

#: Number of visemes (spec/visemes.csv: 0..14).
N_VISEMES = 15

#: Dominance strength per viseme class: bilabial closure and silence dominate their
#: neighbours (lips must close), vowels dominate the jaw, other consonants yield.
DOMINANCE = {"sil": 1.5, "PP": 1.5, "FF": 1.0, "aa": 1.0, "E": 1.0, "ih": 1.0, "oh": 1.0,
             "ou": 1.0, "CH": 0.8, "RR": 0.7}
DOMINANCE_DEFAULT = 0.5
#: Time constant (s) of the exponential tails of each dominance function.
DOMINANCE_TAU = 0.04
#: Pause closure (s): the mouth is neutral (closed) throughout a silence and moves there over
#: this much of the neighbouring speech (a smoothstep ramp; ``viseme_trajectories``). 0 turns
#: it off (the dominance blend alone, whose speech tails reach into the pause: the targets of
#: fapkit's first shipped weights).
PAUSE_CLOSURE_S = 0.08

# ARPAbet (Festival radio phone set, CMU ARCTIC labels) -> viseme name(s); diphthongs move
# between two visemes over their duration.
PHONE_VISEMES = {
    "pau": "sil", "sil": "sil", "h#": "sil", "ssil": "sil", "sp": "sil", "#": "sil",
    "p": "PP", "b": "PP", "m": "PP", "em": "PP",
    "f": "FF", "v": "FF",
    "th": "TH", "dh": "TH",
    "t": "DD", "d": "DD", "dx": "DD",
    "k": "kk", "g": "kk", "ng": "kk", "hh": "kk",
    "ch": "CH", "jh": "CH", "sh": "CH", "zh": "CH",
    "s": "SS", "z": "SS",
    "n": "nn", "l": "nn", "el": "nn", "en": "nn", "nx": "nn",
    "r": "RR", "er": "RR", "axr": "RR",
    "aa": "aa", "ae": "aa", "ah": "aa",
    "eh": "E", "ax": "E",
    "ih": "ih", "iy": "ih", "y": "ih", "ix": "ih",
    "ao": "oh",
    "uh": "ou", "uw": "ou", "w": "ou",
    "ay": ("aa", "ih"), "aw": ("aa", "ou"), "ey": ("E", "ih"), "ow": ("oh", "ou"),
    "oy": ("oh", "ih"),
}


def viseme_number(name: str) -> int:
    """Viseme number (0..14) of a viseme name, from spec/visemes.csv."""
    return spec.viseme(name).number


@lru_cache(maxsize=None)
def _target_matrix() -> tuple:
    numbers, rows = [], []
    for name, (jaw, stretch, rais) in VISEME_TARGETS.items():
        numbers.append(viseme_number(name))
        rows.append((jaw, stretch, stretch, rais, rais))
    numbers, rows = np.array(numbers), np.array(rows, np.float64)
    numbers.setflags(write=False)
    rows.setflags(write=False)
    return numbers, rows


def target_matrix() -> tuple:
    """Viseme targets as arrays.

    Returns
    -------
    numbers : ndarray, int (15,)
        Viseme numbers.
    targets : ndarray, float64 (15, 5)
        Normalised FAPs 3, 6, 7, 12, 13 per viseme.
    """
    numbers, rows = _target_matrix()
    return numbers.copy(), rows.copy()


def phones_to_visemes(phones) -> list:
    """Split phone segments into viseme segments.

    Parameters
    ----------
    phones : iterable of (start_s, end_s, phone)
        Phone timings in seconds, ARPAbet names (case-insensitive; stress digits ignored).

    Returns
    -------
    list of (start_s, end_s, viseme_name)
        Unknown phones raise KeyError naming the phone.
    """
    out = []
    for start, end, ph in phones:
        key = ph.lower().rstrip("012")
        if key not in PHONE_VISEMES:
            raise KeyError(f"phone {ph!r} has no viseme mapping")
        v = PHONE_VISEMES[key]
        if isinstance(v, tuple):
            mid = 0.5 * (start + end)
            out += [(start, mid, v[0]), (mid, end, v[1])]
        else:
            out.append((start, end, v))
    return out


def viseme_trajectories(segments, times, pause_closure: float = PAUSE_CLOSURE_S) -> tuple:
    """Coarticulated mouth FAP targets from viseme segments (dominance-function blending).

    Each segment ``s`` pulls the mouth towards its target ``T_s`` with a dominance
    ``D_s(t) = alpha_s * exp(-max(0, |t - c_s| - d_s / 4) / tau)`` (flat over the middle half of
    the segment, exponential tails of ``DOMINANCE_TAU``); the mouth is
    ``sum_s D_s T_s / sum_s D_s`` (Cohen-Massaro-style blending), so transitions are smooth and
    short segments are undershot, as in real speech.

    Pauses: the blend alone lets the tails of the last and first speech phones reach into a
    silence, so the mouth is still closing in its first frames and already opening in its last
    ones. With ``pause_closure`` > 0 the blend is multiplied by ``g = smoothstep(dist /
    pause_closure)``, ``dist`` the distance (s) to the nearest silence (``sil`` segments, and
    the time before the first / after the last segment): the mouth is neutral throughout a
    pause and closes (opens) smoothly over the last (first) ``pause_closure`` seconds of
    speech, as a speaker's lips are together at the start of a pause.

    Parameters
    ----------
    segments : list of (start_s, end_s, viseme_name)
    times : ndarray, float (n,), seconds
    pause_closure : float
        Ramp length in seconds (default ``PAUSE_CLOSURE_S``); 0 for the blend alone.

    Returns
    -------
    fap : ndarray, float64 (n, 5)
        Normalised FAPs 3, 6, 7, 12, 13 ([-1, 1] of the typical range).
    viseme : ndarray, int64 (n,)
        The viseme whose segment contains each time (0 = sil outside all segments).
    """
    times = np.asarray(times, np.float64)
    if not segments:
        return np.zeros((len(times), 5)), np.zeros(len(times), np.int64)
    start = np.array([s[0] for s in segments], np.float64)
    end = np.array([s[1] for s in segments], np.float64)
    names = [s[2] for s in segments]
    tgt = np.array([(VISEME_TARGETS[v][0], VISEME_TARGETS[v][1], VISEME_TARGETS[v][1],
                     VISEME_TARGETS[v][2], VISEME_TARGETS[v][2]) for v in names])
    alpha = np.array([DOMINANCE.get(v, DOMINANCE_DEFAULT) for v in names])
    centre, half = 0.5 * (start + end), 0.25 * (end - start)
    dist = np.maximum(0.0, np.abs(times[:, None] - centre[None, :]) - half[None, :])
    dom = alpha[None, :] * np.exp(-dist / DOMINANCE_TAU)
    fap = (dom @ tgt) / np.maximum(dom.sum(axis=1, keepdims=True), 1e-300)
    if pause_closure > 0:
        fap *= _pause_gate(start, end, names, times, pause_closure)[:, None]
    inside = (times[:, None] >= start[None, :]) & (times[:, None] < end[None, :])
    seg = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
    nums = np.array([viseme_number(v) for v in names])
    vis = np.where(seg >= 0, nums[np.maximum(seg, 0)], 0)
    return fap, vis


def _pause_gate(start, end, names, times, ramp) -> np.ndarray:
    """``smoothstep(dist / ramp)`` per time, float64 (n,): 0 in silences (and before the first
    / after the last segment), rising to 1 at ``ramp`` seconds from the nearest silence."""
    sil = np.array([v == "sil" for v in names])
    s0 = np.concatenate([[-np.inf], start[sil], [end.max()]])
    s1 = np.concatenate([[start.min()], end[sil], [np.inf]])
    dist = np.maximum(0.0, np.maximum(s0[None, :] - times[:, None], times[:, None] - s1[None, :]))
    x = np.clip(dist.min(axis=1) / ramp, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@lru_cache(maxsize=None)
def _sil() -> int:
    return viseme_number("sil")


def fap1_from_mouth(normalised: np.ndarray, pause: np.ndarray | None = None) -> np.ndarray:
    """FAP 1 fields from estimated mouth FAPs (nearest-two-targets classifier, module doc).

    Parameters
    ----------
    normalised : ndarray, float (n, 5)
        FAPs 3, 6, 7, 12, 13 normalised to [-1, 1] of the typical range.
    pause : ndarray, bool (n,), optional
        Frames in a speech pause: reported as viseme ``sil`` with blend 63.

    Returns
    -------
    ndarray, int32 (n, 4)
        viseme_select1, viseme_select2, viseme_blend (0..63), viseme_def (0).
    """
    y = np.asarray(normalised, np.float64)
    numbers, tg = _target_matrix()
    # Collapse to (jaw, mean stretch, mean raise) so left/right asymmetry does not count twice.
    def reduce(a):
        return np.stack([a[:, 0], 0.5 * (a[:, 1] + a[:, 2]), 0.5 * (a[:, 3] + a[:, 4])], axis=1)
    d = np.linalg.norm(reduce(y)[:, None, :] - reduce(tg)[None, :, :], axis=2)
    order = np.argsort(d, axis=1, kind="stable")[:, :2]
    d1 = np.take_along_axis(d, order[:, :1], 1)[:, 0]
    d2 = np.take_along_axis(d, order[:, 1:2], 1)[:, 0]
    blend_max = spec.high_level_field("viseme_blend").max    # spec/high_level_fields.csv
    blend = np.rint(blend_max * d2 / np.maximum(d1 + d2, 1e-12)).astype(np.int32)
    out = np.zeros((len(y), 4), np.int32)
    out[:, 0] = numbers[order[:, 0]]
    out[:, 1] = numbers[order[:, 1]]
    out[:, 2] = blend
    if pause is not None:
        p = np.asarray(pause, bool)
        sil = _sil()
        out[p, 0] = sil
        out[p, 1] = sil
        out[p, 2] = blend_max
    return out


def fap1_from_probabilities(prob: np.ndarray, pause: np.ndarray | None = None) -> np.ndarray:
    """FAP 1 fields from the viseme head's probabilities (network.viseme_probabilities).

    viseme_select1/2 are the two most probable visemes, viseme_blend = 63 * p1 / (p1 + p2)
    (63 = only viseme_select1); pauses give ``sil``.

    Parameters
    ----------
    prob : ndarray, float (n, 15)
    pause : ndarray, bool (n,), optional

    Returns
    -------
    ndarray, int32 (n, 4)
    """
    prob = np.asarray(prob, np.float64)
    order = np.argsort(-prob, axis=1, kind="stable")[:, :2]
    p1 = np.take_along_axis(prob, order[:, :1], 1)[:, 0]
    p2 = np.take_along_axis(prob, order[:, 1:2], 1)[:, 0]
    blend_max = spec.high_level_field("viseme_blend").max
    out = np.zeros((len(prob), 4), np.int32)
    out[:, 0] = order[:, 0]          # column k is viseme number k
    out[:, 1] = order[:, 1]
    out[:, 2] = np.rint(blend_max * p1 / np.maximum(p1 + p2, 1e-12)).astype(np.int32)
    if pause is not None:
        p = np.asarray(pause, bool)
        out[p, 0] = _sil()
        out[p, 1] = _sil()
        out[p, 2] = blend_max
    return out
