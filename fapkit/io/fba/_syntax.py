"""The fixed-length syntax of the FBA bitstream, declared once for both directions.

Every ``u(n)`` field of ``spec/fba-bitstream.md`` (sections 1-3) is declared here, in stream
order, as a ``Field`` inside a ``Struct`` (a run of fields always sent together) or an
``Optional`` (a 1-bit flag, then a struct when the flag is 1); the encoder writes these
declarations and the decoder reads the same ones, as fontTools compiles and decompiles a
table from one format declaration. Only the arithmetic-coded segments are code (``_arith``).

A field's ``name`` is the name the profile gives it and the decoder's messages use ("stream
ends inside frame_rate ..."); ``fixed`` is the only value a conforming stream carries there
(markers 1, coding_type 0, fba_object_mask 01), which the encoder writes and the decoder
checks at once, raising ``error`` at the field's first bit.

Reading: a struct whose bits are all present is taken with one look-up and split by shifts;
otherwise it is read field by field, so a cut-off stream names the field it ends in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ... import spec
from ...errors import EncodeError
from ...rates import register_rate_range

# --------------------------------------------------------------------------- start codes
# spec/fba-bitstream.md section 1.
START_CODE_BITS = 32
OBJECT_START_CODE = 0x000001BA
PLANE_START_CODE = 0x000001BB
END_CODE = 0x000001B1
#: Version-1 start codes some old streams carry; not supported (section 6).
OLD_START_CODES = (0x00000101, 0x00000103)

#: The frame rate a decoder assumes when a stream carries none (Decision D2).
DEFAULT_FPS = 25.0


def stuffing(pos: int) -> tuple:
    """``next_start_code()`` at bit ``pos``: ``(bits, n)``, a 0 then 1s up to the next byte
    boundary (a whole ``01111111`` when ``pos`` is aligned), so ``n`` is 1..8."""
    n = 8 - (pos & 7)
    return (1 << (n - 1)) - 1, n


# --------------------------------------------------------------------------- declarations
@dataclass(frozen=True)
class Field:
    """One ``u(bits)`` field. ``error`` (a str, or a callable of the value) is the decoder's
    message when the value is not ``fixed``."""
    name: str
    bits: int
    fixed: int | None = None
    error: object = None

    def check(self, value: int):
        """The decoder's message for ``value``, or None when it is allowed."""
        if self.fixed is None or value == self.fixed:
            return None
        return self.error(value) if callable(self.error) else self.error


def _marker(where: str) -> Field:
    return Field("marker_bit", 1, fixed=1, error=f"marker bit is 0 ({where})")


class Struct:
    """Fields always sent together, in order."""

    def __init__(self, *fields: Field):
        self.fields = fields
        self.bits = sum(f.bits for f in fields)
        self._shifts = []
        left = self.bits
        for f in fields:
            left -= f.bits
            self._shifts.append((left, (1 << f.bits) - 1))
        # (index, fixed value, bit offset in the struct) of the fields the decoder checks
        self._checked = tuple((i, f.fixed, self.bits - self._shifts[i][0] - f.bits)
                              for i, f in enumerate(fields) if f.fixed is not None)

    def pack(self, values) -> int:
        """The struct's bits as one int; ``values`` for the fields without ``fixed`` (in
        order), the fixed ones are filled in."""
        acc = 0
        it = iter(values)
        for f in self.fields:
            v = f.fixed if f.fixed is not None else next(it)
            acc = (acc << f.bits) | (int(v) & ((1 << f.bits) - 1))
        return acc

    def write(self, out, *values) -> None:
        out.u(self.pack(values), self.bits)

    def read(self, src) -> list:
        """All field values (fixed ones included). ``src`` has ``pos``, ``peek(pos, n)``
        (-1 when the bits are not all present) and ``u(n, name)``; a fixed field with
        another value raises ``src.stop(message, position)``."""
        start = src.pos
        word = src.peek(start, self.bits)
        if word < 0:
            return self._read_each(src)
        values = [(word >> s) & m for s, m in self._shifts]
        for i, fixed, offset in self._checked:
            if values[i] != fixed:
                raise src.stop(self.fields[i].check(values[i]), start + offset)
        src.pos = start + self.bits
        return values

    def _read_each(self, src) -> list:
        values = []
        for f in self.fields:
            at = src.pos
            v = src.u(f.bits, f.name)
            msg = f.check(v)
            if msg is not None:
                raise src.stop(msg, at)
            values.append(v)
        return values


