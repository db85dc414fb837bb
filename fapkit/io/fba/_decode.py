"""The FBA decoder: ``FbaDecoder`` / ``iter_fba_frames`` (streaming, constant memory) and
``decode_fba`` / ``read_fba`` / ``stream_info``. Fixed fields come from ``_syntax``, the
period layout from ``_plan``, the arithmetic segments from ``_arith``.
"""
from __future__ import annotations

import io
import warnings

import numpy as np

from ..._files import open_source, source_name
from ...errors import ArgumentError, DecodeError, FormatWarning, TruncatedStreamError
from ...stream import NUM_EXPRESSION_FIELDS, NUM_VISEME_FIELDS, FapFrame, FapSequence
from .. import _arith
from ._plan import (DEFAULT_I_MAX, DEFAULT_I_MIN, DEFAULT_P_MAX, DEFAULT_P_MIN, EXPRESSION_CODED,
                    HL_RAW, NUM_FAPS, VISEME_CODED, Period)
from ._syntax import (CODING, DEFAULT_FPS, END_CODE, FAP_QUANT, FRAME_RATE, MAX_TIME_CODE_HOURS,
                      OBJECT_START_CODE, OLD_START_CODES, PLANE_START_CODE, PLANE_TYPE,
                      START_CODE_BITS, TIME_CODE, Skip, rate_value, read_group_masks,
                      read_new_bounds, stuffing)


