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


# ------------------------------------------------------------------ lip FAPs
#: The lip FAPs the phonetic estimator writes besides the paper's five (spec/faps.csv numbers):
#: inner lip mid and side points (4, 5, 8-11), protrusion (16, 17), and the outer lip mid and
#: side points (51, 52, 55-58). The outer corners (53, 54, 59, 60) are left out on purpose: on
#: fapkit's head they follow the inner corners 6, 7, 12, 13 (face/deform.py ``_FOLLOWERS``),
#: so sending both would move each corner twice; the corners' shape is in ``VISEME_TARGETS``.
LIP_FAPS = (4, 5, 8, 9, 10, 11, 16, 17, 51, 52, 55, 56, 57, 58)

#: Lip FAP targets per viseme, in FAPU (MNS: every FAP of LIP_FAPS is in MNS), signs as the
#: spec/faps.csv directions (4, 8, 9, 51, 55, 56 positive = upper lip down; 5, 10, 11, 52, 57,
#: 58 positive = lower lip up; 16, 17 positive = forward). They are the lips' own motion on top
#: of the jaw's (the lower lip rides on open_jaw): fapkit's own numbers, chosen on the generic
#: head (1024 MNS = the mouth-nose distance) from what the visemes look like:
#: PP presses the lips a little together and forward (the closure against the jaw is
#: ``JAW_COMPENSATION``); FF tucks the lower lip back under the upper teeth (they sit 360 MNS
#: behind the neutral lips on the generic head) and lifts the upper lip off them; CH, RR, oh, ou
#: round and protrude (ou most: /uw w/); ih (/iy ih y/) pulls the lips thin against the teeth
#: (its spread is the corner stretch of VISEME_TARGETS); open vowels lift the upper lip a little
#: off the teeth. Side points (8-11, 55-58) move about 0.8 of the mid point (the lip's curve);
#: outer points move with the inner ones except where the lip rolls (FF, CH).
#: Columns: 4, 5, 8, 9, 10, 11, 16, 17, 51, 52, 55, 56, 57, 58 (LIP_FAPS).
LIP_TARGETS = {
    #       4     5     8     9    10    11    16    17    51    52    55    56    57    58
    "sil": (0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0),
    "PP":  (60,   80,   50,   50,   60,   60,   60,   60,   40,   60,   30,   30,   50,   50),
    "FF":  (-100, 60,   -80,  -80,  50,   50,   -330, 0,    -90,  0,    -70,  -70,  0,    0),
    "TH":  (-60,  0,    -50,  -50,  0,    0,    0,    0,    -50,  0,    -40,  -40,  0,    0),
    "DD":  (-40,  0,    -30,  -30,  0,    0,    0,    0,    -30,  0,    -25,  -25,  0,    0),
    "kk":  (-20,  0,    -15,  -15,  0,    0,    0,    0,    -15,  0,    -10,  -10,  0,    0),
    "CH":  (-100, -60,  -80,  -80,  -50,  -50,  280,  300,  -120, -80,  -95,  -95,  -65,  -65),
    "SS":  (-50,  -30,  -40,  -40,  -25,  -25,  0,    0,    -40,  -25,  -30,  -30,  -20,  -20),
    "nn":  (-40,  0,    -30,  -30,  0,    0,    0,    0,    -30,  0,    -25,  -25,  0,    0),
    "RR":  (-40,  -20,  -30,  -30,  -15,  -15,  180,  200,  -40,  -20,  -30,  -30,  -15,  -15),
    "aa":  (-60,  0,    -50,  -50,  0,    0,    0,    0,    -50,  0,    -40,  -40,  0,    0),
    "E":   (-50,  0,    -40,  -40,  0,    0,    0,    0,    -40,  0,    -30,  -30,  0,    0),
    "ih":  (-40,  -20,  -30,  -30,  -15,  -15,  -50,  -50,  -30,  -15,  -25,  -25,  -10,  -10),
    "oh":  (-40,  -30,  -30,  -30,  -25,  -25,  250,  250,  -40,  -30,  -30,  -30,  -25,  -25),
    "ou":  (-60,  -60,  -50,  -50,  -50,  -50,  400,  420,  -60,  -60,  -50,  -50,  -50,  -50),
}

#: Lip closure against the jaw: on /p b m/ the lips close whatever the jaw does (the jaw is a
#: little open there from the neighbouring vowels' coarticulation), and on /f v/ the lower lip
#: reaches the upper teeth. The lips' FAPs then get ``factor x open_jaw`` (FAPU) on top of the
#: blend, weighted by a closure gate that is 1 over the whole consonant (``CLOSURE_TAU`` tails).
#: Per viseme: (upper-lip factor for 4, 8, 9, 51, 55, 56; lower-lip factor for 5, 10, 11, 52,
#: 57, 58). On the generic head the lower inner lip moves 1.25 MNS per MNS of open_jaw (it sits
#: further from the jaw pivot than the chin); 0.3 + 1.0 closes it with room to spare, and the
#: head's lip contact (face/deform.py) takes up the excess, as real lips press together.
JAW_COMPENSATION = {"PP": (0.3, 1.0), "FF": (0.0, 1.0)}
#: Tail time constant (s) of the closure gate: short, as lips close in 20-40 ms.
CLOSURE_TAU = 0.015
#: Pause ramp (s) of the lip FAPs: lips move faster than the jaw (20-40 ms), so they take
#: their shape within a consonant that follows or precedes a pause.
LIP_PAUSE_CLOSURE_S = 0.03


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