class Optional:
    """A 1-bit flag; when it is 1, ``body`` follows."""

    def __init__(self, flag: str, body: Struct):
        self.flag = Field(flag, 1)
        self.body = body

    def write(self, out, values) -> None:
        """``values`` (for the body's non-fixed fields) or None to send the flag 0."""
        if values is None:
            out.u(0, 1)
        else:
            out.u((1 << self.body.bits) | self.body.pack(values), 1 + self.body.bits)

    def read(self, src):
        """The body's values, or None when the flag is 0."""
        if not src.u(1, self.flag.name):
            return None
        return self.body.read(src)


def _object_mask_error(v: int) -> str:
    if v == 0:
        return "fba_object_mask 00: the plane carries neither FAPs nor BAPs"
    return f"body animation not supported (fba_object_mask {v:02b}: BAPs)"


# ---- plane header (section 2)
#: fba_object_mask 01: the plane carries FAPs (fapkit supports no other).
FBA_OBJECT_MASK_FAPS = 1
PLANE_TYPE = Struct(Field("is_intra", 1),
                    Field("fba_object_mask", 2, fixed=FBA_OBJECT_MASK_FAPS, error=_object_mask_error))
FRAME_RATE = Optional("is_frame_rate", Struct(Field("frame_rate", 8), Field("seconds", 4),
                                               Field("frequency_offset", 1)))
TIME_CODE = Optional("is_time_code", Struct(Field("time_code_hours", 5),
                                             Field("time_code_minutes", 6),
                                             _marker("in the time code"),
                                             Field("time_code_seconds", 6)))
#: The largest hour a time code carries (the minutes and seconds: 59).
MAX_TIME_CODE_HOURS = 23


class Skip:
    """skip_frames: a flag, then 4-bit pieces repeated while a piece is 15; the skip is their
    sum (section 2)."""

    flag = Field("skip_frames", 1)
    piece = Field("number_of_frames_to_skip", 4)
    #: A piece of this value is followed by another piece.
    more = (1 << 4) - 1
    #: Eight pieces of 15 at once (a whole number of pieces, within ``peek``'s reach).
    RUN_BITS = 32
    RUN = (1 << RUN_BITS) - 1

    @classmethod
    def write(cls, out, skip: int) -> None:
        if skip == 0:
            out.u(0, 1)
            return
        out.u(1, 1)
        pieces, last = divmod(int(skip), cls.more)
        if pieces:   # all the 15s at once: one run of 1 bits (a loop would be quadratic)
            out.u((1 << cls.piece.bits * pieces) - 1, cls.piece.bits * pieces)
        out.u(last, cls.piece.bits)

    @classmethod
    def read(cls, src) -> int:
        if not src.u(1, cls.flag.name):
            return 0
        total = 0
        # A long run of 15s 32 bits (8 pieces) per look-up: piece by piece, a 1 MB run took
        # 4 s. The run is only counted; the frames it skips are never made.
        while src.peek(src.pos, cls.RUN_BITS) == cls.RUN:
            src.pos += cls.RUN_BITS
            total += cls.RUN_BITS // cls.piece.bits * cls.more
        while True:
            piece = src.u(cls.piece.bits, cls.piece.name)
            total += piece
            if piece != cls.more:
                return total


#: Largest frame-number gap (or first frame number) the encoder writes (Decision D10).
#: skip_frames codes a gap in 4-bit pieces of 15 frames, so its size grows with the gap:
#: 2**24 frames (7.8 days at 25 fps) already take 0.56 MB; a typo'd frame number of 10**12
#: would take 33 GB.
MAX_SKIP_FRAMES = 2 ** 24


