"""What a hostile FBA stream can cost: trailing data is counted, not loaded (issue 12 item 2);
decoding memory is the output arrays, and ``max_frames`` bounds them (item 3)."""
import io
import tracemalloc
import warnings

import numpy as np
import pytest

import fapkit
from fapkit import FapSequence
from fapkit.errors import ArgumentError, DecodeError, FormatWarning
from fapkit.io import fba
from fapkit.io.fba._decode import _Collector, _decode_file


def empty_mask_stream(planes: int) -> bytes:
    """An I-plane with an empty mask, then ``planes`` + 1 P-planes of 4 bits each (0 01 0: no
    skip, nothing coded), then the end code: one frame per half byte, ``planes + 2`` frames."""
    seq = FapSequence(25, np.arange(10), np.zeros((10, 68), bool), np.zeros((10, 68)))
    data = fba.encode_fba(seq, fap_quant=1)
    i = data.index(b"\x22\x22")          # two such P-planes a byte
    j = data.index(b"\x7f\x00\x00\x01\xb1")   # stuffing, end code
    assert set(data[i:j]) == {0x22} and planes % 2 == 0
    return data[:i] + b"\x22" * (planes // 2) + data[j:]


def small_stream() -> bytes:
    rng = np.random.default_rng(3)
    mask = np.zeros((20, 68), bool)
    mask[:, 2:12] = True
    return fba.encode_fba(FapSequence(25, np.arange(20), mask, rng.integers(-99, 99, (20, 68))),
                          fap_quant=1)


class CountingReader(io.RawIOBase):
    """A binary file that counts the bytes it hands out (optionally not seekable)."""

    def __init__(self, data: bytes, seekable: bool):
        self._f, self._seekable, self.read_bytes = io.BytesIO(data), seekable, 0

    def readable(self):
        return True

    def seekable(self):
        return self._seekable

    def tell(self):
        return self._f.tell()

    def seek(self, pos, whence=0):
        if not self._seekable:
            raise io.UnsupportedOperation("seek")
        return self._f.seek(pos, whence)

    def readinto(self, b):
        data = self._f.read(len(b))
        b[:len(data)] = data
        self.read_bytes += len(data)
        return len(data)


# --------------------------------------------------------------------------- trailing data
TRAILING = 20_000_000


def test_trailing_data_is_counted_not_read_when_the_file_seeks():
    good = small_stream()
    f = CountingReader(good + bytes(TRAILING), seekable=True)
    with pytest.warns(FormatWarning, match=f"{TRAILING} byte\\(s\\) after the end code ignored"):
        seq, dec = _decode_file(f, "x.fba")
    assert seq == fba.decode_fba(good)
    assert dec.info["trailing_bytes"] == TRAILING
    # Before: every trailing byte was read into the window (quadratic time).
    assert f.read_bytes < 1_000_000


def test_trailing_data_of_a_pipe_is_dropped_chunk_by_chunk():
    good = small_stream()
    f = CountingReader(good + bytes(TRAILING), seekable=False)
    with pytest.warns(FormatWarning, match=f"{TRAILING} byte\\(s\\) after the end code ignored"):
        seq, dec = _decode_file(f, "x.fba")
    assert seq == fba.decode_fba(good)
    # Before: the window kept all of it (and was re-copied per 64 KiB chunk).
    assert len(dec._src.raw) < 1_000_000


@pytest.mark.parametrize("extra", [b"", b"\x00", b"abc" * 100])
def test_trailing_count_includes_what_the_window_already_holds(extra):
    good = small_stream()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, dec = _decode_file(io.BytesIO(good + extra), "x.fba")
    assert dec.info["trailing_bytes"] == len(extra)
    assert len(caught) == (1 if extra else 0)


# --------------------------------------------------------------------------- memory, max_frames
def test_empty_planes_cost_their_output_arrays_not_python_objects():
    planes = 60_000
    data = empty_mask_stream(planes)
    assert len(data) < 31_000
    tracemalloc.start()
    try:
        seq = fba.decode_fba(data)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(seq) == planes + 2
    out = sum(a.nbytes for a in (seq.frame_numbers, seq.mask, seq.values, seq.viseme,
                                 seq.expression))
    block = _Collector.BLOCK * out // len(seq)
    # Before: about 2 KB of Python objects per frame while collecting (then stacked and
    # copied by the constructor): 60,000 frames peaked at well over 100 MB.
    assert peak < out + 2 * block + 4_000_000, (peak, out)


def test_decoded_arrays_are_what_the_constructor_makes():
    seq = fba.decode_fba(small_stream())
    ref = FapSequence(seq.fps, seq.frame_numbers, seq.mask, seq.values, seq.viseme,
                      seq.expression, seq.name)
    assert seq == ref
    for name in ("frame_numbers", "mask", "values", "viseme", "expression"):
        assert getattr(seq, name).dtype == getattr(ref, name).dtype
        assert getattr(seq, name).shape == getattr(ref, name).shape


def test_max_frames_refuses_a_longer_stream_and_keeps_what_it_read():
    data = empty_mask_stream(200)
    with pytest.raises(DecodeError, match="more than 50 frames") as e:
        fba.decode_fba(data, max_frames=50)
    assert len(e.value.partial) == 50 and e.value.plane == 50
    assert len(fba.decode_fba(data, max_frames=202)) == 202
    assert len(fba.decode_fba(data, max_frames=None)) == 202


def test_max_frames_reaches_the_reader_through_the_registry(tmp_path):
    path = tmp_path / "x.fba"
    path.write_bytes(empty_mask_stream(100))
    with pytest.raises(DecodeError, match="x.fba.*more than 10 frames"):
        fapkit.read(path, max_frames=10)
    with pytest.raises(DecodeError, match="more than 10 frames"):
        fba.stream_info(path, max_frames=10)
    assert len(fapkit.read(path, max_frames=None)) == 102


@pytest.mark.parametrize("bad", [-1, 1.5, True, "9"])
def test_max_frames_must_be_a_count(bad):
    with pytest.raises((ArgumentError, TypeError)):
        fba.decode_fba(small_stream(), max_frames=bad)


def test_a_long_skip_run_counts_every_piece():
    seq = FapSequence.from_tracks({"open_jaw": [1, 2, 3]}, 25, frame_numbers=[0, 1, 5_000_000])
    data = fba.encode_fba(seq, fap_quant=1)
    assert np.array_equal(fba.decode_fba(data).frame_numbers, [0, 1, 5_000_000])


@pytest.mark.parametrize("first, block", [(1, 3), (4, 16), (256, 1 << 15)])
def test_collected_blocks_give_the_streaming_decoders_frames(monkeypatch, first, block):
    monkeypatch.setattr(_Collector, "FIRST_BLOCK", first)
    monkeypatch.setattr(_Collector, "BLOCK", block)
    rng = np.random.default_rng(5)
    n = 700
    mask = np.zeros((n, 68), bool)
    mask[:, 2:30] = rng.random(28) < 0.6
    mask[:, :2] = True
    mask[300:, 2:30] = rng.random(28) < 0.6    # a second mask: a period boundary inside a block
    vis = np.stack([rng.integers(0, 15, n), rng.integers(0, 15, n), rng.integers(0, 64, n),
                    rng.integers(0, 2, n)], 1)
    exp = np.stack([rng.integers(0, 7, n), rng.integers(0, 64, n), rng.integers(0, 7, n),
                    rng.integers(0, 64, n), rng.integers(0, 2, n), rng.integers(0, 2, n)], 1)
    seq = FapSequence(30, np.cumsum(rng.integers(1, 4, n)), mask,
                      np.cumsum(rng.integers(-20, 21, (n, 68)), 0), vis, exp)
    data = fba.encode_fba(seq, fap_quant=2, i_interval=40)
    dec = fba.FbaDecoder(io.BytesIO(data))
    streamed = FapSequence.from_frames(list(dec), dec.fps, name="")
    assert fba.decode_fba(data) == streamed
    with pytest.raises(DecodeError) as e:
        fba.decode_fba(data, max_frames=333)
    assert e.value.partial == streamed[:333]
