"""The FBA encoder: ``FbaEncoder`` (streaming) and ``encode_fba`` / ``write_fba`` /
``reconstruct``. Fixed fields come from ``_syntax``, the period plan from ``_plan``, the
arithmetic segments from ``_arith``.
"""
from __future__ import annotations

import io
import math
import warnings

import numpy as np

from ... import spec
from ..._files import OutputWriter, atomic_output, open_output
from ...errors import EncodeError, FapRangeError, FormatWarning, RangeWarning
from ...stream import NUM_EXPRESSION_FIELDS, NUM_VISEME_FIELDS, FapSequence
from .. import _arith
from . import _plan
from ._plan import (EXPRESSION_CODED, FIRST_LOW_COLUMN, HL_RAW, NUM_FAPS, VISEME_CODED, Period,
                    quantise)
from ._syntax import (CODING, DEFAULT_FPS, END_CODE, FAP_QUANT, FRAME_RATE, MAX_FAP_QUANT,
                      MAX_SKIP_FRAMES, MAX_TIME_CODE_HOURS, OBJECT_START_CODE, PLANE_START_CODE,
                      PLANE_TYPE, START_CODE_BITS, TIME_CODE, Skip, rate_fields, rate_value,
                      skip_size, stuffing, write_group_masks, write_new_bounds)


class _FieldWriter:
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


def _write_start_code(w: _arith.BitWriter, code: int) -> None:
    w.write(*stuffing(w.pos))
    w.write(code, START_CODE_BITS)


