"""What an FBA I-plane period is and how the encoder plans one: quantisation, alphabets,
default and new bounds, the adaptive models, the high-level fields, and the encoder's choices
(which new bounds to send, the RDO residuals). ``spec/fba-bitstream.md`` sections 3-5 and
Decisions D1, D8, D15.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ... import spec
from ...errors import EncodeError
from .. import _arith
from ._syntax import BOUND, BOUND_MARKER_EVERY, GROUPS

#: A bound is sent as m * RANGE_DELTA steps with m in a 5-bit field.
MAX_BOUND_M = spec.MAX_BOUND_STEPS // spec.RANGE_DELTA
RANGE_DELTA = spec.RANGE_DELTA
NUM_FAPS = spec.NUM_FAPS
#: First low-level column (FAP 3, 0-based).
FIRST_LOW_COLUMN = spec.FIRST_LOW_LEVEL - 1
#: Quantiser step of each FAP, the table's QP (68,) int64.
QUANT_STEPS = spec.quant_steps().astype(np.int64)


def _round_out(v: np.ndarray) -> np.ndarray:
    # Default bounds are rounded outward to a multiple of RANGE_DELTA (profile
    # "Quantisation and alphabets": 680 -> 720).
    v = np.asarray(v, np.int64)
    return np.sign(v) * (-(-np.abs(v) // RANGE_DELTA)) * RANGE_DELTA


# Default bounds in quantiser steps, (68,) int64 (0 for FAP 1/2).
DEFAULT_I_MAX = _round_out(spec.bound_column("i_max"))
DEFAULT_I_MIN = _round_out(spec.bound_column("i_min"))
DEFAULT_P_MAX = _round_out(spec.bound_column("p_max"))
DEFAULT_P_MIN = _round_out(spec.bound_column("p_min"))


@dataclass(frozen=True)
class HighLevelCoded:
    """One arithmetic-coded high-level field."""
    fap: int          # 1 or 2
    name: str
    index: int        # position in the viseme (4,) or expression (6,) array
    min: int
    max: int
    quantised: bool
    p_range: int
    model: int        # 0..6, the field's model number among the seven


def _high_level_fields():
    out, raw = [], {1: [], 2: []}
    for fapno in (1, 2):
        for f in spec.high_level_fields(fapno):
            if f.coded == "ae":
                out.append(HighLevelCoded(fapno, f.name, f.index, f.min, f.max, f.quantised,
                                          f.p_range, len(out)))
            else:
                raw[fapno].append(f)
    return tuple(out), raw


#: The arithmetic-coded high-level fields, and per FAP (1, 2) the raw 1-bit ones.
HL_CODED, HL_RAW = _high_level_fields()
VISEME_CODED = tuple(f for f in HL_CODED if f.fap == 1)
EXPRESSION_CODED = tuple(f for f in HL_CODED if f.fap == 2)
#: The largest blend / intensity (the quantised fields), looked up by name.
HL_QUANTISED_MAX = next(f.max for f in HL_CODED if f.name == "viseme_blend")

# Model numbering inside one I-plane period: low-level column c has I model c and P model
# 68 + c; high-level field h has I model 136 + h and P model 143 + h.
_P_BASE = NUM_FAPS
_HL_I_BASE = 2 * NUM_FAPS
_HL_P_BASE = 2 * NUM_FAPS + len(HL_CODED)
_N_MODELS = 2 * NUM_FAPS + 2 * len(HL_CODED)


def quantise(x, qstep):
    """``q(x) = sign(x) * floor(|x| / qstep + 1/2)`` (round half away from zero), exact in
    integers: ``floor((2|x| + qstep) / (2 qstep))``. int64 arrays."""
    x = np.asarray(x, np.int64)
    return np.sign(x) * ((2 * np.abs(x) + qstep) // (2 * qstep))


def quantise_int(x: int, qstep: int) -> int:
    """``quantise`` of one Python int."""
    s = -1 if x < 0 else 1
    return s * ((2 * abs(x) + qstep) // (2 * qstep))


def hl_levels(fap_quant: int) -> int:
    # Blend and intensities: n = (63 + fap_quant // 2) // fap_quant, 63 when fap_quant = 0.
    top = HL_QUANTISED_MAX
    return top if fap_quant == 0 else (top + fap_quant // 2) // fap_quant


def alphabet(fap_quant, b_min, b_max):
    """Alphabet bounds ``(lo, hi)`` in steps from bounds in steps (profile "Quantisation and
    alphabets"): ``lo = -((-min) // fap_quant)``, ``hi = max // fap_quant``; the bounds
    themselves when fap_quant is 0. int64 arrays."""
    if fap_quant == 0:
        return b_min, b_max
    return -((-b_min) // fap_quant), b_max // fap_quant


def symbol_limit(fap_quant: int) -> int:
    """The largest |symbol| any bound can give: ``hi = (31 * 60) // fap_quant`` (D1)."""
    return spec.MAX_BOUND_STEPS // fap_quant if fap_quant else spec.MAX_BOUND_STEPS


def qsteps(fap_quant: int) -> np.ndarray:
    """The quantiser step of every FAP at ``fap_quant`` (68,) int64: QP * fap_quant, or 1."""
    return (QUANT_STEPS * fap_quant) if fap_quant else np.ones(NUM_FAPS, np.int64)


# --------------------------------------------------------------------------- period layout
class Period:
    """What an I-plane sets up for itself and the P-planes after it: fap_quant, mask,
    alphabets, quantiser steps and freshly reset adaptive models.

    Bounds are (68,) int64 arrays in quantiser steps (multiples of 60, min <= 0 <= max).
    """

    def __init__(self, fap_quant, mask, i_max, i_min, p_max, p_min):
        self.fap_quant = fap_quant
        self.mask = mask
        self.cols = np.flatnonzero(mask[FIRST_LOW_COLUMN:]).astype(np.int64) + FIRST_LOW_COLUMN
        self.vis = bool(mask[0])
        self.exp = bool(mask[1])
        c = self.cols
        self.qstep = (QUANT_STEPS[c] * fap_quant) if fap_quant else np.ones(len(c), np.int64)
        self.lo_i, self.hi_i = alphabet(fap_quant, i_min[c], i_max[c])
        self.lo_p, self.hi_p = alphabet(fap_quant, p_min[c], p_max[c])
        self.hl_levels = hl_levels(fap_quant)
        self.hl_qstep = fap_quant if fap_quant else 1
        sizes = np.ones(_N_MODELS, np.int64)
        sizes[c] = self.hi_i - self.lo_i + 1
        sizes[_P_BASE + c] = self.hi_p - self.lo_p + 1
        for f in HL_CODED:
            if f.quantised:
                sizes[_HL_I_BASE + f.model] = self.hl_levels + 1
                sizes[_HL_P_BASE + f.model] = 2 * self.hl_levels + 1
            else:
                sizes[_HL_I_BASE + f.model] = f.max - f.min + 1
                sizes[_HL_P_BASE + f.model] = 2 * f.p_range + 1
        self.models = _arith.Models(sizes)   # all models reset at every I-plane
        self.ids_i = c.copy()
        self.ids_p = c + _P_BASE
        self.vis_ids_i = np.array([_HL_I_BASE + f.model for f in VISEME_CODED], np.int64)
        self.vis_ids_p = self.vis_ids_i + len(HL_CODED)
        self.exp_ids_i = np.array([_HL_I_BASE + f.model for f in EXPRESSION_CODED], np.int64)
        self.exp_ids_p = self.exp_ids_i + len(HL_CODED)

    # High-level fields: symbol <-> reconstruction (profile "High-level fields").
    def hl_encode(self, fields, values, prev, intra):
        """Symbols (int64 (k,)) and reconstructions (list of int) of one field group."""
        syms = np.empty(len(fields), np.int64)
        rec = []
        for j, f in enumerate(fields):
            v = int(values[f.index])
            if f.quantised:
                qs, n = self.hl_qstep, self.hl_levels
                if intra:
                    q = quantise_int(v, qs)
                    syms[j] = q
                    r = q * qs
                else:
                    q = quantise_int(v - prev[j], qs)
                    syms[j] = q + n
                    r = prev[j] + q * qs
                r = min(max(r, f.min), f.max)  # clamp: 63 at fap_quant 2 gives 64
            else:
                syms[j] = v - f.min if intra else v - prev[j] + f.p_range
                r = v
            rec.append(r)
        return syms, rec

    def hl_decode(self, fields, syms, prev, intra):
        """Reconstructions from symbols; None for a select out of its range (corrupt)."""
        rec = []
        for j, f in enumerate(fields):
            s = int(syms[j])
            if f.quantised:
                qs, n = self.hl_qstep, self.hl_levels
                r = s * qs if intra else prev[j] + (s - n) * qs
                r = min(max(r, f.min), f.max)
            else:
                r = s + f.min if intra else prev[j] + s - f.p_range
                if not f.min <= r <= f.max:
                    return None, f
            rec.append(r)
        return rec, None


# --------------------------------------------------------------------------- bounds choice
def _ceil_div(a, b):
    return -(-a // b)


def _lg2_rising(n, m):
    """log2(n (n+1) ... (n+m-1)): the part of an adaptive model's cost that depends on its
    alphabet size n when it codes m symbols (frequencies start at 1; halving ignored)."""
    from scipy.special import gammaln
    n = np.asarray(n, np.float64)
    return (gammaln(n + m) - gammaln(n)) / math.log(2)


def choose_bounds(fap_quant, mode, cols, q_i, q_p, p_need=None, force_sends=None):
    """The four bound arrays (68,) int64 in steps, and which of them are sent (D8).

    ``mode``: "tight" or "max" (always send +-1860). ``q_i`` int64 (k,): the I-plane's
    symbols; ``q_p`` int64 (T, k): the P residuals. ``p_need``: optional ``(lo, hi)`` int64
    (k,) residuals (steps) the P bounds must carry besides those of ``q_p`` (used by the RDO
    runs). ``force_sends``: four bools that replace the choice (tools/bench_codec.py --floor).
    """
    step = fap_quant if fap_quant else 1      # a bound of m carries m * 60 // step symbols
    i_max, i_min = DEFAULT_I_MAX.copy(), DEFAULT_I_MIN.copy()
    p_max, p_min = DEFAULT_P_MAX.copy(), DEFAULT_P_MIN.copy()
    if mode == "max":
        for b, s in ((i_max, 1), (i_min, -1), (p_max, 1), (p_min, -1)):
            b[cols] = s * MAX_BOUND_M * RANGE_DELTA
        return i_max, i_min, p_max, p_min, (True, True, True, True)

    def alphabet_size(m_max, m_min):
        # alphabet size for bounds given as m values (int64 arrays over cols)
        hi = (m_max * RANGE_DELTA) // step if fap_quant else m_max * RANGE_DELTA
        lo = (m_min * RANGE_DELTA) // step if fap_quant else m_min * RANGE_DELTA
        return hi + lo + 1

    k = len(cols)
    flag_cost = BOUND.bits * k + sum(_ceil_div(len(g), BOUND_MARKER_EVERY) for g in GROUPS[1:])
    need = [_ceil_div(np.maximum(q_i, 0) * step, RANGE_DELTA),
            _ceil_div(np.maximum(-q_i, 0) * step, RANGE_DELTA)]
    default = [DEFAULT_I_MAX[cols] // RANGE_DELTA, -DEFAULT_I_MIN[cols] // RANGE_DELTA]
    n_p = len(q_p)
    if n_p:
        need += [_ceil_div(np.maximum(q_p.max(axis=0), 0) * step, RANGE_DELTA),
                 _ceil_div(np.maximum(-q_p.min(axis=0), 0) * step, RANGE_DELTA)]
    else:
        need += [np.zeros(k, np.int64), np.zeros(k, np.int64)]
    if p_need is not None:
        need[2] = np.maximum(need[2], _ceil_div(np.maximum(p_need[1], 0) * step, RANGE_DELTA))
        need[3] = np.maximum(need[3], _ceil_div(np.maximum(-p_need[0], 0) * step, RANGE_DELTA))
    default += [DEFAULT_P_MAX[cols] // RANGE_DELTA, -DEFAULT_P_MIN[cols] // RANGE_DELTA]
    send = [False] * 4
    for a, b, cost_fn in ((0, 1, lambda n: np.log2(n)), (2, 3, lambda n: _lg2_rising(n, n_p))):
        best = None
        for send_a in (False, True):
            for send_b in (False, True):
                if (not send_a and np.any(need[a] > default[a])) or \
                        (not send_b and np.any(need[b] > default[b])):
                    continue
                if a == 2 and n_p == 0 and (send_a or send_b):
                    continue
                if force_sends is not None and (send_a, send_b) != (force_sends[a], force_sends[b]):
                    continue
                ma = need[a] if send_a else default[a]
                mb = need[b] if send_b else default[b]
                c = float(np.sum(cost_fn(alphabet_size(ma, mb)))) + flag_cost * (send_a + send_b)
                if best is None or c < best[0] - 1e-9:
                    best = (c, send_a, send_b)
        if best is None:
            raise EncodeError(f"the forced new-bound flags {force_sends} cannot carry these values")
        send[a], send[b] = best[1], best[2]
    out = [i_max, i_min, p_max, p_min]
    for t in range(4):
        if send[t]:
            out[t][cols] = (need[t] if t % 2 == 0 else -need[t]) * RANGE_DELTA
    return i_max, i_min, p_max, p_min, tuple(send)


# --------------------------------------------------------------------------- RDO
def rdo_period(fap_quant, rdo, choose, cols, qs, q_i, x, q_p, limit):
    """RDO residuals of one period's P-planes (spec/fba-bitstream.md D15).

    ``choose(cols, q_i, q_p, p_need=None)`` gives the bounds as ``choose_bounds`` does;
    ``x`` int64 (T, k): the P-planes' values (FAPU); ``q_p`` int64 (T, k): the plain
    quantiser's residuals. Returns the residuals (T', k) and reconstructions (T', k) of
    the first T' <= T P-planes (fewer when an RDO residual would exceed ``limit``: the
    next I-plane then starts there) and the bounds as ``choose`` gives them.

    The models the costs come from depend on the P bounds, which are chosen from the
    residuals: a run starts from the bounds of ``q_p``; a run that needed a residual
    outside them is redone with them widened; a run that fits is redone (at most twice)
    with the bounds of its own residuals when those differ (e.g. tighter, since RDO
    turns residuals into 0). The last run that fits is kept, with the bounds it ran with.
    """
    k = len(cols)
    lam = rdo * qs.astype(np.float64) ** 2
    start = q_i * qs
    need_lo = np.zeros(k, np.int64)
    need_hi = np.zeros(k, np.int64)
    ref = q_p             # the residuals the next run's bounds are chosen for
    n_t = len(x)
    refined = 0
    while True:
        chosen = choose(cols, q_i, ref, (need_lo, need_hi))
        lo, hi = alphabet(fap_quant, chosen[3][cols], chosen[2][cols])
        sym = np.empty((n_t, k), np.int64)
        rec = np.empty((n_t, k), np.int64)
        status, t = _arith.rdo_residuals(np.ascontiguousarray(x[:n_t]), start, qs, lo, hi, lam,
                                         limit, sym, rec, need_lo, need_hi)
        if status == _arith.RDO_OVERFLOW:
            # A residual no bound carries: the period ends before plane t.
            n_t = t
            ref = ref[:t]
            if n_t == 0:
                empty = np.zeros((0, k), np.int64)
                return empty, empty, choose(cols, q_i, empty)
            continue
        if status == _arith.RDO_WIDEN:
            continue
        own = choose(cols, q_i, sym)
        if refined == 2 or all(np.array_equal(a, b) for a, b in zip(own[:4], chosen[:4])):
            return sym, rec, chosen
        refined += 1
        ref = sym
        need_lo[:] = 0
        need_hi[:] = 0