_INT32_MAX = int(np.iinfo(np.int32).max)
#: The plane-type bits of a P-plane carrying FAPs (is_intra 0, fba_object_mask 01).
_P_PLANE = PLANE_TYPE.pack([0])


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
    #: The most bits ``peek`` takes at once (a 5-byte window at any bit offset).
    MAX_PEEK = 33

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
        """The n (<= MAX_PEEK) bits at absolute pos, or -1 if they are not all present."""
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

    @staticmethod
    def stop(msg: str, pos: int) -> _Stop:
        """The error for a field that does not hold what the syntax allows (see _syntax)."""
        return _Stop(msg, pos)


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
        self.plane = -1         # the last plane yielded
        self._reach_of = None
        self._fps_warned = False
        self.info = dict(format="fba", i_planes=0, p_planes=0, fap_quant=None, fap_quants=[],
                         suggested_gender=None, mask_types=set(), plane_start_codes=0,
                         time_codes=[], frames=0, bits=0, trailing_bytes=0)

    def _error(self, stop: _Stop, plane):
        cls = TruncatedStreamError if stop.truncated else DecodeError
        return cls(stop.msg, source=self.source, plane=plane, bit_offset=stop.pos)

    def __iter__(self):
        for frame_number, period, values, vis, exp in self._planes():
            out_v = np.zeros(NUM_FAPS, np.int32)
            out_v[period.cols] = values
            viseme = np.zeros(NUM_VISEME_FIELDS, np.int32)
            expression = np.zeros(NUM_EXPRESSION_FIELDS, np.int32)
            if vis is not None:
                viseme[:] = vis
            if exp is not None:
                expression[:] = exp
            yield FapFrame(frame_number, period.mask.copy(), out_v, viseme, expression)

    def _planes(self):
        """Yield ``(frame_number, period, values, viseme_row, expression_row)`` per plane:
        values int64 (len(period.cols),) FAPU, the rows lists or None (not sent); nothing
        is copied (``_collect`` stores them straight into its arrays)."""
        src = self._src
        plane = None
        try:
            code = src.u(START_CODE_BITS, "the fba_object start code")
            if code != OBJECT_START_CODE:
                if code in OLD_START_CODES:
                    raise _Stop(f"version-1 start code 0x{code:08X} is not supported "
                                f"(expected 0x{OBJECT_START_CODE:08X})", 0)
                raise _Stop(f"not an FBA stream: expected the fba_object start code "
                            f"0x{OBJECT_START_CODE:08X}, found 0x{code:08X}", 0)
            plane = 0
            period = None
            frame_number = -1
            vis_prev = exp_prev = None
            info = self.info
            while True:
                kind = self._boundary()
                if kind == "end":
                    break
                plane_start = src.pos
                # the plane type in one look-up (PLANE_TYPE.read for the messages otherwise)
                word = src.peek(plane_start, PLANE_TYPE.bits)
                if word == _P_PLANE:
                    is_intra = 0
                    src.pos = plane_start + PLANE_TYPE.bits
                else:
                    is_intra = PLANE_TYPE.read(src)[0]
                if not is_intra and period is None:
                    raise _Stop("the first plane is a P-plane; a stream must start with an I-plane",
                                plane_start)
                if is_intra:
                    self._intra_header(plane)
                skip = Skip.read(src)
                frame_number = skip if frame_number < 0 else frame_number + 1 + skip
                if is_intra:
                    period = self._intra_data()
                    info["i_planes"] += 1
                else:
                    info["p_planes"] += 1
                values, vis, exp = self._segments(period, bool(is_intra), vis_prev, exp_prev)
                vis_prev, exp_prev = vis, exp
                info["frames"] += 1
                self.plane = plane
                yield (frame_number, period, values, None if vis is None else vis[1],
                       None if exp is None else exp[1])
                plane += 1
        except _Stop as stop:
            raise self._error(stop, plane) from None
        if self.fps is None:
            warnings.warn(f"{self.source}: no frame rate in the stream; assuming {DEFAULT_FPS:g} fps",
                          FormatWarning, stacklevel=3)
            self.fps = DEFAULT_FPS

    # ---------------------------------------------------------------- pieces
    def _boundary(self) -> str:
        """At a plane boundary: consume an optional plane start code; 'end' at the end code."""
        src = self._src
        p = src.pos
        pattern, k = stuffing(p)
        b = p + k
        stuff_ok = src.peek(p, k) == pattern
        if not stuff_ok and src.end - b >= START_CODE_BITS:
            return "plane"    # the common case, in one look-up: no start code here
        word = src.peek(b, START_CODE_BITS)
        if stuff_ok and word in (PLANE_START_CODE, END_CODE):
            src.pos = b + START_CODE_BITS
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
                raise _Stop(f"stream ends without the end code 0x{END_CODE:08X}", p, truncated=True)
            bits = src.peek(p, left)
            full = (pattern << START_CODE_BITS)
            if any(bits == ((full | c) >> (k + START_CODE_BITS - left))
                   for c in (PLANE_START_CODE, END_CODE)):
                raise _Stop("stream ends inside a start code", p, truncated=True)
        return "plane"

    def _trailing(self, pos):
        """Count the bytes after the end code for the warning without loading them: the file's
        size where it can seek, else read and dropped chunk by chunk (constant memory, linear
        time; loading them into the window re-copied it per chunk: quadratic)."""
        src = self._src
        extra = max(src.end - pos, 0) // 8
        if not src.eof:
            f = src.f
            try:
                seekable = f.seekable()
            except (AttributeError, OSError, ValueError):
                seekable = False
            if seekable:
                here = f.tell()
                extra += max(f.seek(0, io.SEEK_END) - here, 0)
            else:
                while True:
                    data = f.read(src.chunk)
                    if not data:
                        break
                    extra += len(data)
            src.eof = True
        if extra > 0:
            self.info["trailing_bytes"] = extra
            warnings.warn(f"{self.source}: {extra} byte(s) after the end code ignored",
                          FormatWarning, stacklevel=3)

    def _intra_header(self, plane):
        src = self._src
        at = src.pos + 1          # where the fields after the flag start
        rate_fields = FRAME_RATE.read(src)
        if rate_fields is not None:
            rate = rate_value(*rate_fields)
            if rate == 0:
                raise _Stop("frame rate 0", at)
            if self.fps is None:
                self.fps = rate
            elif rate != self.fps and not self._fps_warned:
                self._fps_warned = True
                warnings.warn(f"{self.source}: plane {plane} changes the frame rate to {rate:g} fps; "
                              f"keeping the stream's {self.fps:g} fps", FormatWarning, stacklevel=3)
        elif self.fps is None:
            warnings.warn(f"{self.source}: the first I-plane has no frame rate; assuming "
                          f"{DEFAULT_FPS:g} fps", FormatWarning, stacklevel=3)
            self.fps = DEFAULT_FPS
        at = src.pos + 1
        time_code = TIME_CODE.read(src)
        if time_code is not None:
            hours, minutes, _, seconds = time_code
            if hours > MAX_TIME_CODE_HOURS or minutes > 59 or seconds > 59:
                raise _Stop(f"time code {hours}:{minutes:02d}:{seconds:02d} out of range", at)
            if len(self.info["time_codes"]) < 1000:
                self.info["time_codes"].append((hours, minutes, seconds))

    def _intra_data(self) -> Period:
        src = self._src
        fap_quant = FAP_QUANT.read(src)[0]
        mask = np.zeros(NUM_FAPS, bool)
        read_group_masks(src, mask, self.info["mask_types"])
        gender, _, *flags = CODING.read(src)
        bounds = [DEFAULT_I_MAX.copy(), DEFAULT_I_MIN.copy(), DEFAULT_P_MAX.copy(), DEFAULT_P_MIN.copy()]
        for t in range(4):
            if flags[t]:
                read_new_bounds(src, mask, bounds[t], 1 if t % 2 == 0 else -1)
        if self.info["fap_quant"] is None:
            self.info["fap_quant"] = fap_quant
            self.info["suggested_gender"] = gender
        if fap_quant not in self.info["fap_quants"]:
            self.info["fap_quants"].append(fap_quant)
        return Period(fap_quant, mask, *bounds)

    def _arith(self, period, ids, what):
        src = self._src
        # Look-ahead bound: a segment can take at most this many bits (see _arith).
        src.ensure(src.pos + _arith.MAX_BITS_PER_SYMBOL * len(ids) + 2 * _arith.SEGMENT_OVERHEAD_BITS)
        out = np.empty(len(ids), np.int64)
        m = period.models
        status, p = _arith.decode_segment(src.arr, src.end - src.start, src.pos - src.start,
                                          m.freq, m.tree, m.total, m.base, ids, out)
        p += src.start
        if status == _arith.TRUNCATED:
            raise _Stop(f"stream ends inside the {what} segment", src.pos, truncated=True)
        if status == _arith.BAD_STUFFING:
            raise _Stop(f"corrupt {what} segment: a stuffing 1 bit is missing after "
                        f"{_arith.STUFF_ZEROS} zeros", p)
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
            fields, ids, what, width = VISEME_CODED, (period.vis_ids_i if intra else period.vis_ids_p), \
                "viseme", NUM_VISEME_FIELDS
        else:
            fields, ids, what, width = EXPRESSION_CODED, (period.exp_ids_i if intra else period.exp_ids_p), \
                "expression", NUM_EXPRESSION_FIELDS
        syms = self._arith(period, ids, what)
        rec, bad = period.hl_decode(fields, syms, None if intra else prev[0], intra)
        if bad is not None:
            raise _Stop(f"corrupt {what} segment: {bad.name} outside {bad.min}..{bad.max}", at)
        row = [0] * width
        for f, r in zip(fields, rec):
            row[f.index] = r
        for raw in HL_RAW[fap]:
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
                if period is not self._reach_of:
                    # Upper bounds of |an I value| and of |a P step| in this period: the
                    # int32 check below needs the values themselves only near the limit.
                    self._reach_of = period
                    self._reach_i = int((np.maximum(np.abs(period.lo_i), np.abs(period.hi_i))
                                         * period.qstep).max())
                    self._step_p = int((np.maximum(np.abs(period.lo_p), np.abs(period.hi_p))
                                        * period.qstep).max())
                self._reach = self._reach_i
            else:
                syms = self._arith(period, period.ids_p, "low-level FAP")
                values = self._prev + (syms + period.lo_p) * period.qstep
                self._reach += self._step_p
                if self._reach > _INT32_MAX:
                    reach = int(max(values.max(), -values.min()))
                    if reach > _INT32_MAX:
                        raise _Stop("corrupt stream: a reconstructed FAP value leaves the int32 "
                                    "range", at)
                    self._reach = reach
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
    """The rows of a decoded stream gathered straight into numpy blocks (no per-frame Python
    objects: a plane costs its bytes in the output arrays, whatever its size in the input),
    joined into exact-size arrays at the end one block at a time, so the peak is the output
    arrays plus one block."""

    #: The largest block; blocks start at FIRST_BLOCK rows and double up to it (a short
    #: stream does not pay for a full block).
    BLOCK = 1 << 15
    FIRST_BLOCK = 1 << 8

    def __init__(self):
        self.blocks = []
        self.n = 0           # rows in the full blocks
        self.size = 0
        self._new_block()

    def _new_block(self):
        k = self.size = min(self.BLOCK, max(self.FIRST_BLOCK, 2 * self.size))
        self.fn = np.empty(k, np.int64)
        self.mask = np.empty((k, NUM_FAPS), bool)
        self.values = np.zeros((k, NUM_FAPS), np.int32)
        self.vis = np.zeros((k, NUM_VISEME_FIELDS), np.int32)
        self.exp = np.zeros((k, NUM_EXPRESSION_FIELDS), np.int32)
        self.i = 0           # rows used in the current block
        self.period = None   # the period whose mask rows start at self.period_row
        self.period_row = 0

    def _close_period(self):
        if self.period is not None:
            self.mask[self.period_row:self.i] = self.period.mask

    def add(self, frame_number, period, values, vis, exp):
        i = self.i
        if i == self.size:
            self._close_period()
            self.blocks.append((self.fn, self.mask, self.values, self.vis, self.exp))
            self.n += i
            self._new_block()
            i = 0
        if period is not self.period:
            # Mask rows are the period's: written once per run, not per plane.
            self._close_period()
            self.period, self.period_row = period, i
            cols = period.cols
            # a run of columns as a slice (a fancy index costs several times more per row)
            contiguous = len(cols) and cols[-1] - cols[0] + 1 == len(cols)
            self.cols = slice(int(cols[0]), int(cols[-1]) + 1) if contiguous else cols
        self.fn[i] = frame_number
        if len(values):
            self.values[i, self.cols] = values
        if vis is not None:
            self.vis[i] = vis
        if exp is not None:
            self.exp[i] = exp
        self.i = i + 1

    def __len__(self):
        return self.n + self.i

    def sequence(self, fps) -> FapSequence:
        self._close_period()
        n = len(self)
        parts = self.blocks + [(self.fn, self.mask, self.values, self.vis, self.exp)]
        self.blocks = []
        self.fn = self.mask = self.values = self.vis = self.exp = None
        out = [np.empty((n,) + p.shape[1:], p.dtype) for p in parts[0]]
        at = 0
        parts.reverse()
        while parts:
            part = parts.pop()       # dropped after the copy: at most one block extra
            k = min(len(part[0]), n - at)
            for dst, src in zip(out, part):
                dst[at:at + k] = src[:k]
            at += k
            del part
        return _trusted_sequence(fps or DEFAULT_FPS, *out)


