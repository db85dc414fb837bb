"""The binary MPEG-4 FBA bitstream (predictive FAP coding): encoder and decoder.

The syntax is the fapkit profile, ``spec/fba-bitstream.md`` (section names below refer to it):
start codes, I- and P-plane headers, group masks, new bounds, three arithmetic segments per
plane, quantisation and prediction. The arithmetic coder itself lives in ``_arith.py``.

Public API
----------
``encode_fba(seq, ...) -> bytes`` and ``decode_fba(data) -> FapSequence`` for bytes;
``write_fba`` / ``read_fba`` for paths and file objects (also ``fapkit.write(seq, "x.fba")``);
``FbaEncoder`` (streaming encoder, ``write_frame`` / ``close``) and ``FbaDecoder`` /
``iter_fba_frames`` (streaming decoder, one frame per plane, constant memory);
``reconstruct(seq, fap_quant)`` (what a decoder will reconstruct); ``stream_info(path)``.
"""
from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass

import numpy as np

from .. import spec
from ..errors import (DecodeError, EncodeError, FapRangeError, FormatWarning, RangeWarning,
                      TruncatedStreamError)
from ..stream import NUM_EXPRESSION_FIELDS, NUM_VISEME_FIELDS, FapFrame, FapSequence
from . import _arith
from .registry import (Format, OutputWriter, atomic_output, open_source, register_format,
                       source_name)

__all__ = ["encode_fba", "decode_fba", "read_fba", "write_fba", "FbaEncoder", "FbaDecoder",
           "iter_fba_frames", "reconstruct", "stream_info", "OBJECT_START_CODE",
           "PLANE_START_CODE", "END_CODE"]

# --------------------------------------------------------------------------- constants
# Start codes (spec/fba-bitstream.md "Stream").
OBJECT_START_CODE = 0x000001BA
PLANE_START_CODE = 0x000001BB
END_CODE = 0x000001B1
#: Version-1 start codes some old streams carry; not supported (profile "Not supported").
OLD_START_CODES = (0x00000101, 0x00000103)

#: Largest fap_quant (a 5-bit field).
MAX_FAP_QUANT = 31
#: Largest frame-number gap (or first frame number) the encoder writes. skip_frames codes a
#: gap in 4-bit pieces of 15 frames, so its size grows with the gap: 2**24 frames (7.8 days at
#: 25 fps) already take 0.56 MB; a typo'd frame number of 10**12 would take 33 GB.
MAX_SKIP_FRAMES = 2 ** 24
#: A bound is sent as m * RANGE_DELTA with a 5-bit m.
_M_MAX = spec.MAX_BOUND_STEPS // spec.RANGE_DELTA
_DELTA = spec.RANGE_DELTA
_NF = spec.NUM_FAPS
_LOW0 = spec.FIRST_LOW_LEVEL - 1          # first low-level column (FAP 3)
_QP = spec.quant_steps().astype(np.int64)  # (68,) quantiser step per FAP

# The mask groups, as tuples of 0-based columns (spec/groups.csv).
_GROUPS = tuple(tuple(f - 1 for f in g.faps) for g in spec.groups())


