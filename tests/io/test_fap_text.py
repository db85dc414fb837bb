"""The text .fap codec: every variant of spec/fap-text-format.md, the corpus, errors, round trips."""
import io
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fapkit
from fapkit import spec
from fapkit.errors import DecodeError, EncodeError, FormatWarning
from fapkit.io.fap_text import (DEFAULT_FPS, decode_fap_text, encode_fap_text, read_fap_text,
                                sniff, write_fap_text)
from fapkit.stream import FapSequence

DATA = Path(__file__).resolve().parents[1] / "data" / "fap_text"
CORPUS = Path(__file__).resolve().parents[2] / ".." / "shared" / "fap_corpus"


def mask_line(faps, n=68):
    return " ".join("1" if k + 1 in faps else "0" for k in range(n))


def read_recording(source, **kw):
    """Read a file or bytes and return (sequence, list of FormatWarning messages)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if isinstance(source, Path):
            seq = read_fap_text(source, **kw)
        else:
            seq = decode_fap_text(source, source="t.fap", **kw)
    msgs = [str(w.message) for w in caught if issubclass(w.category, FormatWarning)]
    others = [w for w in caught if not issubclass(w.category, FormatWarning)]
    assert not others, [str(w.message) for w in others]
    return seq, msgs


def col(fap):
    return spec.fap(fap).index


# ------------------------------------------------------------------ canonical form
def test_canonical_fixture_values_and_byte_identity():
    raw = (DATA / "canonical.fap").read_bytes()
    seq, msgs = read_recording(DATA / "canonical.fap")
    assert msgs == []
    assert (seq.fps, seq.name, len(seq)) == (25.0, "canonical", 3)
    assert seq.frame_numbers.tolist() == [0, 1, 2]
    assert seq.faps_used() == [1, 2, 3, 4, 19, 48]
    assert seq.viseme.tolist() == [[3, 10, 40, 0], [3, 10, 63, 1], [0, 0, 0, 0]]
    assert seq.expression.tolist() == [[1, 20, 0, 0, 1, 0], [2, 63, 1, 10, 0, 1], [0] * 6]
    assert seq.values[:, col("open_jaw")].tolist() == [120, 240, -8]
    assert seq.values[:, col("lower_t_midlip")].tolist() == [-30, -60, 600]
    assert seq.values[:, col("close_t_l_eyelid")].tolist() == [5, 10, -1]
    assert seq.values[:, col("head_pitch")].tolist() == [-2000, 0, 30000]
    assert encode_fap_text(seq) == raw


def test_canonical_bytes_exactly():
    seq = FapSequence.from_tracks({"open_jaw": [10, -20], "raise_r_ear": [0, 7]}, fps=30, name="x")
    flags = mask_line({3, 66})
    assert encode_fap_text(seq) == f"2.1 x 30 2\n{flags}\n0 10 0\n{flags}\n1 -20 7\n".encode()


def test_fractional_fps_is_canonical_and_exact():
    raw = (DATA / "canonical_ntsc.fap").read_bytes()
    seq, msgs = read_recording(DATA / "canonical_ntsc.fap")
    assert msgs == [] and seq.fps == 29.97
    assert encode_fap_text(seq) == raw
    ntsc = FapSequence.from_tracks({"open_jaw": [1]}, fps=30000 / 1001)
    back, msgs = read_recording(encode_fap_text(ntsc))
    assert msgs == [] and back.fps == 30000 / 1001


def test_empty_sequence_round_trip():
    seq = FapSequence.empty(fps=25, name="none")
    data = encode_fap_text(seq)
    assert data == b"2.1 none 25 0\n"
    back, msgs = read_recording(data)
    assert msgs == [] and back == seq and len(back) == 0


def test_gapped_frames_written_as_they_are():
    seq = FapSequence.from_tracks({"open_jaw": [1, 2, 3]}, fps=25, frame_numbers=[0, 2, 5])
    data = encode_fap_text(seq)
    assert b"\n2 2\n" in data and b"\n5 3\n" in data
    with pytest.warns(FormatWarning, match="frame numbers jump from 0 to 2"):
        back = decode_fap_text(data)
    assert back == seq


LOW = spec.low_level_faps()


@pytest.mark.parametrize("fap", LOW, ids=[f.name for f in LOW])
def test_round_trip_each_low_level_fap_at_min_zero_max(fap):
    lo, hi = fap.i_range_fapu
    seq = FapSequence.from_tracks({fap.name: [lo, 0, hi]}, fps=25, name="t")
    data = encode_fap_text(seq)
    lines = data.decode().split("\n")
    assert lines[1] == mask_line({fap.number})
    assert lines[2:7:2] == [f"0 {lo}", "1 0", f"2 {hi}"]
    back, msgs = read_recording(data)
    assert msgs == [] and back == seq
    assert back.values[:, fap.index].tolist() == [lo, 0, hi]


@pytest.mark.parametrize("number", [1, 2])
def test_round_trip_high_level_fields_at_min_and_max(number):
    fields = spec.high_level_fields(number)
    lo = [f.min for f in fields]
    hi = [f.max for f in fields]
    sub = np.array([lo, hi])
    kw = {"viseme": sub} if number == 1 else {"expression": sub}
    seq = FapSequence.from_tracks({}, fps=25, **kw)
    data = encode_fap_text(seq)
    assert data.decode().split("\n")[4] == "1 " + " ".join(map(str, hi))
    back, msgs = read_recording(data)
    assert msgs == [] and back == seq


def test_all_68_faps_together_round_trip():
    rng = np.random.default_rng(7)
    lo = np.array([f.i_range_fapu[0] if not f.is_high_level else 0 for f in spec.faps()])
    hi = np.array([f.i_range_fapu[1] if not f.is_high_level else 0 for f in spec.faps()])
    values = rng.integers(lo, hi + 1, size=(50, 68))
    mask = np.ones((50, 68), bool)
    vis = rng.integers(0, 15, size=(50, 4))
    expr = rng.integers(0, 7, size=(50, 6))
    seq = FapSequence(25, np.arange(50), mask, values, vis, expr, name="all")
    back, msgs = read_recording(encode_fap_text(seq))
    assert msgs == [] and back == seq


# ------------------------------------------------------------------ Hypothesis
names = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=12)


@st.composite
def sequences(draw, contiguous=True):
    n = draw(st.integers(0, 12))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    mask = rng.random((n, 68)) < draw(st.floats(0, 1))
    big = draw(st.sampled_from([1000, 100000, 2 ** 31 - 1]))
    values = rng.integers(-big, big, size=(n, 68), endpoint=True)
    vis = rng.integers(0, 64, size=(n, 4))
    expr = rng.integers(0, 64, size=(n, 6))
    if contiguous:
        fn = np.arange(n)
    else:
        fn = np.cumsum(rng.integers(1, 50, size=n)) + rng.integers(0, 1000)
    fps = draw(st.floats(0.5, 1000, allow_nan=False, allow_infinity=False))
    return FapSequence(fps, fn, mask, values, vis, expr, name=draw(names))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequences())
def test_property_canonical_round_trip_is_silent_and_byte_identical(seq):
    data = encode_fap_text(seq)
    back, msgs = read_recording(data)
    assert msgs == []
    assert back == seq and back.name == seq.name
    assert encode_fap_text(back) == data


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequences(contiguous=False))
def test_property_round_trip_keeps_frame_numbers(seq):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)   # start/gap warnings are expected here
        back = decode_fap_text(encode_fap_text(seq))
    assert back == seq


@settings(max_examples=30, deadline=None)
@given(sequences(), st.sampled_from([" ", "  ", "\t", " \t "]), st.booleans())
def test_property_whitespace_variants_read_the_same(seq, sep, crlf):
    data = encode_fap_text(seq).decode()
    lines = [sep.join(ln.split(" ")) for ln in data.split("\n")]
    text = ("\r\n" if crlf else "\n").join(lines)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)
        back = decode_fap_text(text)
    assert back == seq


@settings(max_examples=30, deadline=None)
@given(sequences())
def test_property_decimal_spelling_reads_the_same(seq):
    lines = encode_fap_text(seq).decode().split("\n")
    for i in range(2, len(lines) - 1, 2):          # value lines: every number but the frame
        first, *rest = lines[i].split(" ")
        lines[i] = " ".join([first] + [f"{v}.0" for v in rest])
    text = "\n".join(lines)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        back = decode_fap_text(text)
    assert back == seq
    if any(len(ln.split(" ")) > 1 for ln in lines[2::2]):
        assert any("decimal values are rounded" in str(w.message) for w in caught)


# ------------------------------------------------------------------ variants (fixtures)
def test_comments_and_blank_lines_anywhere():
    seq, msgs = read_recording(DATA / "comments_blank.fap")
    assert len(seq) == 2 and seq.name == "commented"
    assert seq.values[:, [col(3), col(4), col(19), col(48)]].tolist() == [[1, 2, 3, 4], [5, 6, 7, 8]]
    assert len(msgs) == 2
    assert "line 1: '#' comment lines (3) are skipped" in msgs[0]
    assert "line 2: blank lines (2) are skipped" in msgs[1]


def test_header_name_with_spaces():
    seq, msgs = read_recording(DATA / "name_spaces.fap")
    assert seq.name == "AU Interpolation  test.fap" and seq.fps == 25
    assert seq.values[0, [col(19), col(20)]].tolist() == [626, -133]
    assert any("contains spaces" in m for m in msgs)
    with pytest.warns(FormatWarning, match="written as 'AU_Interpolation_test.fap'"):
        data = encode_fap_text(seq)
    assert data.startswith(b"2.1 AU_Interpolation_test.fap 25 1\n")


def test_version_2_0_is_not_rescaled_but_warned():
    seq, msgs = read_recording(DATA / "version_20.fap")
    assert seq.values[0, col(19)] == 20 and seq.fps == 2
    assert msgs == [f"{DATA / 'version_20.fap'}, line 1: version 2.0: VREng divides the values of "
                    "2.0 files by 20; fapkit reads them unchanged, as FAPU"]


def test_version_2_2():
    seq, msgs = read_recording(DATA / "version_22.fap")
    assert seq.values[0, col(19)] == 20
    assert len(msgs) == 1 and "version 2.2" in msgs[0]


def test_unknown_version_warns():
    seq, msgs = read_recording(b"1.9 old 25 1\n" + mask_line({3}).encode() + b"\n0 5\n")
    assert seq.values[0, col(3)] == 5
    assert len(msgs) == 1 and "unknown version '1.9'" in msgs[0]


def test_no_header_keeps_every_frame_and_assumes_25_fps():
    seq, msgs = read_recording(DATA / "no_header.fap")
    assert len(seq) == 3 and seq.fps == DEFAULT_FPS == 25 and seq.name == ""
    assert seq.values[:, col(3)].tolist() == [10, 30, 50]
    assert seq.values[:, col(5)].tolist() == [-20, -40, -60]
    assert len(msgs) == 2
    assert "line 6: the last line has no final newline" in msgs[0]
    assert "line 1: no header line" in msgs[1] and "Greta (Java) drops the first frame" in msgs[1]
    again, _ = read_recording(DATA / "no_header.fap", fps=10)
    assert again.fps == 10


def test_lone_number_in_place_of_header():
    seq, msgs = read_recording(DATA / "lone_number.fap")
    assert seq.frame_numbers.tolist() == [1720, 1760, 1800]
    assert seq.values[:, col(3)].tolist() == [100, 200, 300]
    assert any("'960' stands where a header" in m for m in msgs)
    assert any("frame numbers start at 1720" in m for m in msgs)


def test_69_flags():
    seq, msgs = read_recording(DATA / "flags_69.fap")
    assert seq.faps_used() == [19, 22]
    assert seq.values[:, [col(19), col(22)]].tolist() == [[626, 133], [600, 100]]
    assert msgs == [f"{DATA / 'flags_69.fap'}, line 2: 69 mask flags (Greta); the spare 69th flag "
                    "is 0 and is dropped"]


def test_fap1_fap2_as_one_number_each():
    seq, msgs = read_recording(DATA / "greta_one_number.fap")
    assert seq.mask[:, :3].tolist() == [[True, False, False], [True, True, True]]
    assert seq.viseme.tolist() == [[5, 0, 0, 0], [7, 0, 0, 0]]
    assert seq.expression.tolist() == [[0] * 6, [3, 0, 0, 0, 0, 0]]
    assert seq.values[1, col(3)] == 90
    assert any("line 3: FAP 1/FAP 2 written as one number each" in m for m in msgs)


def test_fap1_fap2_standard_and_one_number_decided_per_line():
    flags = mask_line({1, 2, 3}).encode()
    data = b"2.1 t 25 2\n" + flags + b"\n0 1 2 30 0 4 50 0 0 1 0 99\n" + flags + b"\n1 9 5 98\n"
    seq, msgs = read_recording(data)
    assert seq.viseme.tolist() == [[1, 2, 30, 0], [9, 0, 0, 0]]
    assert seq.expression.tolist() == [[4, 50, 0, 0, 1, 0], [5, 0, 0, 0, 0, 0]]
    assert seq.values[:, col(3)].tolist() == [99, 98]
    assert len(msgs) == 1 and "line 5: FAP 1/FAP 2 written as one number" in msgs[0]


def test_tabs():
    seq, msgs = read_recording(DATA / "tabs.fap")
    assert seq.values[:, [col(31), col(32)]].tolist() == [[-18, 9], [-20, 11]]
    assert len(msgs) == 1 and "line 3: separators other than single spaces (tabs)" in msgs[0]


def test_crlf_one_warning_per_file():
    seq, msgs = read_recording(DATA / "crlf.fap")
    assert seq.values[:, col(3)].tolist() == [100, 200]
    assert msgs == [f"{DATA / 'crlf.fap'}, line 1: CRLF line endings (the canonical form uses LF)"]


def test_lone_cr_line_ends():
    data = "2.1 mac 25 1\r" + mask_line({3}) + "\r0 7\r"
    seq, msgs = read_recording(data)
    assert seq.values[0, col(3)] == 7
    assert len(msgs) == 1 and "carriage returns without a line feed" in msgs[0]


def test_one_based_frame_numbers_kept():
    seq, msgs = read_recording(DATA / "one_based.fap")
    assert seq.frame_numbers.tolist() == [1, 2, 3]
    assert any("line 3: frame numbers start at 1, not 0" in m for m in msgs)


def test_gapped_frame_numbers_and_nframes():
    seq, msgs = read_recording(DATA / "gapped.fap")
    assert seq.frame_numbers.tolist() == [0, 2, 5]
    assert seq.values[:, col(3)].tolist() == [10, 20, 30]
    assert any("line 5: frame numbers jump from 0 to 2" in m for m in msgs)
    assert any("the header says 6 frames but the file holds 3" in m for m in msgs)


def test_decreasing_frame_numbers_warn():
    flags = mask_line({3})
    seq, msgs = read_recording(f"2.1 t 25 2\n{flags}\n5 1\n{flags}\n3 2\n")
    assert seq.frame_numbers.tolist() == [5, 3]
    assert any("line 5: frame number 3 follows 5" in m for m in msgs)


def test_decimal_values_rounded():
    seq, msgs = read_recording(DATA / "decimal.fap")
    assert seq.values[:, [col(3), col(4)]].tolist() == [[12, -4], [14, 200]]
    assert len(msgs) == 1 and "line 3: decimal values are rounded" in msgs[0]


def test_number_spelling_warns():
    flags = mask_line({3, 4, 5})
    seq, msgs = read_recording(f"2.1 t 25 1\n{flags}\n0 +5 007 -0\n")
    assert seq.values[0, [col(3), col(4), col(5)]].tolist() == [5, 7, 0]
    assert len(msgs) == 1 and "line 3: numbers written with a '+' sign" in msgs[0]


def test_nframes_disagrees():
    seq, msgs = read_recording(DATA / "nframes_mismatch.fap")
    assert len(seq) == 2
    assert msgs == [f"{DATA / 'nframes_mismatch.fap'}, line 1: the header says 5 frames but the "
                    "file holds 2 mask/value line pairs; all 2 are read"]


def test_fps_spelling():
    seq, msgs = read_recording(b"2.1 t 25.0 1\n" + mask_line({3}).encode() + b"\n0 5\n")
    assert seq.fps == 25
    assert len(msgs) == 1 and "frame rate written as '25.0'" in msgs[0]


def test_one_record_form():
    seq, msgs = read_recording(DATA / "one_record.fap")
    assert seq.frame_numbers.tolist() == [0, 1, 2] and seq.fps == 10
    assert seq.values[:, [col(31), col(32), col(51)]].tolist() == [[-18, 9, 4], [-20, 11, 5],
                                                                    [-22, 13, 6]]
    assert len(msgs) == 1 and "line 2: mask and values on one line" in msgs[0]


def test_one_record_form_with_empty_masks():
    zeros = mask_line(set())
    seq, msgs = read_recording(f"2.1 t 25 2\n{zeros} 0\n{zeros} 1\n")
    assert seq.frame_numbers.tolist() == [0, 1] and not seq.mask.any()
    assert any("one line" in m for m in msgs)


def test_69_zero_tokens_with_value_line_is_pair_form():
    zeros69 = mask_line(set(), 69)
    seq, msgs = read_recording(f"2.1 t 25 1\n{zeros69}\n0\n")
    assert len(seq) == 1 and not seq.mask.any()
    assert any("69 mask flags" in m for m in msgs)


def test_mixed_masks():
    seq, msgs = read_recording(DATA / "mixed_masks.fap")
    assert msgs == []
    assert seq.mask[:, [0, col(3), col(4)]].tolist() == [[False, True, False], [True, True, True],
                                                         [False, False, False], [False, True, False]]
    assert seq.values[:, col(3)].tolist() == [100, 110, 0, 130]
    assert seq.viseme[1].tolist() == [1, 2, 63, 0]
    assert encode_fap_text(seq) == (DATA / "mixed_masks.fap").read_bytes()


def test_str_and_file_objects():
    raw = (DATA / "canonical.fap").read_bytes()
    a = decode_fap_text(raw.decode())
    b = read_fap_text(io.BytesIO(raw))
    c = read_fap_text(io.StringIO(raw.decode()))
    assert a == b == c
    out = io.BytesIO()
    write_fap_text(a, out)
    assert out.getvalue() == raw


def test_write_to_path_is_atomic_and_registry_reads_by_content(tmp_path):
    seq = read_fap_text(DATA / "canonical.fap")
    p = tmp_path / "out.fap"
    fapkit.write(seq, p)
    assert p.read_bytes() == (DATA / "canonical.fap").read_bytes()
    assert [x.name for x in tmp_path.iterdir()] == ["out.fap"]
    q = tmp_path / "stream.txt"                 # not the .fap extension: found by content
    q.write_bytes(p.read_bytes())
    assert fapkit.read(q) == seq
    write_fap_text(seq, tmp_path / "direct.fap")
    assert (tmp_path / "direct.fap").read_bytes() == p.read_bytes()


def test_sniff():
    raw = (DATA / "canonical.fap").read_bytes()
    assert sniff(raw)
    assert sniff(raw[:100])                                      # cut inside the mask line
    assert sniff((DATA / "no_header.fap").read_bytes())
    assert sniff((DATA / "lone_number.fap").read_bytes())
    assert sniff((DATA / "comments_blank.fap").read_bytes())
    assert sniff((DATA / "crlf.fap").read_bytes())
    assert not sniff((DATA / "flipper_elf.fap").read_bytes())
    assert not sniff(b"fap fap fap\n")                          # the joke language
    assert not sniff(b"2.1 name 25 1\nhello\n")
    assert not sniff(b"")


# ------------------------------------------------------------------ errors
def _flags(faps=(3,), n=68):
    return mask_line(set(faps), n)


ERRORS = [
    ("elf", (DATA / "flipper_elf.fap").read_bytes(), 1, "ELF executable"),
    ("fba", b"\x00\x00\x01\xba\x00", 1, "binary FBA bitstream"),
    ("nul", b"2.1 x 25 1\n\x00", 2, "NUL byte at byte offset 11"),
    ("empty", b"", None, "the file is empty"),
    ("blank lines only", b"\n\n", 2, "nothing but comments"),
    ("only-comments", b"# a\n\n# b\n", 3, "nothing but comments"),
    ("short-header", b"2.1 x\n", 1, "expected a header 'version name fps nframes'"),
    ("bad-version", b"v2 x 25 1\n", 1, "'v2' is not a version number"),
    ("bap", b"3.1 walk.bap 25 1\n", 1, "BAP \\(body animation\\) file"),
    ("fps-text", b"2.1 x fast 1\n", 1, "frame rate as a number"),
    ("fps-zero", (DATA / "fps_zero.fap").read_bytes(), 1, "frame rate 0 is not positive"),
    ("fps-negative", b"2.1 x -25 1\n", 1, "frame rate -25 is not positive"),
    ("nframes", b"2.1 x 25 many\n", 1, "number of frames as a non-negative integer"),
    ("not-mask", b"2.1 x 25 1\n1 2 3\n", 2, "expected a mask line of 68 flags 0/1, got '1 2 3'"),
    ("bad-flag", (DATA / "bad_flag.fap").read_bytes(), 2, "mask flag 3 is '2'; expected 0 or 1"),
    ("short-mask", f"2.1 x 25 2\n{_flags()}\n0 1\n{_flags()[:-2]}\n1 2\n".encode(), 4,
     "expected a mask line of 68 flags 0/1, got 67 fields"),
    ("flag-69", (DATA / "flags_69_set.fap").read_bytes(), 2, "flag 69 is set"),
    ("no-value-line", (DATA / "missing_value_line.fap").read_bytes(), 4,
     "the mask line has no value line after it"),
    ("count", (DATA / "fap12_bad_count.fap").read_bytes(), 3,
     "the value line has 4 numbers, but its mask \\(line 2\\) asks for 6"),
    ("count-low", f"2.1 x 25 1\n{_flags((3, 4))}\n0 1\n".encode(), 3,
     "has 2 numbers, but its mask \\(line 2\\) asks for 3"),
    ("bad-token", (DATA / "bad_value.fap").read_bytes(), 5, "number 3 on the value line is 'x7'"),
    ("sign", f"2.1 x 25 1\n{_flags()}\n0 5-3\n".encode(), 3, "'5-3'"),
    ("decimal-frame", f"2.1 x 25 1\n{_flags()}\n1.5 3\n".encode(), 3,
     "the frame number on the value line is '1.5'; expected a whole number"),
    ("negative-frame", f"2.1 x 25 1\n{_flags()}\n-1 3\n".encode(), 3, "frame number -1 is negative"),
    ("huge", f"2.1 x 25 1\n{_flags()}\n0 1234567890123456789012\n".encode(), 3, "too large"),
    ("int32", f"2.1 x 25 1\n{_flags()}\n0 3000000000\n".encode(), 3, "32-bit integer range"),
    ("nan", f"2.1 x 25 1\n{_flags()}\n0 nan\n".encode(), 3, "number 2 on the value line is 'nan'"),
    ("record", f"2.1 x 25 2\n{_flags()} 0 5\n{_flags()}\n".encode(), 3,
     "expected one record per line"),
]


@pytest.mark.parametrize("data, line, match", [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_error_paths(data, line, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)
        with pytest.raises(DecodeError, match=match) as info:
            decode_fap_text(data, source="broken.fap")
    assert info.value.source == "broken.fap"
    assert info.value.line == line
    assert str(info.value).startswith("broken.fap")


def test_error_names_the_file_on_read():
    with pytest.raises(DecodeError, match=r"bad_value\.fap, line 5"):
        read_fap_text(DATA / "bad_value.fap")


def test_flipper_zero_app_refused_through_fapkit_read():
    with pytest.raises(DecodeError, match="Flipper Zero"):
        fapkit.read(DATA / "flipper_elf.fap")


def test_headerless_bad_fps_argument():
    with pytest.raises(DecodeError, match="not a positive frame rate"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FormatWarning)
            read_fap_text(DATA / "no_header.fap", fps=0)


def test_encode_errors():
    seq = FapSequence.from_tracks({"open_jaw": [1]}, fps=25, frame_numbers=[-1])
    with pytest.raises(EncodeError, match="frame number -1 is negative"):
        encode_fap_text(seq)
    seq = FapSequence.from_tracks({"open_jaw": [1]}, fps=25)
    seq.fps = 0.0
    with pytest.raises(EncodeError, match="not a positive number"):
        encode_fap_text(seq)
    with pytest.raises(TypeError, match="no options"):
        fapkit.write(FapSequence.from_tracks({"open_jaw": [1]}, fps=25), io.BytesIO(),
                     format="fap", level=3)


# ------------------------------------------------------------------ corpus (real files)
# Expected numbers read off the files by eye / awk (not by fapkit): frames, fps, name, FAPs set,
# and the values of chosen FAPs in chosen frames; "warn" lists the deviations each file has.
CORPUS_EXPECT = {
    "bestdpf_xface-new__Faps_anger.fap": dict(
        n=108, fps=25, name="C:\\Users\\balci\\Work\\FACE\\exml2fap\\files\\TempFile", nfaps=48,
        checks={(0, 4): 10, (0, 5): 10, (1, 4): 8, (107, 4): 10, (107, 3): 0},
        warn=["CRLF", "trailing blanks"]),
    "bestdpf_xface-new__Faps_joy.fap": dict(
        n=108, fps=25, name="C:\\Users\\balci\\Work\\FACE\\exml2fap\\files\\TempFile", nfaps=42,
        checks={(0, 4): 10, (1, 4): 8, (107, 8): 10}, warn=["CRLF", "trailing blanks"]),
    "copperdong_Xface__Faps_test.fap": dict(
        n=43, fps=25, name="C:\\Users\\balci\\Work\\FACE\\exml2fap\\files\\TempFile", nfaps=48,
        checks={(42, 3): 80, (42, 4): -90, (42, 5): -103, (42, 19): -100, (42, 23): 689,
                (42, 48): 1764, (42, 49): -3816, (42, 50): -1684, (42, 63): 0},
        warn=["trailing blanks"]),
    "isir_greta__bin_faps_AU_Interpolation_1131.fap": dict(
        n=1, fps=25, name="AU Interpolation_1131.fap", nfaps=4,
        checks={(0, 19): 626, (0, 20): 626, (0, 21): 133, (0, 22): 133},
        warn=["contains spaces", "69 mask flags", "trailing blanks"]),
    "isir_greta__bin_1-Welcome_1.fap": dict(
        n=1, fps=25, name="1-Welcome_1.fap", nfaps=1, checks={},
        warn=["69 mask flags", "one number each", "trailing blanks"]),
    "philippedax_vreng__data_bap_anger.fap": dict(
        n=23, fps=10, name="anger.fap", nfaps=18,
        checks={(1, 32): -18, (1, 38): 9, (22, 31): -144, (22, 32): -162, (22, 60): 53},
        warn=["trailing blanks"]),
    "philippedax_vreng__data_bap_surp.fap": dict(
        n=15, fps=10, name="surprise.fap", nfaps=18,
        checks={(1, 58): 18, (2, 56): -18, (14, 31): 356, (14, 51): 36, (14, 53): -124,
                (14, 60): -399},
        warn=["trailing blanks"]),
    "SEMAINE_SEMAINE-3.1__java_src_eu_semaine_components_dummy_example2.fap": dict(
        n=50, fps=25, name="", nfaps=66, checks={(1, 3): 125, (1, 4): -20, (1, 5): -168, (2, 3): 156},
        warn=["no final newline", "no header", "trailing blanks"]),
    "SEMAINE_SEMAINE-3.1__c++_src_Greta_Greta_bin_empty.fap": dict(
        n=1, fps=25, name="empty", nfaps=0, checks={},
        warn=["CRLF", "comment lines (2)", "trailing blanks"]),
    "simonbeard_metaface__FestivalNLP_data_th-example.fap": dict(
        n=1322, fps=25, name="ben", nfaps=19,
        checks={(0, 48): -97, (0, 49): 2359, (1107, 31): 77, (1107, 36): 18, (1107, 48): 792,
                (1108, 48): 866, (1108, 50): 0, (1321, 48): -1427, (1321, 49): -1709},
        warn=[]),
}


def corpus_files():
    if not CORPUS.is_dir():
        return []
    return sorted(p.name for p in CORPUS.glob("*.fap"))


@pytest.mark.skipif(not CORPUS.is_dir(), reason="../shared/fap_corpus not present")
def test_corpus_has_no_file_we_did_not_check():
    assert set(corpus_files()) == set(CORPUS_EXPECT)


@pytest.mark.skipif(not CORPUS.is_dir(), reason="../shared/fap_corpus not present")
@pytest.mark.parametrize("name", sorted(CORPUS_EXPECT))
def test_corpus_file(name):
    path = CORPUS / name
    if not path.exists():
        pytest.skip(f"{name} not in the corpus")
    exp = CORPUS_EXPECT[name]
    seq, msgs = read_recording(path)
    assert len(seq) == exp["n"] and seq.fps == exp["fps"] and seq.name == exp["name"]
    assert seq.frame_numbers.tolist() == list(range(exp["n"]))
    assert len(seq.faps_used()) == exp["nfaps"]
    for (row, fap), value in exp["checks"].items():
        assert seq.mask[row, fap - 1], (row, fap)
        assert seq.values[row, fap - 1] == value, (row, fap)
    assert len(msgs) == len(exp["warn"]), msgs
    for m, w in zip(msgs, exp["warn"]):
        assert w in m
    # The registry finds it by content, from the first 4 KiB.
    assert sniff(path.read_bytes()[:4096])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)
        assert fapkit.read(path) == seq
    # Written back canonically and read again: the same content, silently.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)   # names with spaces/empty are rewritten
        data = encode_fap_text(seq)
    back, again = read_recording(data)
    assert again == [] and back == seq


@pytest.mark.skipif(not CORPUS.is_dir(), reason="../shared/fap_corpus not present")
def test_corpus_masks_and_high_level_fields():
    xf, _ = read_recording(CORPUS / "bestdpf_xface-new__Faps_anger.fap")
    assert xf.faps_used() == list(range(3, 21)) + [23, 24, 25, 26] + list(range(31, 43)) \
        + list(range(48, 61)) + [63]
    mf, _ = read_recording(CORPUS / "simonbeard_metaface__FestivalNLP_data_th-example.fap")
    assert mf.mask[:, 0].all() and mf.mask[:, 1].all()
    assert mf.mask[:, col(50)].sum() == 101 and int(np.argmax(mf.mask[:, col(50)])) == 1108
    assert mf.viseme[0].tolist() == [0, 0, 63, 0]
    assert mf.expression[0].tolist() == [1, 0, 0, 0, 1, 0]
    assert mf.viseme[1321].tolist() == [0, 0, 24, 0]
    assert mf.expression[1107].tolist() == [1, 30, 0, 30, 1, 0]
    assert mf.viseme[1108].tolist() == [0, 0, 1, 0] and mf.expression[1108].tolist() == [6, 0, 2, 0, 1, 0]
    se, _ = read_recording(CORPUS / "SEMAINE_SEMAINE-3.1__java_src_eu_semaine_components_dummy_example2.fap")
    assert se.faps_used() == list(range(3, 69))
    last = [3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 16, 17, 18, 41, 42, 43, 44, 45, 46, 47] \
        + list(range(51, 64))
    assert (np.flatnonzero(se.mask[49]) + 1).tolist() == last
    gw, _ = read_recording(CORPUS / "isir_greta__bin_1-Welcome_1.fap")
    assert gw.mask[0].tolist() == [True] + [False] * 67 and gw.viseme[0].tolist() == [0, 0, 0, 0]


def test_byte_order_mark_and_header_without_name():
    data = b"\xef\xbb\xbf2.1 25 1\n" + mask_line({3}).encode() + b"\n0 4\n"
    seq, msgs = read_recording(data)
    assert seq.values[0, col(3)] == 4 and seq.name == "" and seq.fps == 25
    assert len(msgs) == 2
    assert "byte-order mark" in msgs[0] and "line 1: the header has no name field" in msgs[1]
    assert encode_fap_text(seq).startswith(b"2.1 fapkit 25 1\n")


def test_header_only_file_is_an_empty_stream_and_sniffs():
    seq, msgs = read_recording(b"2.1 nothing 10 0\n")
    assert len(seq) == 0 and seq.fps == 10 and msgs == []
    assert sniff(b"2.1 nothing 10 0\n")
    assert not sniff(b"2.1 nothing 10 3\n")


def test_one_record_form_first_frame_number_one():
    zeros = mask_line(set())
    seq, msgs = read_recording(f"2.1 t 25 2\n{zeros} 1\n{mask_line({3})} 2 40\n")
    assert seq.frame_numbers.tolist() == [1, 2] and seq.values[:, col(3)].tolist() == [0, 40]
    assert any("one line" in m for m in msgs)


def test_trailing_blank_on_the_last_line_only():
    seq, msgs = read_recording(f"2.1 t 25 1\n{mask_line({3})}\n0 5 \n")
    assert seq.values[0, col(3)] == 5
    assert len(msgs) == 1 and "line 3: separators other than single spaces (trailing blanks)" in msgs[0]


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_property_damaged_files_give_a_sequence_or_a_decode_error(data):
    raw = bytearray(data.draw(st.sampled_from([
        (DATA / "canonical.fap").read_bytes(), (DATA / "mixed_masks.fap").read_bytes(),
        (DATA / "greta_one_number.fap").read_bytes(), (DATA / "one_record.fap").read_bytes()])))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["set", "delete", "insert"]))
        pos = data.draw(st.integers(0, len(raw) - 1)) if raw else 0
        byte = data.draw(st.sampled_from(list(b"01 -+.\n\r\t#9ae\x00")))
        if op == "set" and raw:
            raw[pos] = byte
        elif op == "delete" and raw:
            del raw[pos]
        else:
            raw.insert(pos, byte)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)
        try:
            seq = decode_fap_text(bytes(raw), source="damaged.fap")
        except DecodeError as exc:
            assert exc.source == "damaged.fap" and str(exc).startswith("damaged.fap")
            return
    assert isinstance(seq, FapSequence)
    assert seq.values.dtype == np.int32 and seq.mask.shape == (len(seq), 68)


def test_whitespace_warning_names_the_earliest_line_of_any_kind_of_line():
    flags = mask_line({3})
    data = f"2.1 t 25 2\n{flags}\n0  5\n{flags} \n1 6\n"      # value line 3 before mask line 4
    seq, msgs = read_recording(data)
    assert seq.values[:, col(3)].tolist() == [5, 6]
    assert msgs == ["t.fap, line 3: separators other than single spaces (runs of spaces); the "
                    "canonical form separates fields by one space and has no trailing blanks"]


# ------------------------------------------------------------------ streaming writer
from fapkit.io.fap_text import FapTextWriter  # noqa: E402


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequences(contiguous=False), st.data())
def test_property_streaming_writer_is_byte_identical_to_encode(seq, data):
    """Frames one by one and blocks of frames, in any mix, give encode_fap_text's bytes."""
    buf = io.BytesIO()
    w = FapTextWriter(buf, seq.fps, seq.name, buffer_frames=data.draw(st.integers(1, 5)),
                      spool_bytes=data.draw(st.sampled_from([0, 1 << 20])))
    i = 0
    while i < len(seq):
        k = data.draw(st.integers(1, 4))
        if data.draw(st.booleans()):
            for j in range(i, min(i + k, len(seq))):
                w.write_frame(seq.frame(j))
        else:
            w.write(seq[i:i + k])
        i += k
    w.close()
    assert buf.getvalue() == encode_fap_text(seq)
    assert w.frames_written == len(seq)