class FbaEncoder(OutputWriter):
    """Streaming FBA encoder: ``write`` chunks (short FapSequences), then ``close``.

    Frames are gathered in blocks of ``buffer_frames`` (so memory stays bounded), whatever the
    sizes of the chunks; each block is planned and written at once, starting with an I-plane
    (the tight bounds of an I-plane come from the frames it governs, so the encoder needs to
    see them first). A path is written atomically (``fapkit._files.open_output``): the file
    appears only when ``close`` succeeds; ``abort`` (or an exception inside a ``with`` block)
    leaves nothing behind. This is the format's ``open_writer``
    (``fapkit.io.registry.open_writer``), with the constructor shape of ``FapTextWriter``.

    Parameters
    ----------
    path_or_file : str, os.PathLike or binary file object
        Where the bytes go (written block by block).
    fps : float
        Frame rate; must be a multiple of 1/16 fps, optionally times 1000/1001.
    name : str or None
        Not used: the bitstream has no name field (accepted for the registry's writer shape).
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
        Frames per block (9000: 5 minutes at 30 fps, a few MB of arrays, a few I-planes an
        hour).
    rdo : float >= 0 or None
        Rate-distortion-optimised quantisation of the low-level P-plane residuals
        (spec/fba-bitstream.md D15): each residual may be one step nearer zero than the
        plain quantiser's when that lowers ``error^2 + rdo * qstep^2 * bits``; the error then
        stays within 1.5 steps. None (default): the plain quantiser. Needs fap_quant >= 1.

    Raises
    ------
    EncodeError
        Options or a frame rate the bitstream cannot carry, before any file exists; frames
        it cannot carry (``FapRangeError`` for values), when their block is encoded; a write
        after ``close``.

    Examples
    --------
    >>> with FbaEncoder("out.fba", 30, fap_quant=4) as enc:   # doctest: +SKIP
    ...     for chunk in chunks:
    ...         enc.write(chunk)
    """

    def __init__(self, path_or_file, fps, name=None, *, fap_quant=1, i_interval=None,
                 time_code=False, suggested_gender=0, bounds="tight", gaps="skip",
                 buffer_frames=9000, keep_reconstruction=False, rdo=None):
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
        self.fap_quant = int(fap_quant)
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
        self._qstep_all = _plan.qsteps(self.fap_quant)
        # High-level quantisation depends on fap_quant only; one layout serves all periods.
        zeros = np.zeros(NUM_FAPS, np.int64)
        self._hl_layout = Period(self.fap_quant, np.zeros(NUM_FAPS, bool), zeros, zeros, zeros, zeros)
        self._w = _arith.BitWriter()
        self._w.write(OBJECT_START_CODE, START_CODE_BITS)
        self._pending = []          # (frame_numbers, mask, values, viseme, expression) arrays
        self._n_pending = 0
        self._last_fn = None
        self._last_row = None
        self._closed = False
        self._keep = keep_reconstruction
        self.reconstruction = [] if keep_reconstruction else None
        #: Bit counts by where they go (see tools/bench_codec.py).
        self.stats = dict(i_planes=0, p_planes=0, i_header_bits=0, i_bounds_bits=0,
                          i_segment_bits=0, p_header_bits=0, p_segment_bits=0, start_code_bits=0,
                          p_symbols=0, p_entropy_bits=0.0, total_bits=0)
        # Last: nothing is created before the arguments are known to be good.
        self._out = open_output(path_or_file)
        self._f = self._out.file

    # ---------------------------------------------------------------- public
    def write(self, chunk: FapSequence) -> None:
        """Append all frames of a chunk, a FapSequence (values int (n, 68) FAPU, mask (n, 68)
        bool; its rate and name are not used: the encoder's are). Frame numbers continue
        those already written."""
        self._check_open()
        self._pending.append(tuple(np.array(a) for a in (chunk.frame_numbers, chunk.mask,
                                                          chunk.values, chunk.viseme,
                                                          chunk.expression)))
        self._n_pending += len(chunk)
        if self._n_pending >= self.buffer_frames:
            self._encode_pending(whole_blocks_only=True)

    def write_sequence(self, seq: FapSequence) -> None:
        """Encode the frames written so far and then ``seq``, now: ``seq`` starts a block
        (an I-plane). For callers that place I-planes themselves (tools/bench_codec.py)."""
        self._check_open()
        self._encode_pending()
        self._encode_arrays(seq.frame_numbers, seq.mask, seq.values, seq.viseme, seq.expression)

    def close(self) -> None:
        """Encode what is pending, write the end code and finish the output (a path appears
        now)."""
        if self._closed:
            return
        try:
            self._encode_pending()
            if self.stats["i_planes"] == 0 and self.fps != DEFAULT_FPS:
                # The frame rate lives in I-plane headers; with no planes a decoder reads 25 fps
                # (spec/fba-bitstream.md D2). Say so rather than lose the rate silently.
                warnings.warn(f"the stream has no frames, so the bitstream carries no frame rate: "
                              f"{self.fps:g} fps is lost and a decoder assumes {DEFAULT_FPS:g}",
                              FormatWarning, stacklevel=2)
            w = self._w
            _write_start_code(w, END_CODE)
            self.stats["total_bits"] = w.base + w.pos
            self._f.write(w.take_bytes())
        except BaseException:
            self._closed = True
            self._out.discard()
            raise
        self._closed = True
        self._out.commit()

    def abort(self) -> None:
        """Give up: nothing is finished (a path is left as it was)."""
        self._closed = True
        self._pending = []
        self._out.discard()

    # ---------------------------------------------------------------- blocks
    def _check_open(self) -> None:
        if self._closed:
            raise EncodeError("FbaEncoder: write after close")

    def _encode_pending(self, whole_blocks_only=False) -> None:
        """Encode the pending frames in blocks of ``buffer_frames``; with
        ``whole_blocks_only`` keep a last partial block pending."""
        if not self._pending:
            return
        arrays = [np.concatenate(a) for a in zip(*self._pending)]
        n = len(arrays[0])
        upto = n - n % self.buffer_frames if whole_blocks_only else n
        self._pending = [tuple(a[upto:] for a in arrays)] if upto < n else []
        self._n_pending = n - upto
        self._encode_arrays(*(a[:upto] for a in arrays))

    def _encode_arrays(self, fn, mask, vals, vis, exp) -> None:
        step = self.buffer_frames
        for a in range(0, len(fn), step):
            b = min(a + step, len(fn))
            self._encode_block(fn[a:b], mask[a:b], vals[a:b], vis[a:b], exp[a:b])

    def _check_block(self, fn, mask, vals, vis, exp):
        n = len(fn)
        if mask.shape != (n, NUM_FAPS) or vals.shape != (n, NUM_FAPS):
            raise EncodeError(f"mask and values must have shape ({n}, {NUM_FAPS})")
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
                                  f"skip of {fn[0]} frames, {skip_size(fn[0])}; at most "
                                  f"{MAX_SKIP_FRAMES} (renumber the frames)")
            big = np.flatnonzero(steps - 1 > MAX_SKIP_FRAMES)
            if len(big):
                i = big[0] + (1 if prev is None else 0)
                before = fn[i - 1] if i else prev
                gap = int(fn[i]) - int(before) - 1
                raise EncodeError(f"frame numbers jump from {before} to {fn[i]}: a gap of {gap} "
                                  f"frames, {skip_size(gap)}; at most {MAX_SKIP_FRAMES} "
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

    def _check_range(self, fn, vals):
        # Every value must be one an I-plane could carry: |q(x)| <= (31*60) // fap_quant
        # steps (with fap_quant 0: |x| <= 1860 FAPU). P-planes could drift further, but then
        # whether a stream can be written would depend on where I-planes fall; the rule is
        # the same for every plane (spec/fba-bitstream.md, Decisions).
        fap_quant = self.fap_quant
        limit = _plan.symbol_limit(fap_quant)
        top = limit * self._qstep_all + (self._qstep_all - 1) // 2   # largest |x| with |q(x)| <= limit
        top[:FIRST_LOW_COLUMN] = np.iinfo(np.int64).max
        bad = np.abs(vals) > top[None, :]
        if bad.any():
            r, c = np.argwhere(bad)[0]
            f = spec.fap(int(c) + 1)
            unit = f.unit or "FAPU"
            raise FapRangeError(
                f"FAP {f.number} ({f.name}) at frame {fn[r]}: value {vals[r, c]} {unit} cannot be "
                f"sent at fap_quant {fap_quant}: the bitstream carries at most +-{top[c]} {unit} for this "
                f"FAP ({limit} steps of {self._qstep_all[c]})"
                + (f" (lossless mode sends FAPU values within +-{spec.MAX_BOUND_STEPS}; use "
                   "fap_quant >= 1)" if fap_quant == 0 else ""))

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
            i = self._encode_period(fn, mask, vals, vis, exp, same_mask, i)
        self._last_fn = int(fn[-1])
        self._f.write(self._w.take_bytes())

    # ---------------------------------------------------------------- one I-plane period
    def _encode_period(self, fn, mask, vals, vis, exp, same_mask, i):
        fap_quant = self.fap_quant
        mask_row = mask[i]
        cols = np.flatnonzero(mask_row[FIRST_LOW_COLUMN:]) + FIRST_LOW_COLUMN
        qs = self._qstep_all[cols]
        limit = _plan.symbol_limit(fap_quant)
        q_i = quantise(vals[i, cols], qs)
        prev = q_i * qs
        recs = [prev]
        residuals = []
        n = len(fn)
        j = i + 1
        cap = self.i_interval
        while j < n and same_mask[j] and (cap is None or j - i < cap):
            q_d = quantise(vals[j, cols] - prev, qs)
            if len(q_d) and np.abs(q_d).max() > limit:
                break  # the residual would not fit any P bound: a new I-plane sends it
            prev = prev + q_d * qs
            recs.append(prev)
            residuals.append(q_d)
            j += 1
        rec = np.stack(recs)
        q_p = np.stack(residuals) if residuals else np.zeros((0, len(cols)), np.int64)
        bounds_sends = None
        if self.rdo is not None and len(q_p) and len(cols):
            q_p, rec_p, bounds_sends = _plan.rdo_period(fap_quant, self.rdo, self._choose_bounds, cols, qs,
                                                        q_i, vals[i + 1:j, cols], q_p, limit)
            j = i + 1 + len(q_p)
            rec = np.concatenate([rec[:1], rec_p])
        if len(cols) and np.abs(rec).max() > np.iinfo(np.int32).max:
            raise FapRangeError(f"frames {fn[i]}..{fn[j - 1]}: a reconstructed value leaves the "
                                "int32 range")

        # High-level fields (viseme segment, expression segment).
        hl = {}
        for flag, fields, arr in ((mask_row[0], VISEME_CODED, vis), (mask_row[1], EXPRESSION_CODED, exp)):
            if not flag:
                continue
            syms, recvals, prevrec = [], [], None
            for t in range(i, j):
                s, r = self._hl_layout.hl_encode(fields, arr[t], prevrec, t == i)
                syms.append(s)
                recvals.append(r)
                prevrec = r
            hl[fields[0].fap] = (syms, recvals)

        if bounds_sends is None:
            bounds_sends = self._choose_bounds(cols, q_i, q_p)
        *bounds, sends = bounds_sends
        period = Period(fap_quant, mask_row.copy(), *bounds)
        self._write_planes(fn, vis, exp, i, j, period, q_i, q_p, hl, bounds, sends)
        if self._keep:
            self.reconstruction.append((fn[i:j], mask_row, cols, rec,
                                        hl.get(1, (None, None))[1], hl.get(2, (None, None))[1],
                                        vis[i:j], exp[i:j]))
        return j

    def _choose_bounds(self, cols, q_i, q_p, p_need=None):
        """``_plan.choose_bounds`` with this encoder's fap_quant, bounds mode and forced
        flags (a method, so that tools/bench_codec.py can record the choice)."""
        return _plan.choose_bounds(self.fap_quant, self.bounds, cols, q_i, q_p, p_need,
                                   self._force_sends)

    # ---------------------------------------------------------------- writing
    def _time_code_values(self, frame: int):
        t = int(math.floor(frame / self.fps))
        hours, rest = divmod(t, 3600)
        minutes, seconds = divmod(rest, 60)
        if hours > MAX_TIME_CODE_HOURS:
            raise EncodeError(f"frame {frame}: time code {hours}:{minutes:02d}:{seconds:02d} "
                              f"exceeds {MAX_TIME_CODE_HOURS} hours")
        return hours, minutes, seconds

    def _write_planes(self, fn, vis, exp, i, j, period, q_i, q_p, hl, bounds, sends):
        w = self._w
        stats = self.stats
        prev_fn = self._last_fn if i == 0 else int(fn[i - 1])
        # ---- I-plane
        at_start_code = w.pos
        _write_start_code(w, PLANE_START_CODE)
        stats["start_code_bits"] += w.pos - at_start_code
        at_header = w.pos
        f = _FieldWriter()
        PLANE_TYPE.write(f, 1)                      # is_intra
        FRAME_RATE.write(f, self.rate)              # fapkit writes it in every I-plane
        TIME_CODE.write(f, self._time_code_values(int(fn[i])) if self.time_code else None)
        Skip.write(f, int(fn[i]) if prev_fn is None else int(fn[i]) - prev_fn - 1)
        FAP_QUANT.write(f, self.fap_quant)
        write_group_masks(f, period.mask)
        CODING.write(f, self.gender, *(int(s) for s in sends))
        f.flush(w)
        stats["i_header_bits"] += w.pos - at_header
        at_bounds = w.pos
        for t in range(4):
            if sends[t]:
                write_new_bounds(f, np.abs(bounds[t]) // _plan.RANGE_DELTA, period.mask)
        f.flush(w)
        stats["i_bounds_bits"] += w.pos - at_bounds
        at_segments = w.pos
        self._segments(period, hl, 0, True, vis[i], exp[i], q_i - period.lo_i if len(q_i) else q_i)
        stats["i_segment_bits"] += w.pos - at_segments
        stats["i_planes"] += 1
        # ---- P-planes
        if j - i > 1:
            sym_p = q_p - period.lo_p[None, :]
            stats["p_symbols"] += sym_p.size
            stats["p_entropy_bits"] += _empirical_entropy_bits(q_p)
        for t in range(i + 1, j):
            at_plane = w.pos
            self._p_header(int(fn[t] - fn[t - 1] - 1))
            if _emulates_start_code(w, at_plane):
                # The plane's first bits would read as stuffing + a start code: write a real
                # plane start code in front instead (profile "Stream"). The check is decided
                # by the header's first 3 bits (0, 01), so it is made before any segment.
                w.truncate(at_plane)
                _write_start_code(w, PLANE_START_CODE)
                stats["start_code_bits"] += w.pos - at_plane
                at_plane = w.pos
                self._p_header(int(fn[t] - fn[t - 1] - 1))
            header_bits = w.pos - at_plane
            self._segments(period, hl, t - i, False, vis[t], exp[t], sym_p[t - i - 1])
            stats["p_header_bits"] += header_bits
            stats["p_segment_bits"] += w.pos - at_plane - header_bits
            stats["p_planes"] += 1

    def _p_header(self, skip):
        f = _FieldWriter()
        PLANE_TYPE.write(f, 0)                      # is_intra
        Skip.write(f, skip)
        f.flush(self._w)

    def _segments(self, period, hl, r, intra, vis_row, exp_row, low_syms):
        w = self._w
        if period.vis:
            syms = hl[1][0][r]
            w.write_segment(period.models, period.vis_ids_i if intra else period.vis_ids_p, syms)
            for raw in HL_RAW[1]:                            # viseme_def
                w.write(int(vis_row[raw.index]), 1)
        if period.exp:
            syms = hl[2][0][r]
            w.write_segment(period.models, period.exp_ids_i if intra else period.exp_ids_p, syms)
            for raw in HL_RAW[2]:                            # init_face, expression_def
                w.write(int(exp_row[raw.index]), 1)
        if len(period.cols):
            w.write_segment(period.models, period.ids_i if intra else period.ids_p,
                            np.ascontiguousarray(low_syms, dtype=np.int64))


def _emulates_start_code(w: _arith.BitWriter, p: int) -> bool:
    """Would a decoder at plane boundary ``p`` read the bits written since as stuffing plus a
    plane start code or end code? (Conservative when fewer bits than the pattern exist.)"""
    pattern, k = stuffing(p)
    have = w.pos - p
    if have < 1:
        return False
    m = min(k, have)
    if w.bits(p, m) != pattern >> (k - m):
        return False
    if have <= k:
        return True
    m2 = min(START_CODE_BITS, w.pos - (p + k))
    got = w.bits(p + k, m2)
    return any(got == (code >> (START_CODE_BITS - m2)) for code in (PLANE_START_CODE, END_CODE))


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

    def rate(candidate):
        buf = io.BytesIO()
        _encode_with(seq, buf, candidate, **kw)
        return len(buf.getvalue()) * 8 / dur

    lo, hi = 1, MAX_FAP_QUANT
    if rate(hi) > bitrate:
        warnings.warn(f"target bit rate {bitrate:g} bit/s is not reachable: fap_quant {hi} gives "
                      f"{rate(hi):.0f} bit/s; using fap_quant {hi}", RangeWarning, stacklevel=3)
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
    quant = _resolve_quant(seq, fap_quant, bitrate, kw)
    out = io.BytesIO()
    _encode_with(seq, out, quant, **kw)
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
    quant = _resolve_quant(seq, fap_quant, bitrate, kw)
    enc = _encode_with(seq, io.BytesIO(), quant, keep=True, **kw)
    parts = []
    for fn, mask_row, cols, rec, vis_rec, exp_rec, vis, exp in enc.reconstruction:
        n = len(fn)
        values = np.zeros((n, NUM_FAPS), np.int64)
        values[:, cols] = rec
        v = np.zeros((n, NUM_VISEME_FIELDS), np.int64)
        e = np.zeros((n, NUM_EXPRESSION_FIELDS), np.int64)
        if vis_rec is not None:
            for fld, col in zip(VISEME_CODED, np.array(vis_rec).T):
                v[:, fld.index] = col
            for raw in HL_RAW[1]:
                v[:, raw.index] = vis[:, raw.index]
        if exp_rec is not None:
            for fld, col in zip(EXPRESSION_CODED, np.array(exp_rec).T):
                e[:, fld.index] = col
            for raw in HL_RAW[2]:
                e[:, raw.index] = exp[:, raw.index]
        parts.append(FapSequence(enc.fps, fn, np.repeat(mask_row[None], n, 0), values, v, e, seq.name))
    if not parts:
        return FapSequence.empty(enc.fps, seq.name)
    return FapSequence.concatenate(parts)