def viseme_trajectories(segments, times, pause_closure: float = PAUSE_CLOSURE_S,
                        reach: float | None = None) -> tuple:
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
    reach : float, optional
        Segments further than this (s) from a time do not count there (their weight is below
        ``exp(-reach / DOMINANCE_TAU)``): a stream computed in pieces then gives the frames of
        one call on the whole (the phonetic estimator uses 0.5 s). None: every segment.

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
    start, end, names, dom = _dominance(segments, times, reach)
    tgt = np.array([(VISEME_TARGETS[v][0], VISEME_TARGETS[v][1], VISEME_TARGETS[v][1],
                     VISEME_TARGETS[v][2], VISEME_TARGETS[v][2]) for v in names])
    fap = (dom @ tgt) / np.maximum(dom.sum(axis=1, keepdims=True), 1e-300)
    if pause_closure > 0:
        fap *= _pause_gate(start, end, names, times, pause_closure)[:, None]
    inside = (times[:, None] >= start[None, :]) & (times[:, None] < end[None, :])
    seg = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
    nums = np.array([viseme_number(v) for v in names])
    vis = np.where(seg >= 0, nums[np.maximum(seg, 0)], 0)
    return fap, vis


def _dominance(segments, times, reach=None) -> tuple:
    """(start (S,), end (S,), names, dominance float64 (n, S)) of viseme segments at ``times``
    (the blend weights of ``viseme_trajectories``)."""
    start = np.array([s[0] for s in segments], np.float64)
    end = np.array([s[1] for s in segments], np.float64)
    names = [s[2] for s in segments]
    alpha = np.array([DOMINANCE.get(v, DOMINANCE_DEFAULT) for v in names])
    centre, half = 0.5 * (start + end), 0.25 * (end - start)
    dist = np.maximum(0.0, np.abs(times[:, None] - centre[None, :]) - half[None, :])
    dom = alpha[None, :] * np.exp(-dist / DOMINANCE_TAU)
    if reach is not None:
        dom[dist > reach] = 0.0
    return start, end, names, dom


def lip_target_matrix() -> np.ndarray:
    """``LIP_TARGETS`` as an array: float64 (15, len(LIP_FAPS)), FAPU; row = viseme number."""
    out = np.zeros((N_VISEMES, len(LIP_FAPS)))
    for name, row in LIP_TARGETS.items():
        out[viseme_number(name)] = row
    return out


def lip_trajectories(segments, times, open_jaw, pause_closure: float = LIP_PAUSE_CLOSURE_S,
                     reach: float | None = None, closure=None) -> np.ndarray:
    """Coarticulated lip FAPs (``LIP_FAPS``) from viseme segments, in FAPU.

    The same dominance blend and pause gate as ``viseme_trajectories`` over ``LIP_TARGETS``,
    plus the closure against the jaw (``JAW_COMPENSATION``): for each /p b m/ (/f v/) segment a
    gate ``c(t) = exp(-max(0, |t - centre| - duration / 2) / CLOSURE_TAU)`` (1 over the whole
    consonant), and the upper (lower) lip FAPs get ``max over segments of c x factor`` times
    ``open_jaw``, so the lips meet (the lower lip reaches the teeth) even while the jaw is a
    little open from the neighbouring vowels.

    Parameters
    ----------
    segments : list of (start_s, end_s, viseme_name)
    times : ndarray, float (n,), seconds
    open_jaw : ndarray, float (n,), FAPU (MNS)
        The jaw at the same times (FAP 3 of ``viseme_trajectories`` times its scale).
    pause_closure : float
        As for ``viseme_trajectories``; by default ``LIP_PAUSE_CLOSURE_S``, shorter than the
        jaw's, so a consonant next to a pause (the /f/ of a first "front") is shaped.
    reach : float, optional
        As for ``viseme_trajectories``.
    closure : ndarray, float (n,) in [0, 1], optional
        A further /p b m/ closure gate at the times, from another detector than the segments
        (``phonetic.network_closure``); the lips close against the jaw by PP's factors where
        it (or a /p b m/ segment) is 1.

    Returns
    -------
    ndarray, float64 (n, len(LIP_FAPS)), FAPU
    """
    times = np.asarray(times, np.float64)
    out = np.zeros((len(times), len(LIP_FAPS)))
    if not segments:
        return out
    start, end, names, dom = _dominance(segments, times, reach)
    tgt = np.array([LIP_TARGETS[v] for v in names], np.float64)
    out = (dom @ tgt) / np.maximum(dom.sum(axis=1, keepdims=True), 1e-300)
    upper = np.isin(LIP_FAPS, _UPPER_LIP)
    lower = np.isin(LIP_FAPS, _LOWER_LIP)
    cu, cl = np.zeros(len(times)), np.zeros(len(times))
    for a, b, v in zip(start, end, names):
        if v in JAW_COMPENSATION:
            ku, kl = JAW_COMPENSATION[v]
            dist = np.maximum(0.0, np.abs(times - 0.5 * (a + b)) - 0.5 * (b - a))
            c = np.exp(-dist / CLOSURE_TAU)
            if reach is not None:
                c[dist > reach] = 0.0
            cu, cl = np.maximum(cu, ku * c), np.maximum(cl, kl * c)
    if closure is not None:
        ku, kl = JAW_COMPENSATION["PP"]
        c = np.asarray(closure, np.float64)
        cu, cl = np.maximum(cu, ku * c), np.maximum(cl, kl * c)
    jaw = np.maximum(np.asarray(open_jaw, np.float64), 0.0)
    out[:, upper] += (cu * jaw)[:, None]
    out[:, lower] += (cl * jaw)[:, None]
    if pause_closure > 0:
        out *= _pause_gate(start, end, names, times, pause_closure)[:, None]
    return out