def _trusted_sequence(fps, frame_numbers, mask, values, viseme, expression) -> FapSequence:
    """A FapSequence of arrays the decoder made, without the constructor's normalising copies
    (values int32 already 0 where the mask is False and in columns 0-1, sub-fields 0 where
    their FAP is not sent): those copies tripled the peak memory of a long stream.
    The bitstream has no name field: the name is empty, as for a header-less text file,
    rather than a made-up one that ``fapkit info`` would show as the stream's."""
    seq = FapSequence.__new__(FapSequence)
    seq.fps = float(fps)
    seq.frame_numbers, seq.mask, seq.values = frame_numbers, mask, values
    seq.viseme, seq.expression, seq.name = viseme, expression, ""
    return seq


#: The most frames ``decode_fba`` / ``read_fba`` / ``fapkit.read`` decode by default
#: (2.4 hours at 30 fps; about 100 MB of arrays). A plane can take as little as 4 bits, so
#: without a bound a 1 MB file makes 2 million frames (0.8 GB of arrays); a longer stream
#: is read with a larger ``max_frames`` (or None: no bound).
DEFAULT_MAX_FRAMES = 1 << 18


def _decode_file(f, source, max_frames=DEFAULT_MAX_FRAMES) -> tuple:
    if max_frames is not None and (isinstance(max_frames, bool) or int(max_frames) != max_frames
                                   or max_frames < 0):
        raise ArgumentError(f"max_frames must be a whole number >= 0 or None, got {max_frames!r}")
    dec = FbaDecoder(f, source)
    rows = _Collector()
    limit = -1 if max_frames is None else int(max_frames)
    try:
        for row in dec._planes():
            if len(rows) == limit:
                raise DecodeError(f"the stream has more than {limit} frames (the max_frames "
                                  "limit; a longer stream is read with a larger max_frames, or "
                                  "None for no limit)",
                                  source=dec.source, plane=dec.plane,
                                  bit_offset=dec._src.pos)
            rows.add(*row)
    except DecodeError as exc:
        exc.partial = rows.sequence(dec.fps)
        raise
    return rows.sequence(dec.fps), dec