def _round_out(v: np.ndarray) -> np.ndarray:
    # Default bounds are rounded outward to a multiple of RANGE_DELTA (profile
    # "Quantisation and alphabets": 680 -> 720).
    v = np.asarray(v, np.int64)
    return np.sign(v) * (-(-np.abs(v) // _DELTA)) * _DELTA


# Default bounds in quantiser steps, (68,) int64 (0 for FAP 1/2).
_DEF_I_MAX = _round_out(spec.bound_column("i_max"))
_DEF_I_MIN = _round_out(spec.bound_column("i_min"))
_DEF_P_MAX = _round_out(spec.bound_column("p_max"))
_DEF_P_MIN = _round_out(spec.bound_column("p_min"))


@dataclass(frozen=True)
class _HL:
    """One arithmetic-coded high-level field."""
    fap: int          # 1 or 2
    name: str
    index: int        # position in the viseme (4,) or expression (6,) array
    min: int
    max: int
    quantised: bool
    p_range: int
    model: int        # 0..6, the field's model number among the seven


def _hl_fields():
    out, raw = [], {1: [], 2: []}
    for fapno in (1, 2):
        for f in spec.high_level_fields(fapno):
            if f.coded == "ae":
                out.append(_HL(fapno, f.name, f.index, f.min, f.max, f.quantised, f.p_range, len(out)))
            else:
                raw[fapno].append(f)
    return tuple(out), raw


_HL_FIELDS, _HL_RAW = _hl_fields()
_VIS_FIELDS = tuple(f for f in _HL_FIELDS if f.fap == 1)
_EXP_FIELDS = tuple(f for f in _HL_FIELDS if f.fap == 2)
_N_HL = len(_HL_FIELDS)

# Model numbering inside one I-plane period: low-level column c has I model c and P model
# 68 + c; high-level field h has I model 136 + h and P model 143 + h.
_P_BASE = _NF
_HL_I_BASE = 2 * _NF
_HL_P_BASE = 2 * _NF + _N_HL
_N_MODELS = 2 * _NF + 2 * _N_HL


def _quantise(x, qstep):
    """``q(x) = sign(x) * floor(|x| / qstep + 1/2)`` (round half away from zero), exact in
    integers: ``floor((2|x| + qstep) / (2 qstep))``. int64 arrays."""
    x = np.asarray(x, np.int64)
    return np.sign(x) * ((2 * np.abs(x) + qstep) // (2 * qstep))


def _q1(x: int, qstep: int) -> int:
    s = -1 if x < 0 else 1
    return s * ((2 * abs(x) + qstep) // (2 * qstep))


def _hl_levels(fq: int) -> int:
    # Blend and intensities: n = (63 + fap_quant // 2) // fap_quant, 63 when fap_quant = 0.
    top = _VIS_FIELDS[2].max
    return top if fq == 0 else (top + fq // 2) // fq


def rate_fields(rate: float) -> tuple:
    """Encode a frame rate as (frame_rate, seconds, frequency_offset) (profile "Plane header")."""
    rate = float(rate)
    if not math.isfinite(rate) or rate <= 0:
        raise EncodeError(f"frame rate must be positive, got {rate!r}")
    r16 = rate * 16
    if abs(r16 - round(r16)) <= 1e-9:
        v, off = int(round(r16)), 0
    else:
        r16 = rate * 1001 / 1000 * 16
        if abs(r16 - round(r16)) > 1e-3:
            raise EncodeError(f"frame rate {rate:g} cannot be written: the bitstream carries "
                              "multiples of 1/16 fps, optionally times 1000/1001")
        v, off = int(round(r16)), 1
    fr, sec = divmod(v, 16)
    if fr > 255 or v == 0:
        raise EncodeError(f"frame rate {rate:g} is outside what the 8-bit frame_rate field carries")
    return fr, sec, off


def rate_value(frame_rate: int, seconds: int, offset: int) -> float:
    """The frame rate a decoder computes from the three fields (real division)."""
    rate = frame_rate + seconds / 16
    return rate * 1000 / 1001 if offset else rate


def _alphabet(fq, b_min, b_max):
    """Alphabet bounds ``(lo, hi)`` in steps from bounds in steps (profile "Quantisation and
    alphabets"): ``lo = -((-min) // fap_quant)``, ``hi = max // fap_quant``; the bounds
    themselves when fap_quant is 0. int64 arrays."""
    if fq == 0:
        return b_min, b_max
    return -((-b_min) // fq), b_max // fq


# --------------------------------------------------------------------------- period layout
class _Period:
    """What an I-plane sets up for itself and the P-planes after it: fap_quant, mask,
    alphabets, quantiser steps and freshly reset adaptive models.

    Bounds are (68,) int64 arrays in quantiser steps (multiples of 60, min <= 0 <= max).
    """

    def __init__(self, fq, mask, i_max, i_min, p_max, p_min):
        self.fq = fq
        self.mask = mask
        self.cols = np.flatnonzero(mask[_LOW0:]).astype(np.int64) + _LOW0
        self.vis = bool(mask[0])
        self.exp = bool(mask[1])
        c = self.cols
        self.qstep = (_QP[c] * fq) if fq else np.ones(len(c), np.int64)
        self.lo_i, self.hi_i = _alphabet(fq, i_min[c], i_max[c])
        self.lo_p, self.hi_p = _alphabet(fq, p_min[c], p_max[c])
        self.hl_levels = _hl_levels(fq)
        self.hl_qstep = fq if fq else 1
        sizes = np.ones(_N_MODELS, np.int64)
        sizes[c] = self.hi_i - self.lo_i + 1
        sizes[_P_BASE + c] = self.hi_p - self.lo_p + 1
        for f in _HL_FIELDS:
            if f.quantised:
                sizes[_HL_I_BASE + f.model] = self.hl_levels + 1
                sizes[_HL_P_BASE + f.model] = 2 * self.hl_levels + 1
            else:
                sizes[_HL_I_BASE + f.model] = f.max - f.min + 1
                sizes[_HL_P_BASE + f.model] = 2 * f.p_range + 1
        self.models = _arith.Models(sizes)   # all models reset at every I-plane
        self.ids_i = c.copy()
        self.ids_p = c + _P_BASE
        self.vis_ids_i = np.array([_HL_I_BASE + f.model for f in _VIS_FIELDS], np.int64)
        self.vis_ids_p = self.vis_ids_i + _N_HL
        self.exp_ids_i = np.array([_HL_I_BASE + f.model for f in _EXP_FIELDS], np.int64)
        self.exp_ids_p = self.exp_ids_i + _N_HL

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
                    q = _q1(v, qs)
                    syms[j] = q
                    r = q * qs
                else:
                    q = _q1(v - prev[j], qs)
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


# --------------------------------------------------------------------------- encoder
class _Fields:
    """Fixed-length fields collected in a Python int, written to a BitWriter at once."""

    __slots__ = ("acc", "n")

    def __init__(self):
        self.acc = 0
        self.n = 0

    def u(self, value: int, n: int) -> None:
        self.acc = (self.acc << n) | (int(value) & ((1 << n) - 1))
        self.n += n

    def flush(self, w: _arith.BitWriter) -> None:
        n, acc = self.n, self.acc
        if n > 256:
            # A long header (a big skip_frames run): shifting the whole int for every 32 bits
            # would be quadratic; cut it into bytes once and write 32-bit words of them.
            nbytes = (n + 7) // 8
            data = (acc << (8 * nbytes - n)).to_bytes(nbytes, "big")
            full = n // 32
            for i in range(0, 4 * full, 4):
                w.write(int.from_bytes(data[i:i + 4], "big"), 32)
            n -= 32 * full
            acc &= (1 << n) - 1
        while n > 0:
            k = min(n, 32)
            w.write((acc >> (n - k)) & ((1 << k) - 1), k)
            n -= k
        self.acc = self.n = 0


def _skip_fields(f: _Fields, skip: int) -> None:
    # skip_frames flag, then 4-bit pieces repeated while a piece equals 15 (profile header).
    if skip == 0:
        f.u(0, 1)
        return
    f.u(1, 1)
    pieces, last = divmod(int(skip), 15)
    if pieces:   # all the 15s at once: one run of 1 bits (a loop would be quadratic in _Fields)
        f.u((1 << 4 * pieces) - 1, 4 * pieces)
    f.u(last, 4)


def _ceil_div(a, b):
    return -(-a // b)


def _lg2_rising(n, m):
    """log2(n (n+1) ... (n+m-1)): the part of an adaptive model's cost that depends on its
    alphabet size n when it codes m symbols (frequencies start at 1; halving ignored)."""
    from scipy.special import gammaln
    n = np.asarray(n, np.float64)
    return (gammaln(n + m) - gammaln(n)) / math.log(2)


class FbaEncoder(OutputWriter):
    """Streaming FBA encoder: ``write_frame`` frames, then ``close``.

    Frames are buffered in blocks of ``buffer_frames`` (so memory stays bounded); each block
    is planned and written at once, starting with an I-plane (the tight bounds of an I-plane
    come from the frames it governs, so the encoder needs to see them first).

    Parameters
    ----------
    fileobj : binary file object
        Where the bytes go (written block by block).
    fps : float
        Frame rate; must be a multiple of 1/16 fps, optionally times 1000/1001.
    fap_quant : int, 0..31
        Quantiser scale (0 = lossless: values are sent as FAPU integers within +-1860).
    i_interval : int or None
        An I-plane at least every this many coded planes (None: only where needed).
    time_code : bool
        Write the time code (whole seconds of each I-plane's first frame) into I-planes.
    suggested_gender : int, 0 or 1
    bounds : "tight" or "max"
        "tight": per I-plane, send the new bounds that pay for themselves (always when a
        value needs them); "max": always send +-1860 (the baseline of tools/bench_codec.py).
    gaps : "skip" or "hold"
        Frame-number gaps as skip_frames, or (baseline) filled with held frames.
    buffer_frames : int
        Frames per block.
    rdo : float >= 0 or None
        Rate-distortion-optimised quantisation of the low-level P-plane residuals
        (spec/fba-bitstream.md D15): each residual may be one step nearer zero than the
        plain quantiser's when that lowers ``error^2 + rdo * qstep^2 * bits``; the error then
        stays within 1.5 steps. None (default): the plain quantiser. Needs fap_quant >= 1.
    """

    def __init__(self, fileobj, fps, fap_quant=1, i_interval=None, time_code=False,
                 suggested_gender=0, bounds="tight", gaps="skip", buffer_frames=1500,
                 keep_reconstruction=False, rdo=None):
        if fap_quant is None:
            fap_quant = 1
        if isinstance(fap_quant, bool) or not isinstance(fap_quant, (int, np.integer)) \
                or not 0 <= fap_quant <= MAX_FAP_QUANT:
            raise EncodeError(f"fap_quant must be an integer 0..{MAX_FAP_QUANT}, got {fap_quant!r}")
        if i_interval is not None and (isinstance(i_interval, bool) or int(i_interval) != i_interval
                                       or i_interval < 1):
            raise EncodeError(f"i_interval must be a positive integer or None, got {i_interval!r}")
        if suggested_gender not in (0, 1, False, True):
            raise EncodeError(f"suggested_gender must be 0 or 1, got {suggested_gender!r}")
        if bounds not in ("tight", "max"):
            raise EncodeError(f"bounds must be 'tight' or 'max', got {bounds!r}")
        if gaps not in ("skip", "hold"):
            raise EncodeError(f"gaps must be 'skip' or 'hold', got {gaps!r}")
        if rdo is not None:
            if isinstance(rdo, bool) or not isinstance(rdo, (int, float, np.integer, np.floating)) \
                    or not (rdo >= 0 and math.isfinite(rdo)):
                raise EncodeError(f"rdo must be a finite number >= 0 or None, got {rdo!r}")
            if fap_quant == 0:
                raise EncodeError("rdo trades error for bits, but fap_quant 0 is lossless: "
                                  "use fap_quant >= 1 with rdo")
        self._f = fileobj
        self.fq = int(fap_quant)
        self.i_interval = int(i_interval) if i_interval is not None else None
        self.time_code = bool(time_code)
        self.gender = int(suggested_gender)
        self.bounds = bounds
        self.gaps = gaps
        self.rdo = None if rdo is None else float(rdo)
        #: Analysis only (tools/bench_codec.py --floor): four bools that replace the choice of
        #: which new-bound flags to send; a sent flag still sends the tightest bounds.
        self._force_sends = None
        self.buffer_frames = max(1, int(buffer_frames))
        self.rate = rate_fields(fps)
        #: The frame rate a decoder will compute (equals fps up to the 1000/1001 rounding).
        self.fps = rate_value(*self.rate)
        self._qstep_all = (_QP * self.fq) if self.fq else np.ones(_NF, np.int64)
        self._w = _arith.BitWriter()
        self._w.write(OBJECT_START_CODE, 32)
        self._buf = []
        self._last_fn = None
        self._last_row = None
        self._closed = False
        self._keep = keep_reconstruction
        self.reconstruction = [] if keep_reconstruction else None
        #: Bit counts by where they go (see tools/bench_codec.py).
        self.stats = dict(i_planes=0, p_planes=0, i_header_bits=0, i_bounds_bits=0,
                          i_segment_bits=0, p_header_bits=0, p_segment_bits=0, start_code_bits=0,
                          p_symbols=0, p_entropy_bits=0.0, total_bits=0)

    # ---------------------------------------------------------------- public
    def write_frame(self, frame: FapFrame) -> None:
        """Queue one frame (``FapFrame``; values FAPU int, mask (68,) bool)."""
        if self._closed:
            raise EncodeError("write_frame after close")
        self._buf.append(frame)
        if len(self._buf) >= self.buffer_frames:
            self._flush_frames()

    def write_sequence(self, seq: FapSequence) -> None:
        """Encode a whole sequence (its frames after any already written)."""
        self._flush_frames()
        step = self.buffer_frames
        for a in range(0, len(seq), step):
            b = min(a + step, len(seq))
            self._encode_block(seq.frame_numbers[a:b], seq.mask[a:b], seq.values[a:b],
                               seq.viseme[a:b], seq.expression[a:b])

    def close(self) -> None:
        """Flush, write the end code and hand the last bytes to the file."""
        if self._closed:
            return
        self._flush_frames()
        if self.stats["i_planes"] == 0 and self.fps != 25.0:
            # The frame rate lives in I-plane headers; with no planes a decoder reads 25 fps
            # (spec/fba-bitstream.md D2). Say so rather than lose the rate silently.
            warnings.warn(f"the stream has no frames, so the bitstream carries no frame rate: "
                          f"{self.fps:g} fps is lost and a decoder assumes 25", FormatWarning,
                          stacklevel=2)
        w = self._w
        w.next_start_code_stuffing()
        w.write(END_CODE, 32)
        self.stats["total_bits"] = w.base + w.pos
        self._f.write(w.take_bytes())
        self._closed = True


    # ---------------------------------------------------------------- blocks
    def _flush_frames(self):
        if not self._buf:
            return
        fr = self._buf
        self._buf = []
        self._encode_block(np.array([f.frame_number for f in fr], np.int64),
                           np.stack([np.asarray(f.mask, bool) for f in fr]),
                           np.stack([np.asarray(f.values) for f in fr]),
                           np.stack([np.asarray(f.viseme) for f in fr]),
                           np.stack([np.asarray(f.expression) for f in fr]))

    def _check_block(self, fn, mask, vals, vis, exp):
        n = len(fn)
        if mask.shape != (n, _NF) or vals.shape != (n, _NF):
            raise EncodeError(f"mask and values must have shape ({n}, 68)")
        prev = self._last_fn
        if n:
            if prev is None and fn[0] < 0:
                raise EncodeError(f"frame numbers must be >= 0, the first is {fn[0]}")
            steps = np.diff(fn) if prev is None else np.diff(np.concatenate([[prev], fn]))
            bad = np.flatnonzero(steps <= 0)
            if len(bad):
                i = bad[0] + (1 if prev is None else 0)
                raise EncodeError(f"frame numbers must increase: frame {fn[i]} follows "
                                  f"{fn[i - 1] if i else prev}")
            if prev is None and fn[0] > MAX_SKIP_FRAMES:
                raise EncodeError(f"the first frame number is {fn[0]}: the bitstream sends it as a "
                                  f"skip of {fn[0]} frames, {self._skip_size(fn[0])}; at most "
                                  f"{MAX_SKIP_FRAMES} (renumber the frames)")
            big = np.flatnonzero(steps - 1 > MAX_SKIP_FRAMES)
            if len(big):
                i = big[0] + (1 if prev is None else 0)
                before = fn[i - 1] if i else prev
                gap = int(fn[i]) - int(before) - 1
                raise EncodeError(f"frame numbers jump from {before} to {fn[i]}: a gap of {gap} "
                                  f"frames, {self._skip_size(gap)}; at most {MAX_SKIP_FRAMES} "
                                  "(renumber the frames)")
        for fields, arr, col in ((spec.high_level_fields(1), vis, 0), (spec.high_level_fields(2), exp, 1)):
            rows = np.flatnonzero(mask[:, col])
            for f in fields:
                v = arr[rows, f.index]
                bad = np.flatnonzero((v < f.min) | (v > f.max))
                if len(bad):
                    r = rows[bad[0]]
                    raise FapRangeError(f"FAP {col + 1} field {f.name} at frame {fn[r]}: value "
                                        f"{arr[r, f.index]} outside {f.min}..{f.max}")

    @staticmethod
    def _skip_size(skip: int) -> str:
        mb = (int(skip) // 15 + 1) * 4 / 8 / 1e6
        return f"which skip_frames codes in 4-bit pieces of 15 frames ({mb:.3g} MB)"

    def _check_range(self, fn, vals):
        # Every value must be one an I-plane could carry: |q(x)| <= (31*60) // fap_quant
        # steps (with fap_quant 0: |x| <= 1860 FAPU). P-planes could drift further, but then
        # whether a stream can be written would depend on where I-planes fall; the rule is
        # the same for every plane (spec/fba-bitstream.md, Decisions).
        fq = self.fq
        limit = spec.MAX_BOUND_STEPS // fq if fq else spec.MAX_BOUND_STEPS
        top = limit * self._qstep_all + (self._qstep_all - 1) // 2   # largest |x| with |q(x)| <= limit
        top[:_LOW0] = np.iinfo(np.int64).max
        bad = np.abs(vals) > top[None, :]
        if bad.any():
            r, c = np.argwhere(bad)[0]
            f = spec.fap(int(c) + 1)
            unit = f.unit or "FAPU"
            raise FapRangeError(
                f"FAP {f.number} ({f.name}) at frame {fn[r]}: value {vals[r, c]} {unit} cannot be "
                f"sent at fap_quant {fq}: the bitstream carries at most +-{top[c]} {unit} for this "
                f"FAP ({limit} steps of {self._qstep_all[c]})"
                + (" (lossless mode sends FAPU values within +-1860; use fap_quant >= 1)" if fq == 0 else ""))

    def _fill_gaps(self, fn, mask, vals, vis, exp):
        # Baseline behaviour ("no skip"): every missing frame number is sent as a copy of
        # the frame before it.
        if self._last_fn is not None:
            fn = np.concatenate([[self._last_fn], fn])
            mask, vals, vis, exp = (np.concatenate([r[None], a]) for r, a in
                                    zip(self._last_row, (mask, vals, vis, exp)))
        src = np.repeat(np.arange(len(fn) - 1), np.diff(fn))
        src = np.concatenate([src, [len(fn) - 1]])
        newfn = fn[0] + np.arange(len(src), dtype=np.int64)
        if self._last_fn is not None:
            src, newfn = src[1:], newfn[1:]
        return newfn, mask[src], vals[src], vis[src], exp[src]

    def _encode_block(self, fn, mask, vals, vis, exp):
        fn = np.asarray(fn, np.int64)
        mask = np.asarray(mask, bool)
        vals = np.asarray(vals, np.int64)
        vis = np.asarray(vis, np.int64)
        exp = np.asarray(exp, np.int64)
        self._check_block(fn, mask, vals, vis, exp)
        if not len(fn):
            return
        if self.gaps == "hold" and (np.any(np.diff(fn) > 1) or
                                    (self._last_fn is not None and fn[0] > self._last_fn + 1)):
            fn, mask, vals, vis, exp = self._fill_gaps(fn, mask, vals, vis, exp)
        vals = np.where(mask, vals, 0)
        self._check_range(fn, vals)
        self._last_row = (mask[-1].copy(), vals[-1].copy(), vis[-1].copy(), exp[-1].copy())
        # A change of mask forces an I-plane (profile: the mask holds until the next I-plane).
        same_mask = np.concatenate([[False], np.all(mask[1:] == mask[:-1], axis=1)])
        n = len(fn)
        i = 0
        while i < n:
            j = self._encode_period(fn, mask, vals, vis, exp, same_mask, i)
            i = j
        self._last_fn = int(fn[-1])
        self._f.write(self._w.take_bytes())

    # ---------------------------------------------------------------- one I-plane period
    def _encode_period(self, fn, mask, vals, vis, exp, same_mask, i):
        fq = self.fq
        m_row = mask[i]
        cols = np.flatnonzero(m_row[_LOW0:]) + _LOW0
        qs = self._qstep_all[cols]
        # The largest |symbol| any bound can give: hi = (31*60) // fap_quant.
        limit = spec.MAX_BOUND_STEPS // fq if fq else spec.MAX_BOUND_STEPS
        x = vals[i, cols]
        q_i = _quantise(x, qs)
        prev = q_i * qs
        recs = [prev]
        qps = []
        n = len(fn)
        j = i + 1
        cap = self.i_interval
        while j < n and same_mask[j] and (cap is None or j - i < cap):
            qd = _quantise(vals[j, cols] - prev, qs)
            if len(qd) and np.abs(qd).max() > limit:
                break  # the residual would not fit any P bound: a new I-plane sends it
            prev = prev + qd * qs
            recs.append(prev)
            qps.append(qd)
            j += 1
        rec = np.stack(recs)
        q_p = np.stack(qps) if qps else np.zeros((0, len(cols)), np.int64)
        bounds_sends = None
        if self.rdo is not None and len(q_p) and len(cols):
            q_p, rec_p, bounds_sends = self._rdo_period(cols, qs, q_i, vals[i + 1:j, cols], q_p, limit)
            j = i + 1 + len(q_p)
            rec = np.concatenate([rec[:1], rec_p])
        if len(cols) and np.abs(rec).max() > np.iinfo(np.int32).max:
            raise FapRangeError(f"frames {fn[i]}..{fn[j - 1]}: a reconstructed value leaves the "
                                "int32 range")

        # High-level fields (viseme segment, expression segment).
        hl = {}
        for flag, fields, arr in ((m_row[0], _VIS_FIELDS, vis), (m_row[1], _EXP_FIELDS, exp)):
            if not flag:
                continue
            syms, recvals, prevrec = [], [], None
            for t in range(i, j):
                s, r = (self._hl_layout.hl_encode(fields, arr[t], prevrec, t == i))
                syms.append(s)
                recvals.append(r)
                prevrec = r
            hl[fields[0].fap] = (syms, recvals)

        if bounds_sends is None:
            bounds_sends = self._choose_bounds(cols, q_i, q_p)
        *bounds, sends = bounds_sends
        period = _Period(fq, m_row.copy(), *bounds)
        self._write_planes(fn, mask, vis, exp, i, j, period, q_i, q_p, hl, bounds, sends)
        if self._keep:
            self.reconstruction.append((fn[i:j], m_row, cols, rec,
                                        hl.get(1, (None, None))[1], hl.get(2, (None, None))[1],
                                        vis[i:j], exp[i:j]))
        return j

    def _rdo_period(self, cols, qs, q_i, x, q_p, limit):
        """RDO residuals of one period's P-planes (spec/fba-bitstream.md D15).

        ``x`` int64 (T, k): the P-planes' values (FAPU); ``q_p`` int64 (T, k): the plain
        quantiser's residuals. Returns the residuals (T', k) and reconstructions (T', k) of
        the first T' <= T P-planes (fewer when an RDO residual would exceed ``limit``: the
        next I-plane then starts there) and the bounds as ``_choose_bounds`` gives them.

        The models the costs come from depend on the P bounds, which are chosen from the
        residuals: a run starts from the bounds of ``q_p``; a run that needed a residual
        outside them is redone with them widened; a run that fits is redone (at most twice)
        with the bounds of its own residuals when those differ (e.g. tighter, since RDO
        turns residuals into 0). The last run that fits is kept, with the bounds it ran with.
        """
        fq = self.fq
        k = len(cols)
        lam = self.rdo * qs.astype(np.float64) ** 2
        start = q_i * qs
        need_lo = np.zeros(k, np.int64)
        need_hi = np.zeros(k, np.int64)
        ref = q_p             # the residuals the next run's bounds are chosen for
        n_t = len(x)
        refined = 0
        while True:
            chosen = self._choose_bounds(cols, q_i, ref, (need_lo, need_hi))
            lo, hi = _alphabet(fq, chosen[3][cols], chosen[2][cols])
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
                    return empty, empty, self._choose_bounds(cols, q_i, empty)
                continue
            if status == _arith.RDO_WIDEN:
                continue
            own = self._choose_bounds(cols, q_i, sym)
            if refined == 2 or all(np.array_equal(a, b) for a, b in zip(own[:4], chosen[:4])):
                return sym, rec, chosen
            refined += 1
            ref = sym
            need_lo[:] = 0
            need_hi[:] = 0

    @property
    def _hl_layout(self):
        # High-level quantisation depends on fap_quant only; one layout serves all periods.
        p = getattr(self, "_hlp", None)
        if p is None:
            z = np.zeros(_NF, np.int64)
            p = self._hlp = _Period(self.fq, np.zeros(_NF, bool), z, z, z, z)
        return p

    def _choose_bounds(self, cols, q_i, q_p, p_need=None):
        """The four bound arrays (68,) int64 in steps, and which of them are sent.

        ``p_need``: optional ``(lo, hi)`` int64 (k,) residuals (steps) the P bounds must
        carry besides those of ``q_p`` (used by the RDO runs)."""
        fq = self.fq
        eff = fq if fq else 1
        i_max, i_min = _DEF_I_MAX.copy(), _DEF_I_MIN.copy()
        p_max, p_min = _DEF_P_MAX.copy(), _DEF_P_MIN.copy()
        if self.bounds == "max":
            for b, s in ((i_max, 1), (i_min, -1), (p_max, 1), (p_min, -1)):
                b[cols] = s * _M_MAX * _DELTA
            return i_max, i_min, p_max, p_min, (True, True, True, True)

        def alph(mx, mn):
            # alphabet size for bounds given as m values (int64 arrays over cols)
            hi = (mx * _DELTA) // eff if fq else mx * _DELTA
            lo = (mn * _DELTA) // eff if fq else mn * _DELTA
            return hi + lo + 1

        k = len(cols)
        flag_cost = 5 * k + sum((len(g) + 3) // 4 for g in _GROUPS[1:])
        need = [_ceil_div(np.maximum(q_i, 0) * eff, _DELTA), _ceil_div(np.maximum(-q_i, 0) * eff, _DELTA)]
        dflt = [_DEF_I_MAX[cols] // _DELTA, -_DEF_I_MIN[cols] // _DELTA]
        m_p = len(q_p)
        if m_p:
            need += [_ceil_div(np.maximum(q_p.max(axis=0), 0) * eff, _DELTA),
                     _ceil_div(np.maximum(-q_p.min(axis=0), 0) * eff, _DELTA)]
        else:
            need += [np.zeros(k, np.int64), np.zeros(k, np.int64)]
        if p_need is not None:
            need[2] = np.maximum(need[2], _ceil_div(np.maximum(p_need[1], 0) * eff, _DELTA))
            need[3] = np.maximum(need[3], _ceil_div(np.maximum(-p_need[0], 0) * eff, _DELTA))
        dflt += [_DEF_P_MAX[cols] // _DELTA, -_DEF_P_MIN[cols] // _DELTA]
        send = [False] * 4
        force = self._force_sends
        for a, b, cost_fn in ((0, 1, lambda n: np.log2(n)), (2, 3, lambda n: _lg2_rising(n, m_p))):
            best = None
            for sa in (False, True):
                for sb in (False, True):
                    if (not sa and np.any(need[a] > dflt[a])) or (not sb and np.any(need[b] > dflt[b])):
                        continue
                    if a == 2 and m_p == 0 and (sa or sb):
                        continue
                    if force is not None and (sa, sb) != (force[a], force[b]):
                        continue
                    ma = need[a] if sa else dflt[a]
                    mb = need[b] if sb else dflt[b]
                    c = float(np.sum(cost_fn(alph(ma, mb)))) + flag_cost * (sa + sb)
                    if best is None or c < best[0] - 1e-9:
                        best = (c, sa, sb)
            if best is None:
                raise EncodeError(f"the forced new-bound flags {force} cannot carry these values")
            send[a], send[b] = best[1], best[2]
        out = [i_max, i_min, p_max, p_min]
        for t in range(4):
            if send[t]:
                out[t][cols] = (need[t] if t % 2 == 0 else -need[t]) * _DELTA
        return i_max, i_min, p_max, p_min, tuple(send)

    # ---------------------------------------------------------------- writing
    def _write_planes(self, fn, mask, vis, exp, i, j, period, q_i, q_p, hl, bounds, sends):
        w = self._w
        st = self.stats
        fq = self.fq
        prev_fn = self._last_fn if i == 0 else int(fn[i - 1])
        # ---- I-plane
        p0 = w.pos
        w.next_start_code_stuffing()
        w.write(PLANE_START_CODE, 32)
        st["start_code_bits"] += w.pos - p0
        p1 = w.pos
        f = _Fields()
        f.u(1, 1)   # is_intra
        f.u(1, 2)   # fba_object_mask: FAPs
        f.u(1, 1)   # is_frame_rate: fapkit writes it in every I-plane
        fr, sec, off = self.rate
        f.u(fr, 8)
        f.u(sec, 4)
        f.u(off, 1)
        if self.time_code:
            t = int(math.floor(fn[i] / self.fps))
            h, rest = divmod(t, 3600)
            mi, s = divmod(rest, 60)
            if h > 23:
                raise EncodeError(f"frame {fn[i]}: time code {h}:{mi:02d}:{s:02d} exceeds 23 hours")
            f.u(1, 1)
            f.u(h, 5)
            f.u(mi, 6)
            f.u(1, 1)   # marker_bit
            f.u(s, 6)
        else:
            f.u(0, 1)
        _skip_fields(f, int(fn[i]) if prev_fn is None else int(fn[i]) - prev_fn - 1)
        f.u(fq, 5)
        m_row = period.mask
        for g in _GROUPS:
            f.u(1, 1)   # marker_bit
            present = m_row[list(g)]
            if present.all():
                f.u(3, 2)
            elif not present.any():
                f.u(0, 2)
            else:
                f.u(1, 2)
                for b in present:
                    f.u(int(b), 1)
        f.u(self.gender, 1)
        f.u(0, 1)       # coding_type: predictive
        for s in sends:
            f.u(int(s), 1)
        f.flush(w)
        st["i_header_bits"] += w.pos - p1
        p2 = w.pos
        for t in range(4):
            if not sends[t]:
                continue
            arr = bounds[t]
            for g in _GROUPS[1:]:
                for jj, c in enumerate(g):
                    if jj % 4 == 0:
                        f.u(1, 1)
                    if m_row[c]:
                        f.u(abs(int(arr[c])) // _DELTA, 5)
        f.flush(w)
        st["i_bounds_bits"] += w.pos - p2
        p3 = w.pos
        self._segments(period, hl, 0, True, vis[i], exp[i], q_i - period.lo_i if len(q_i) else q_i)
        st["i_segment_bits"] += w.pos - p3
        st["i_planes"] += 1
        # ---- P-planes
        if j - i > 1:
            sym_p = q_p - period.lo_p[None, :]
            st["p_symbols"] += sym_p.size
            st["p_entropy_bits"] += _empirical_entropy_bits(q_p)
        for t in range(i + 1, j):
            p0 = w.pos
            self._p_header(int(fn[t] - fn[t - 1] - 1))
            if _emulates_start_code(w, p0):
                # The plane's first bits would read as stuffing + a start code: write a real
                # plane start code in front instead (profile "Stream"). The check is decided
                # by the header's first 3 bits (0, 01), so it is made before any segment.
                w.truncate(p0)
                w.next_start_code_stuffing()
                w.write(PLANE_START_CODE, 32)
                st["start_code_bits"] += w.pos - p0
                p0 = w.pos
                self._p_header(int(fn[t] - fn[t - 1] - 1))
            hdr = w.pos - p0
            self._segments(period, hl, t - i, False, vis[t], exp[t], sym_p[t - i - 1])
            st["p_header_bits"] += hdr
            st["p_segment_bits"] += w.pos - p0 - hdr
            st["p_planes"] += 1

    def _p_header(self, skip):
        f = _Fields()
        f.u(0, 1)   # is_intra
        f.u(1, 2)   # fba_object_mask: FAPs
        _skip_fields(f, skip)
        f.flush(self._w)

    def _segments(self, period, hl, r, intra, vis_row, exp_row, low_syms):
        w = self._w
        if period.vis:
            syms = hl[1][0][r]
            w.write_segment(period.models, period.vis_ids_i if intra else period.vis_ids_p, syms)
            w.write(int(vis_row[_HL_RAW[1][0].index]), 1)   # viseme_def
        if period.exp:
            syms = hl[2][0][r]
            w.write_segment(period.models, period.exp_ids_i if intra else period.exp_ids_p, syms)
            for raw in _HL_RAW[2]:                            # init_face, expression_def
                w.write(int(exp_row[raw.index]), 1)
        if len(period.cols):
            w.write_segment(period.models, period.ids_i if intra else period.ids_p,
                            np.ascontiguousarray(low_syms, dtype=np.int64))


def _emulates_start_code(w: _arith.BitWriter, p: int) -> bool:
    """Would a decoder at plane boundary ``p`` read the bits written since as stuffing plus a
    plane start code or end code? (Conservative when fewer bits than the pattern exist.)"""
    b = (p // 8) * 8 + 8
    k = b - p
    have = w.pos - p
    if have < 1:
        return False
    m = min(k, have)
    stuff = (1 << (k - 1)) - 1
    if w.bits(p, m) != stuff >> (k - m):
        return False
    if have <= k:
        return True
    m2 = min(32, w.pos - b)
    got = w.bits(b, m2)
    return any(got == (code >> (32 - m2)) for code in (PLANE_START_CODE, END_CODE))


def _empirical_entropy_bits(q_p: np.ndarray) -> float:
    """Zeroth-order empirical entropy of each column's residual symbols, summed (bits)."""
    total = 0.0
    for c in range(q_p.shape[1]):
        _, cnt = np.unique(q_p[:, c], return_counts=True)
        nn = cnt.sum()
        total += float(-(cnt * np.log2(cnt / nn)).sum())
    return total


# --------------------------------------------------------------------------- encode API
def _encode_with(seq, out, fap_quant, i_interval, time_code, suggested_gender, bounds, gaps,
                 rdo=None, keep=False):
    enc = FbaEncoder(out, seq.fps, fap_quant=fap_quant, i_interval=i_interval, time_code=time_code,
                     suggested_gender=suggested_gender, bounds=bounds, gaps=gaps,
                     buffer_frames=max(len(seq), 1), keep_reconstruction=keep, rdo=rdo)
    enc.write_sequence(seq)
    enc.close()
    return enc


def _pick_quant(seq, bitrate, **kw):
    """The smallest fap_quant 1..31 whose stream stays within ``bitrate`` bit/s."""
    # ``not bitrate > 0`` also refuses NaN, which every comparison below would let through.
    if isinstance(bitrate, bool) or not isinstance(bitrate, (int, float, np.integer, np.floating)) \
            or not (bitrate > 0 and math.isfinite(bitrate)):
        raise EncodeError(f"bitrate must be a positive, finite number of bit/s, got {bitrate!r}")
    dur = seq.duration
    if dur <= 0:
        return 1

    def rate(fq):
        buf = io.BytesIO()
        _encode_with(seq, buf, fq, **kw)
        return len(buf.getvalue()) * 8 / dur

    lo, hi = 1, MAX_FAP_QUANT
    if rate(hi) > bitrate:
        warnings.warn(f"target bit rate {bitrate:g} bit/s is not reachable: fap_quant 31 gives "
                      f"{rate(hi):.0f} bit/s; using fap_quant 31", RangeWarning, stacklevel=3)
        return hi
    if rate(lo) <= bitrate:
        return lo
    while hi - lo > 1:   # rate(lo) > bitrate >= rate(hi)
        mid = (lo + hi) // 2
        if rate(mid) <= bitrate:
            hi = mid
        else:
            lo = mid
    return hi


def _resolve_quant(seq, fap_quant, bitrate, kw):
    if bitrate is not None:
        if fap_quant is not None:
            raise EncodeError("give fap_quant or bitrate, not both")
        return _pick_quant(seq, bitrate, **kw)
    return 1 if fap_quant is None else fap_quant


def encode_fba(seq: FapSequence, fap_quant=None, i_interval=None, bitrate=None, time_code=False,
               suggested_gender=0, bounds="tight", gaps="skip", rdo=None) -> bytes:
    """Encode a sequence as an FBA bitstream.

    Parameters
    ----------
    seq : FapSequence
        values int32 (n, 68) FAPU, mask (n, 68) bool, viseme (n, 4), expression (n, 6).
    fap_quant : int 0..31, optional
        Quantiser scale (default 1; 0 = lossless, FAPU values within +-1860 only).
    i_interval : int, optional
        An I-plane at least every this many coded planes.
    bitrate : float, optional
        Target bit/s: picks the smallest fap_quant 1..31 that meets it (instead of fap_quant).
    time_code, suggested_gender, bounds, gaps, rdo
        See ``FbaEncoder``. ``rdo`` (rate-distortion-optimised residuals, spec D15) also
        applies while ``bitrate`` searches for fap_quant.

    Returns
    -------
    bytes

    Raises
    ------
    FapRangeError
        A value no bound can carry (names FAP, frame and value); nothing is clipped.
    """
    kw = dict(i_interval=i_interval, time_code=time_code, suggested_gender=suggested_gender,
              bounds=bounds, gaps=gaps, rdo=rdo)
    fq = _resolve_quant(seq, fap_quant, bitrate, kw)
    out = io.BytesIO()
    _encode_with(seq, out, fq, **kw)
    return out.getvalue()


def write_fba(seq: FapSequence, path_or_file, **kw) -> None:
    """Write ``encode_fba(seq, **kw)`` to a path (atomically) or a binary file object."""
    data = encode_fba(seq, **kw)
    with atomic_output(path_or_file) as f:
        f.write(data)


def reconstruct(seq: FapSequence, fap_quant=None, i_interval=None, bitrate=None, time_code=False,
                suggested_gender=0, bounds="tight", gaps="skip", rdo=None) -> FapSequence:
    """What a decoder reconstructs from ``encode_fba(seq, same arguments)``.

    Computed by the encoder's own quantiser and predictor (not by decoding), so comparing
    it with ``decode_fba(encode_fba(seq))`` checks encoder and decoder against each other.
    Values int32 (n, 68) FAPU; fps is the rate the bitstream carries.
    """
    kw = dict(i_interval=i_interval, time_code=time_code, suggested_gender=suggested_gender,
              bounds=bounds, gaps=gaps, rdo=rdo)
    fq = _resolve_quant(seq, fap_quant, bitrate, kw)
    enc = _encode_with(seq, io.BytesIO(), fq, keep=True, **kw)
    parts = []
    for fn, m_row, cols, rec, vrec, erec, vis, exp in enc.reconstruction:
        n = len(fn)
        values = np.zeros((n, _NF), np.int64)
        values[:, cols] = rec
        v = np.zeros((n, NUM_VISEME_FIELDS), np.int64)
        e = np.zeros((n, NUM_EXPRESSION_FIELDS), np.int64)
        if vrec is not None:
            for fld, col in zip(_VIS_FIELDS, np.array(vrec).T):
                v[:, fld.index] = col
            for raw in _HL_RAW[1]:
                v[:, raw.index] = vis[:, raw.index]
        if erec is not None:
            for fld, col in zip(_EXP_FIELDS, np.array(erec).T):
                e[:, fld.index] = col
            for raw in _HL_RAW[2]:
                e[:, raw.index] = exp[:, raw.index]
        parts.append(FapSequence(enc.fps, fn, np.repeat(m_row[None], n, 0), values, v, e, seq.name))
    if not parts:
        return FapSequence.empty(enc.fps, seq.name)
    return FapSequence.concatenate(parts)


# --------------------------------------------------------------------------- decoder
class _Stop(Exception):
    """Internal: a decode problem at a bit position (turned into DecodeError)."""

    def __init__(self, msg, pos, truncated=False):
        super().__init__(msg)
        self.msg, self.pos, self.truncated = msg, pos, truncated


class _BitSource:
    """MSB-first bits from a binary file object, loaded in chunks (constant memory).

    Positions are absolute bit offsets from the start of the stream.
    """

    PAD = 16
    #: Bytes kept behind the read position before the window is trimmed.
    KEEP = 1 << 18

    def __init__(self, f, chunk=1 << 16):
        self.f = f
        self.chunk = chunk
        self.raw = b""
        self.start = 0          # absolute bit offset of raw[0]
        self.end = 0            # absolute bit offset just past the loaded data
        self.eof = False
        self.pos = 0
        self.arr = np.zeros(self.PAD, np.uint8)
        self._padded = bytes(self.PAD)

    def _load(self):
        data = self.f.read(self.chunk)
        if not data:
            self.eof = True
            return
        keep_from = max(0, (self.pos - self.start) // 8 - 8)
        if keep_from > self.KEEP:   # drop what lies well behind the read position
            self.raw = self.raw[keep_from:]
            self.start += keep_from * 8
        self.raw += data
        self.end = self.start + 8 * len(self.raw)
        self._padded = self.raw + bytes(self.PAD)
        self.arr = np.frombuffer(self._padded, np.uint8)

    def ensure(self, upto: int) -> None:
        """Load until the bits before absolute ``upto`` are present (or the file ends)."""
        while self.end < upto and not self.eof:
            self._load()

    def peek(self, pos: int, n: int) -> int:
        """The n bits at absolute pos, or -1 if they are not all present."""
        self.ensure(pos + n)
        if pos + n > self.end:
            return -1
        p = pos - self.start
        i = p >> 3
        window = int.from_bytes(self._padded[i:i + 5], "big")
        return (window >> (40 - (p & 7) - n)) & ((1 << n) - 1)

    def u(self, n: int, what: str) -> int:
        v = self.peek(self.pos, n)
        if v < 0:
            raise _Stop(f"stream ends inside {what} ({n} bits needed, "
                        f"{max(self.end - self.pos, 0)} left)", self.pos, truncated=True)
        self.pos += n
        return v


class FbaDecoder:
    """Streaming FBA decoder: iterate to get one ``FapFrame`` per plane.

    Parameters
    ----------
    fileobj : binary file object
    source : str, optional
        Name used in error messages.

    Attributes (filled in as the stream is read)
    ----------
    fps : float or None
        The stream's frame rate (the first I-plane's).
    info : dict
        Plane counts, fap_quant(s), suggested_gender, mask types, time codes, bits.

    Errors are DecodeError / TruncatedStreamError with ``plane`` (from 0) and ``bit_offset``;
    in this streaming form the frames decoded before were already yielded, so ``partial``
    is None (``decode_fba`` fills it).
    """

    def __init__(self, fileobj, source=None):
        self.source = source or getattr(fileobj, "name", None) or "<stream>"
        self._src = _BitSource(fileobj)
        self.fps = None
        self._fps_warned = False
        self.info = dict(format="fba", i_planes=0, p_planes=0, fap_quant=None, fap_quants=[],
                         suggested_gender=None, mask_types=set(), plane_start_codes=0,
                         time_codes=[], frames=0, bits=0, trailing_bytes=0)

    def _error(self, stop: _Stop, plane):
        cls = TruncatedStreamError if stop.truncated else DecodeError
        return cls(stop.msg, source=self.source, plane=plane, bit_offset=stop.pos)

    def __iter__(self):
        src = self._src
        plane = None
        try:
            code = src.u(32, "the fba_object start code")
            if code != OBJECT_START_CODE:
                if code in OLD_START_CODES:
                    raise _Stop(f"version-1 start code 0x{code:08X} is not supported "
                                "(expected 0x000001BA)", 0)
                raise _Stop(f"not an FBA stream: expected the fba_object start code 0x000001BA, "
                            f"found 0x{code:08X}", 0)
            plane = 0
            period = None
            frame_number = -1
            vis_prev = exp_prev = None
            while True:
                kind = self._boundary()
                if kind == "end":
                    break
                pstart = src.pos
                is_intra = src.u(1, "is_intra")
                fmask = src.u(2, "fba_object_mask")
                if fmask == 0:
                    raise _Stop("fba_object_mask 00: the plane carries neither FAPs nor BAPs", pstart + 1)
                if fmask & 2:
                    raise _Stop(f"body animation not supported (fba_object_mask {fmask:02b}: BAPs)",
                                pstart + 1)
                if not is_intra and period is None:
                    raise _Stop("the first plane is a P-plane; a stream must start with an I-plane",
                                pstart)
                if is_intra:
                    self._intra_header(plane)
                skip = self._skip()
                frame_number = skip if frame_number < 0 else frame_number + 1 + skip
                if is_intra:
                    period = self._intra_data()
                    self.info["i_planes"] += 1
                else:
                    self.info["p_planes"] += 1
                values, vis, exp = self._segments(period, bool(is_intra), vis_prev, exp_prev)
                vis_prev, exp_prev = vis, exp
                self.info["frames"] += 1
                out_v = np.zeros(_NF, np.int32)
                out_v[period.cols] = values
                viseme = np.zeros(NUM_VISEME_FIELDS, np.int32)
                expression = np.zeros(NUM_EXPRESSION_FIELDS, np.int32)
                if vis is not None:
                    viseme[:] = vis[1]
                if exp is not None:
                    expression[:] = exp[1]
                yield FapFrame(frame_number, period.mask.copy(), out_v, viseme, expression)
                plane += 1
        except _Stop as stop:
            raise self._error(stop, plane) from None
        if self.fps is None:
            warnings.warn(f"{self.source}: no frame rate in the stream; assuming 25 fps",
                          FormatWarning, stacklevel=2)
            self.fps = 25.0

    # ---------------------------------------------------------------- pieces
    def _boundary(self) -> str:
        """At a plane boundary: consume an optional plane start code; 'end' at the end code."""
        src = self._src
        p = src.pos
        b = (p // 8) * 8 + 8
        k = b - p
        stuff_ok = src.peek(p, k) == (1 << (k - 1)) - 1
        word = src.peek(b, 32)
        if stuff_ok and word in (PLANE_START_CODE, END_CODE):
            src.pos = b + 32
            if word == PLANE_START_CODE:
                self.info["plane_start_codes"] += 1
                return "plane"
            self.info["bits"] = src.pos
            self._trailing(src.pos)
            return "end"
        if word < 0:
            # Fewer than k + 32 bits left: a cut-off start code, or nothing at all?
            left = src.end - p
            if left <= 0:
                raise _Stop("stream ends without the end code 0x000001B1", p, truncated=True)
            bits = src.peek(p, left)
            full_stuff = (((1 << (k - 1)) - 1) << 32)
            if any(bits == ((full_stuff | c) >> (k + 32 - left)) for c in (PLANE_START_CODE, END_CODE)):
                raise _Stop("stream ends inside a start code", p, truncated=True)
        return "plane"

    def _trailing(self, pos):
        src = self._src
        while True:
            src.ensure(src.end + 1)
            if src.eof:
                break
        extra = (src.end - pos) // 8
        if extra > 0:
            self.info["trailing_bytes"] = extra
            warnings.warn(f"{self.source}: {extra} byte(s) after the end code ignored",
                          FormatWarning, stacklevel=3)

    def _intra_header(self, plane):
        src = self._src
        if src.u(1, "is_frame_rate"):
            at = src.pos
            fr = src.u(8, "frame_rate")
            sec = src.u(4, "seconds")
            off = src.u(1, "frequency_offset")
            rate = rate_value(fr, sec, off)
            if rate == 0:
                raise _Stop("frame rate 0", at)
            if self.fps is None:
                self.fps = rate
            elif rate != self.fps and not self._fps_warned:
                self._fps_warned = True
                warnings.warn(f"{self.source}: plane {plane} changes the frame rate to {rate:g} fps; "
                              f"keeping the stream's {self.fps:g} fps", FormatWarning, stacklevel=3)
        elif self.fps is None:
            warnings.warn(f"{self.source}: the first I-plane has no frame rate; assuming 25 fps",
                          FormatWarning, stacklevel=3)
            self.fps = 25.0
        if src.u(1, "is_time_code"):
            at = src.pos
            h = src.u(5, "time_code_hours")
            m = src.u(6, "time_code_minutes")
            if src.u(1, "marker_bit") != 1:
                raise _Stop("marker bit is 0 (in the time code)", src.pos - 1)
            s = src.u(6, "time_code_seconds")
            if h > 23 or m > 59 or s > 59:
                raise _Stop(f"time code {h}:{m:02d}:{s:02d} out of range", at)
            if len(self.info["time_codes"]) < 1000:
                self.info["time_codes"].append((h, m, s))

    def _skip(self) -> int:
        src = self._src
        if not src.u(1, "skip_frames"):
            return 0
        total = 0
        while True:
            piece = src.u(4, "number_of_frames_to_skip")
            total += piece
            if piece != 15:
                return total

    def _intra_data(self) -> _Period:
        src = self._src
        fq = src.u(5, "fap_quant")
        mask = np.zeros(_NF, bool)
        for g in _GROUPS:
            if src.u(1, "marker_bit") != 1:
                raise _Stop("marker bit is 0 (before a fap_mask_type)", src.pos - 1)
            t = src.u(2, "fap_mask_type")
            self.info["mask_types"].add(t)
            if t == 3:
                mask[list(g)] = True
            elif t in (1, 2):
                for c in g:
                    mask[c] = bool(src.u(1, "fap mask bit"))
        gender = src.u(1, "suggested_gender")
        at = src.pos
        if src.u(1, "coding_type"):
            raise _Stop("DCT coding mode not supported (coding_type 1)", at)
        flags = [src.u(1, "new bound flag") for _ in range(4)]
        bounds = [_DEF_I_MAX.copy(), _DEF_I_MIN.copy(), _DEF_P_MAX.copy(), _DEF_P_MIN.copy()]
        for t in range(4):
            if not flags[t]:
                continue
            sign = 1 if t % 2 == 0 else -1
            for g in _GROUPS[1:]:
                for j, c in enumerate(g):
                    if j % 4 == 0 and src.u(1, "marker_bit") != 1:
                        raise _Stop("marker bit is 0 (in the new bounds)", src.pos - 1)
                    if mask[c]:
                        bounds[t][c] = sign * src.u(5, "bound") * _DELTA
        if self.info["fap_quant"] is None:
            self.info["fap_quant"] = fq
            self.info["suggested_gender"] = gender
        if fq not in self.info["fap_quants"]:
            self.info["fap_quants"].append(fq)
        return _Period(fq, mask, *bounds)

    def _arith(self, period, ids, what):
        src = self._src
        # Look-ahead bound: a segment can take at most this many bits (see _arith).
        src.ensure(src.pos + _arith.MAX_BITS_PER_SYMBOL * len(ids) + 2 * _arith.SEGMENT_OVERHEAD_BITS)
        out = np.empty(len(ids), np.int64)
        status, p = _arith.read_segment(src.arr, src.end - src.start, src.pos - src.start,
                                        period.models, ids, out)
        p += src.start
        if status == _arith.TRUNCATED:
            raise _Stop(f"stream ends inside the {what} segment", src.pos, truncated=True)
        if status == _arith.BAD_STUFFING:
            raise _Stop(f"corrupt {what} segment: a stuffing 1 bit is missing after 22 zeros", p)
        if status != _arith.OK:
            raise _Stop(f"corrupt {what} segment", p)
        src.pos = p
        return out

    def _high_level(self, period, intra, fap, prev):
        """One viseme (fap 1) or expression (fap 2) segment and its raw bits after it.

        Returns (reconstructed coded fields, the full row of FAP sub-fields)."""
        src = self._src
        at = src.pos
        if fap == 1:
            fields, ids, what, width = _VIS_FIELDS, (period.vis_ids_i if intra else period.vis_ids_p), \
                "viseme", NUM_VISEME_FIELDS
        else:
            fields, ids, what, width = _EXP_FIELDS, (period.exp_ids_i if intra else period.exp_ids_p), \
                "expression", NUM_EXPRESSION_FIELDS
        syms = self._arith(period, ids, what)
        rec, bad = period.hl_decode(fields, syms, None if intra else prev[0], intra)
        if bad is not None:
            raise _Stop(f"corrupt {what} segment: {bad.name} outside {bad.min}..{bad.max}", at)
        row = [0] * width
        for f, r in zip(fields, rec):
            row[f.index] = r
        for raw in _HL_RAW[fap]:
            row[raw.index] = src.u(1, raw.name)
        return rec, row

    def _segments(self, period, intra, vis_prev, exp_prev):
        src = self._src
        vis = exp = None
        if period.vis:
            vis = self._high_level(period, intra, 1, vis_prev)
        if period.exp:
            exp = self._high_level(period, intra, 2, exp_prev)
        if len(period.cols):
            at = src.pos
            if intra:
                syms = self._arith(period, period.ids_i, "low-level FAP")
                values = (syms + period.lo_i) * period.qstep
            else:
                syms = self._arith(period, period.ids_p, "low-level FAP")
                values = self._prev + (syms + period.lo_p) * period.qstep
                if np.abs(values).max() > np.iinfo(np.int32).max:
                    raise _Stop("corrupt stream: a reconstructed FAP value leaves the int32 range", at)
            self._prev = values
        else:
            values = np.zeros(0, np.int64)
        return values, vis, exp


def iter_fba_frames(fileobj, source=None):
    """Yield ``FapFrame``s from an FBA stream plane by plane, with constant memory.

    Use ``FbaDecoder`` directly to see the frame rate (``.fps``) and ``.info``.
    """
    return iter(FbaDecoder(fileobj, source))


class _Collector:
    """Frames gathered into arrays (for decode_fba and the partial result of an error)."""

    def __init__(self):
        self.fn, self.mask, self.values, self.vis, self.exp = [], [], [], [], []

    def add(self, fr: FapFrame):
        self.fn.append(fr.frame_number)
        self.mask.append(fr.mask)
        self.values.append(fr.values)
        self.vis.append(fr.viseme)
        self.exp.append(fr.expression)

    def sequence(self, fps) -> FapSequence:
        # The bitstream has no name field: the name is empty, as for a header-less text file,
        # rather than a made-up one that ``fapkit info`` would show as the stream's.
        if not self.fn:
            return FapSequence.empty(fps or 25.0, name="")
        return FapSequence(fps or 25.0, np.array(self.fn, np.int64), np.stack(self.mask),
                           np.stack(self.values), np.stack(self.vis), np.stack(self.exp), name="")


def _decode_file(f, source) -> tuple:
    dec = FbaDecoder(f, source)
    col = _Collector()
    try:
        for fr in dec:
            col.add(fr)
    except DecodeError as exc:
        exc.partial = col.sequence(dec.fps)
        raise
    return col.sequence(dec.fps), dec


def decode_fba(data, source="<bytes>") -> FapSequence:
    """Decode FBA bytes into a FapSequence (values int32 (n, 68) FAPU).

    Raises DecodeError / TruncatedStreamError naming plane and bit offset; ``exc.partial``
    holds the planes decoded before the error as a FapSequence.
    """
    return _decode_file(io.BytesIO(bytes(data)), source)[0]


def read_fba(path_or_file, source=None) -> FapSequence:
    """Read an FBA file (path or binary file object) into a FapSequence."""
    with open_source(path_or_file) as f:
        return _decode_file(f, source or source_name(path_or_file))[0]


def stream_info(path_or_file) -> dict:
    """Facts about an FBA stream for ``fapkit info``.

    Returns
    -------
    dict
        format ("fba"), fps, frames, duration (s), bits, bit_rate (bit/s), i_planes,
        p_planes, fap_quant (the first I-plane's), fap_quants (all, in order of first use),
        suggested_gender, mask_types (sorted list of fap_mask_type values used; 2 = the
        "decoder may interpolate" variant), plane_start_codes, time_code (the first
        I-plane's as "hh:mm:ss", or None), trailing_bytes.
    """
    with open_source(path_or_file) as f:
        return _inspect(f, source_name(path_or_file))[1]


def _inspect(f, source=None) -> tuple:
    """``(seq, stream_info dict)`` from one decode of the open binary file ``f``."""
    seq, dec = _decode_file(f, source or "<stream>")
    info = dict(dec.info)
    info["fps"] = seq.fps
    info["frames"] = len(seq)
    info["duration"] = seq.duration
    info["bit_rate"] = info["bits"] / seq.duration if seq.duration > 0 else 0.0
    info["mask_types"] = sorted(info["mask_types"])
    tcs = info.pop("time_codes")
    info["time_code"] = "%02d:%02d:%02d" % tcs[0] if tcs else None
    info["bit_rate"] = round(info["bit_rate"], 1)
    return seq, info


# --------------------------------------------------------------------------- registry
def _sniff(head: bytes) -> bool:
    return head[:4] == OBJECT_START_CODE.to_bytes(4, "big")


def _reader(f, source=None, **kw):
    return _decode_file(f, source or "<stream>")[0]


def _writer(seq, f, **kw):
    f.write(encode_fba(seq, **kw))


class _FbaStreamWriter(OutputWriter):
    """The format's ``open_writer`` (registry): chunks (short FapSequences) to ``FbaEncoder`` in
    blocks of at least ``buffer_frames`` frames (the encoder plans a block at a time, starting
    each with an I-plane), written atomically to a path. The bitstream has no name field, so
    ``name`` is not used. An adapter until ``FbaEncoder`` takes this shape itself."""

    def __init__(self, path_or_file, fps, name=None, *, buffer_frames=9000, **opts):
        # 9000 frames: 5 minutes at 30 fps, a few MB of arrays, a few I-planes per hour.
        import io

        from .._files import open_output
        FbaEncoder(io.BytesIO(), fps, **opts)      # bad arguments: refused before any file exists
        self._out = open_output(path_or_file)
        self.enc = FbaEncoder(self._out.file, fps, buffer_frames=buffer_frames, **opts)
        self._parts, self._n = [], 0

    def write(self, chunk) -> None:
        self._parts.append(chunk)
        self._n += len(chunk)
        if self._n >= self.enc.buffer_frames:
            self._drain()

    def _drain(self) -> None:
        if self._parts:
            self.enc.write_sequence(FapSequence.concatenate(self._parts))
            self._parts, self._n = [], 0

    def close(self) -> None:
        try:
            self._drain()
            self.enc.close()
        except BaseException:
            self._out.discard()
            raise
        self._out.commit()                         # renames the temporary file into place

    def abort(self) -> None:
        self._parts = []
        self._out.discard()


register_format(Format("fba", (".fba",), _sniff, _reader, _writer,
                       "MPEG-4 FBA bitstream (predictive FAP coding)", inspect=_inspect,
                       open_writer=_FbaStreamWriter))
