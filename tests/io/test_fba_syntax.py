"""The declared fixed-length syntax of the FBA bitstream (fapkit/io/fba/_syntax.py).

The field widths are checked against the tables of spec/fba-bitstream.md sections 2 and 3,
written out here by hand; both directions of every declaration are exercised, including
the two ways a struct is read (all bits present at once, or field by field when the stream
ends inside it).
"""
import io

import numpy as np
import pytest

from fapkit import FapSequence, spec
from fapkit.errors import DecodeError, TruncatedStreamError
from fapkit.io import fba
from fapkit.io.fba import _syntax as S
from fapkit.io.fba._decode import _BitSource, _Stop
from fapkit.io.fba._encode import _FieldWriter


def widths(struct):
    return [(f.name, f.bits) for f in struct.fields]


def test_widths_follow_the_profile_tables():
    assert widths(S.PLANE_TYPE) == [("is_intra", 1), ("fba_object_mask", 2)]
    assert S.FRAME_RATE.flag.name == "is_frame_rate"
    assert widths(S.FRAME_RATE.body) == [("frame_rate", 8), ("seconds", 4), ("frequency_offset", 1)]
    assert S.TIME_CODE.flag.name == "is_time_code"
    assert widths(S.TIME_CODE.body) == [("time_code_hours", 5), ("time_code_minutes", 6),
                                        ("marker_bit", 1), ("time_code_seconds", 6)]
    assert (S.Skip.flag.bits, S.Skip.piece.bits, S.Skip.more) == (1, 4, 15)
    assert widths(S.FAP_QUANT) == [("fap_quant", 5)] and S.MAX_FAP_QUANT == 31
    assert widths(S.GROUP_MASK) == [("marker_bit", 1), ("fap_mask_type", 2)]
    assert widths(S.CODING) == [("suggested_gender", 1), ("coding_type", 1)] + [("new bound flag", 1)] * 4
    assert (S.BOUND.bits, S.BOUND_MARKER_EVERY) == (5, 4)
    # a bound's m field carries exactly the largest bound the profile allows
    assert (1 << S.BOUND.bits) - 1 == spec.MAX_BOUND_STEPS // spec.RANGE_DELTA
    assert [len(g) for g in S.GROUPS] == [len(g.faps) for g in spec.groups()]
    assert (S.OBJECT_START_CODE, S.PLANE_START_CODE, S.END_CODE) == (0x1BA, 0x1BB, 0x1B1)