def test_streaming_writer_to_a_path_is_atomic(tmp_path):
    rng = np.random.default_rng(4)
    n = 300
    seq = FapSequence(30, np.arange(n), rng.random((n, 68)) < 0.3,
                      rng.integers(-900, 900, (n, 68)), rng.integers(0, 15, (n, 4)),
                      rng.integers(0, 6, (n, 6)), name="stream")
    out = tmp_path / "s.fap"
    with FapTextWriter(out, 30, "stream", buffer_frames=7) as w:
        for j in range(len(seq)):
            w.write_frame(seq.frame(j))
        assert not out.exists()               # nothing appears before close
        assert [p.name for p in tmp_path.iterdir()] == []
    assert out.read_bytes() == encode_fap_text(seq)
    assert read_fap_text(out) == seq
    # an exception inside the block leaves the old file untouched and no temporary file
    with pytest.raises(RuntimeError):
        with FapTextWriter(out, 30, "other") as w:
            w.write(seq[:5])
            raise RuntimeError("stop")
    assert out.read_bytes() == encode_fap_text(seq)
    assert [p.name for p in tmp_path.iterdir()] == ["s.fap"]


def test_streaming_writer_empty_and_text_file_object():
    buf = io.StringIO()
    with FapTextWriter(buf, 29.97, "none"):
        pass
    assert buf.getvalue() == "2.1 none 29.97 0\n"
    assert encode_fap_text(FapSequence(29.97, np.zeros(0, int), np.zeros((0, 68), bool),
                                       np.zeros((0, 68), int), name="none")) == b"2.1 none 29.97 0\n"


def test_streaming_writer_errors(tmp_path):
    with pytest.raises(EncodeError, match="frame rate 0 is not a positive number"):
        FapTextWriter(io.BytesIO(), 0)
    w = FapTextWriter(io.BytesIO(), 25, "x")
    seq = FapSequence(25, [-1], np.zeros((1, 68), bool), np.zeros((1, 68), int))
    with pytest.raises(EncodeError, match="frame number -1 is negative"):
        w.write(seq)
    w.close()
    with pytest.raises(EncodeError, match="write after close"):
        w.write(seq)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        FapTextWriter(tmp_path / "nope" / "a.fap", 25)
    with pytest.warns(FormatWarning, match="written as 'a_b'"):
        w = FapTextWriter(io.BytesIO(), 25, "a b")
    assert w.name == "a_b"