def skip_size(skip: int) -> str:
    """What ``Skip`` costs for ``skip`` frames, for the encoder's messages."""
    mb = (int(skip) // Skip.more + 1) * Skip.piece.bits / 8 / 1e6
    return f"which skip_frames codes in 4-bit pieces of 15 frames ({mb:.3g} MB)"


# ---- I-plane data (section 3)
FAP_QUANT = Struct(Field("fap_quant", 5))
#: Largest fap_quant (the field's width).
MAX_FAP_QUANT = (1 << FAP_QUANT.bits) - 1
#: One per FAP group (spec/groups.csv), in group order.
GROUP_MASK = Struct(_marker("before a fap_mask_type"), Field("fap_mask_type", 2))
#: fap_mask_type values: none of the group, a bit per FAP (2: the same, "decoder may
#: interpolate"; read as 1), all of the group.
MASK_NONE, MASK_LIST, MASK_LIST_INTERPOLATE, MASK_ALL = 0, 1, 2, 3
MASK_BIT = Field("fap mask bit", 1)
CODING = Struct(Field("suggested_gender", 1),
                Field("coding_type", 1, fixed=0, error="DCT coding mode not supported (coding_type 1)"),
                Field("new bound flag", 1), Field("new bound flag", 1),   # new I max, I min
                Field("new bound flag", 1), Field("new bound flag", 1))   # new P max, P min
#: New bounds: per group 2..10 a marker before the 1st, 5th, 9th, ... FAP of the group, and
#: an m for every masked FAP; the bound is +-m * RANGE_DELTA steps.
BOUND_MARKER = _marker("in the new bounds")
BOUND_MARKER_EVERY = 4
BOUND = Field("bound", 5)

# The mask groups, as tuples of 0-based columns (spec/groups.csv).
GROUPS = tuple(tuple(f - 1 for f in g.faps) for g in spec.groups())


def write_group_masks(out, mask_row) -> None:
    """The ten group masks of an I-plane for ``mask_row`` (68,) bool."""
    for g in GROUPS:
        present = mask_row[list(g)]
        if present.all():
            GROUP_MASK.write(out, MASK_ALL)
        elif not present.any():
            GROUP_MASK.write(out, MASK_NONE)
        else:
            GROUP_MASK.write(out, MASK_LIST)
            for b in present:
                out.u(int(b), MASK_BIT.bits)


def read_group_masks(src, mask, mask_types: set) -> None:
    """Read the ten group masks into ``mask`` (68,) bool; the types seen go to ``mask_types``."""
    for g in GROUPS:
        t = GROUP_MASK.read(src)[1]
        mask_types.add(t)
        if t == MASK_ALL:
            mask[list(g)] = True
        elif t in (MASK_LIST, MASK_LIST_INTERPOLATE):
            for c in g:
                mask[c] = bool(src.u(MASK_BIT.bits, MASK_BIT.name))


def write_new_bounds(out, m_values, mask_row) -> None:
    """One new-bounds pass: ``m_values`` (68,) int, |bound| / RANGE_DELTA of masked FAPs."""
    for g in GROUPS[1:]:
        for j, c in enumerate(g):
            if j % BOUND_MARKER_EVERY == 0:
                out.u(BOUND_MARKER.fixed, BOUND_MARKER.bits)
            if mask_row[c]:
                out.u(int(m_values[c]), BOUND.bits)


def read_new_bounds(src, mask_row, into, sign: int) -> None:
    """One new-bounds pass into ``into`` (68,) int64: ``sign * m * RANGE_DELTA`` for masked FAPs."""
    for g in GROUPS[1:]:
        for j, c in enumerate(g):
            if j % BOUND_MARKER_EVERY == 0 and src.u(1, BOUND_MARKER.name) != BOUND_MARKER.fixed:
                raise src.stop(BOUND_MARKER.error, src.pos - 1)
            if mask_row[c]:
                into[c] = sign * src.u(BOUND.bits, BOUND.name) * spec.RANGE_DELTA


# --------------------------------------------------------------------------- frame rate
#: The rates the frame_rate (8 bits, whole fps), seconds (4 bits, sixteenths) and
#: frequency_offset (x 1000/1001) fields can carry: 1/16 x 1000/1001 to 255 15/16 fps.
BITSTREAM_RATES = register_rate_range("bitstream", 1 / 16 * 1000 / 1001, 255 + 15 / 16,
                                      "the FBA frame-rate fields")


def rate_fields(rate: float) -> tuple:
    """Encode a frame rate as (frame_rate, seconds, frequency_offset) (profile "Plane header")."""
    rate = float(rate)
    if not math.isfinite(rate) or rate <= 0:
        raise EncodeError(f"frame rate must be positive, got {rate!r}")
    if rate not in BITSTREAM_RATES:
        # Checked before any arithmetic: 1e308 * 16 overflows to infinity (issue 12 item 5).
        raise EncodeError(f"frame rate {rate:g} is outside what the 8-bit frame_rate field carries")
    sixteenths = rate * 16
    if abs(sixteenths - round(sixteenths)) <= 1e-9:
        v, off = int(round(sixteenths)), 0
    else:
        sixteenths = rate * 1001 / 1000 * 16
        if abs(sixteenths - round(sixteenths)) > 1e-3:
            raise EncodeError(f"frame rate {rate:g} cannot be written: the bitstream carries "
                              "multiples of 1/16 fps, optionally times 1000/1001")
        v, off = int(round(sixteenths)), 1
    frame_rate, seconds = divmod(v, 16)
    if frame_rate > 255 or v == 0:
        raise EncodeError(f"frame rate {rate:g} is outside what the 8-bit frame_rate field carries")
    return frame_rate, seconds, off


def rate_value(frame_rate: int, seconds: int, offset: int) -> float:
    """The frame rate a decoder computes from the three fields (real division)."""
    rate = frame_rate + seconds / 16
    return rate * 1000 / 1001 if offset else rate