def written(write) -> bytes:
    f = _FieldWriter()
    write(f)
    n = f.n
    return (f.acc << (-n % 8)).to_bytes((n + 7) // 8, "big"), n


def source(data: bytes) -> _BitSource:
    return _BitSource(io.BytesIO(data))


@pytest.mark.parametrize("struct, values, expect", [
    (S.PLANE_TYPE, (1,), (1, 1)),
    (S.PLANE_TYPE, (0,), (0, 1)),
    (S.TIME_CODE.body, (23, 59, 59), (23, 59, 1, 59)),
    (S.CODING, (1, 0, 1, 1, 0), (1, 0, 0, 1, 1, 0)),
])
def test_struct_writes_fixed_fields_and_reads_them_back(struct, values, expect):
    data, n = written(lambda f: struct.write(f, *values))
    assert n == struct.bits
    src = source(data)
    assert tuple(struct.read(src)) == expect and src.pos == struct.bits


@pytest.mark.parametrize("values", [None, (25, 0, 0), (29, 15, 1)])
def test_optional_round_trip(values):
    data, n = written(lambda f: S.FRAME_RATE.write(f, values))
    assert n == 1 + (0 if values is None else S.FRAME_RATE.body.bits)
    got = S.FRAME_RATE.read(source(data))
    assert (got if got is None else tuple(got)) == values


def test_time_code_bits_by_hand():
    data, n = written(lambda f: S.TIME_CODE.write(f, (1, 2, 3)))
    assert format(int.from_bytes(data, "big") >> (8 * len(data) - n), f"0{n}b") == \
        "1" "00001" "000010" "1" "000011"


@pytest.mark.parametrize("skip", [0, 1, 14, 15, 16, 29, 30, 31, 200])
def test_skip_round_trip(skip):
    data, n = written(lambda f: S.Skip.write(f, skip))
    assert n == (1 if skip == 0 else 1 + 4 * (skip // 15 + 1))
    src = source(data)
    assert S.Skip.read(src) == skip and src.pos == n


def test_group_masks_round_trip():
    rng = np.random.default_rng(3)
    row = rng.random(68) < 0.5
    row[list(S.GROUPS[3])] = True
    row[list(S.GROUPS[4])] = False
    data, n = written(lambda f: S.write_group_masks(f, row))
    mask, types = np.zeros(68, bool), set()
    src = source(data)
    S.read_group_masks(src, mask, types)
    assert (mask == row).all() and src.pos == n
    assert {S.MASK_ALL, S.MASK_NONE} <= types


def test_new_bounds_round_trip():
    row = np.zeros(68, bool)
    row[[2, 3, 20, 47, 67]] = True
    m = np.zeros(68, np.int64)
    m[row] = [1, 31, 7, 12, 30]
    data, n = written(lambda f: S.write_new_bounds(f, m, row))
    into = np.zeros(68, np.int64)
    S.read_new_bounds(source(data), row, into, -1)
    assert (into == -m * spec.RANGE_DELTA).all()


def test_fixed_field_error_is_the_same_with_all_bits_or_cut_short():
    # A time code with a 0 marker: found at the marker's bit whether the struct's bits are
    # all present (one look-up) or the stream ends inside the seconds after it (field by field).
    bits = "00001" "000010" "0" "000011"
    whole = int(bits, 2).to_bytes(3, "big")     # 18 bits + 6 padding bits
    for data in (whole, whole[:2]):              # 16 bits: ends inside time_code_seconds
        with pytest.raises(_Stop) as exc:
            S.TIME_CODE.body.read(source(data))
        assert exc.value.msg == "marker bit is 0 (in the time code)" and exc.value.pos == 11
    with pytest.raises(_Stop) as exc:
        S.CODING.read(source(bytes([0b01000000])))
    assert exc.value.msg == "DCT coding mode not supported (coding_type 1)" and exc.value.pos == 1


def test_cut_short_struct_names_the_field():
    data = int("00001" "000010" "1", 2).to_bytes(2, "big")[:1]   # 8 bits: inside the minutes
    with pytest.raises(_Stop) as exc:
        S.TIME_CODE.body.read(source(data))
    assert exc.value.truncated and exc.value.pos == 5
    assert exc.value.msg == "stream ends inside time_code_minutes (6 bits needed, 3 left)"


def test_object_mask_errors_name_the_field_bit():
    for mask, msg in ((0, "fba_object_mask 00: the plane carries neither FAPs nor BAPs"),
                      (2, "body animation not supported (fba_object_mask 10: BAPs)"),
                      (3, "body animation not supported (fba_object_mask 11: BAPs)")):
        with pytest.raises(_Stop) as exc:
            S.PLANE_TYPE.read(source(bytes([(1 << 7) | (mask << 5)])))
        assert exc.value.msg == msg and exc.value.pos == 1


def test_decode_error_partial_is_a_nameless_sequence():
    # decode_fba collects frames with FapSequence.from_frames; the partial result of an error
    # has the stream's rate and no name (the bitstream has no name field).
    seq = fba.decode_fba(fba.encode_fba(FapSequence.from_tracks({"open_jaw": [8, 12, 16]}, 30)))
    data = fba.encode_fba(seq)
    with pytest.raises(TruncatedStreamError) as exc:
        fba.decode_fba(data[:-4])
    assert isinstance(exc.value, DecodeError)
    assert exc.value.partial == seq and exc.value.partial.name == "" and exc.value.partial.fps == 30