# Upper and lower lip FAPs of LIP_FAPS (spec/faps.csv: feature points 2.2, 2.6, 2.7, 8.1, 8.5,
# 8.6 are on the upper lip; 2.3, 2.8, 2.9, 8.2, 8.7, 8.8 on the lower).
_UPPER_LIP = (4, 8, 9, 51, 55, 56)
_LOWER_LIP = (5, 10, 11, 52, 57, 58)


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


def fap1_from_probabilities(prob: np.ndarray, pause: np.ndarray | None = None,
                            pp_min: float | None = None) -> np.ndarray:
    """FAP 1 fields from the viseme head's probabilities (network.viseme_probabilities).

    viseme_select1/2 are the two most probable visemes, viseme_blend = 63 * p1 / (p1 + p2)
    (63 = only viseme_select1); pauses give ``sil``. With ``pp_min``, a frame outside a pause
    whose PP probability is at least that is PP alone (blend 63), most probable or not: the
    head's PP is what presses the lips together, and the viseme head hears /p b m/ at
    probabilities well under the vowels' (estimator.PP_MIN_PROBABILITY has the figures).

    Parameters
    ----------
    prob : ndarray, float (n, 15)
    pause : ndarray, bool (n,), optional
    pp_min : float, optional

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
    if pp_min is not None:
        pp = viseme_number("PP")
        press = prob[:, pp] >= pp_min
        out[press, 0] = pp
        out[press, 2] = blend_max
    if pause is not None:
        p = np.asarray(pause, bool)
        out[p, 0] = _sil()
        out[p, 1] = _sil()
        out[p, 2] = blend_max
    return out


def fap1_from_segments(segments, times, pause_closure: float = PAUSE_CLOSURE_S,
                       reach: float | None = None) -> np.ndarray:
    """FAP 1 fields from viseme segments (the phonetic estimator: the visemes are known).

    viseme_select1 is the viseme of the segment containing each time, viseme_select2 the
    other viseme of greatest dominance there (``viseme_trajectories``' blend weights, summed
    per viseme), viseme_blend = 63 x w1 / (w1 + w2) of their dominances (63 = select1 only).
    Where the pause gate is below one half (in and next to silences) the viseme is ``sil``.

    Parameters
    ----------
    segments : list of (start_s, end_s, viseme_name)
    times : ndarray, float (n,), seconds
    pause_closure, reach : float
        As for ``viseme_trajectories``.

    Returns
    -------
    ndarray, int32 (n, 4)
        viseme_select1, viseme_select2, viseme_blend, viseme_def (0).
    """
    times = np.asarray(times, np.float64)
    blend_max = spec.high_level_fields(1)[2].max
    out = np.zeros((len(times), 4), np.int32)
    out[:, 0] = out[:, 1] = _sil()
    out[:, 2] = blend_max
    if not segments or not len(times):
        return out
    start, end, names, dom = _dominance(segments, times, reach)
    nums = np.array([viseme_number(v) for v in names])
    per = np.zeros((len(times), N_VISEMES))
    np.add.at(per.T, nums, dom.T)              # dominance summed per viseme, (n, 15)
    inside = (times[:, None] >= start[None, :]) & (times[:, None] < end[None, :])
    seg = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
    s1 = np.where(seg >= 0, nums[np.maximum(seg, 0)], np.argmax(per, axis=1))
    rest = per.copy()
    rest[np.arange(len(times)), s1] = -1.0
    s2 = np.argmax(rest, axis=1)
    w1 = per[np.arange(len(times)), s1]
    w2 = np.maximum(rest[np.arange(len(times)), s2], 0.0)
    blend = np.rint(blend_max * w1 / np.maximum(w1 + w2, 1e-300)).astype(np.int32)
    out[:, 0], out[:, 1], out[:, 2] = s1, s2, blend
    gate = (_pause_gate(start, end, names, times, pause_closure) if pause_closure > 0
            else np.ones(len(times)))
    quiet = (gate < 0.5) | (s1 == _sil())
    out[quiet, 0] = out[quiet, 1] = _sil()
    out[quiet, 2] = blend_max
    return out