def decode_fba(data, source="<bytes>", max_frames=DEFAULT_MAX_FRAMES) -> FapSequence:
    """Decode FBA bytes into a FapSequence (values int32 (n, 68) FAPU).

    ``max_frames`` (int or None): decode at most this many frames (``DEFAULT_MAX_FRAMES``);
    a stream with more raises DecodeError. Memory is the output arrays (about 390 bytes a
    frame) plus a constant.

    Raises DecodeError / TruncatedStreamError naming plane and bit offset; ``exc.partial``
    holds the planes decoded before the error as a FapSequence.
    """
    return _decode_file(io.BytesIO(bytes(data)), source, max_frames)[0]


def read_fba(path_or_file, source=None, max_frames=DEFAULT_MAX_FRAMES) -> FapSequence:
    """Read an FBA file (path or binary file object) into a FapSequence (``max_frames`` as
    for ``decode_fba``)."""
    with open_source(path_or_file) as f:
        return _decode_file(f, source or source_name(path_or_file), max_frames)[0]


def stream_info(path_or_file, max_frames=DEFAULT_MAX_FRAMES) -> dict:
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
        return _inspect(f, source_name(path_or_file), max_frames)[1]


def _inspect(f, source=None, max_frames=DEFAULT_MAX_FRAMES) -> tuple:
    """``(seq, stream_info dict)`` from one decode of the open binary file ``f``."""
    seq, dec = _decode_file(f, source or "<stream>", max_frames)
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
