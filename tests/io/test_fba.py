"""The binary FBA bitstream (fapkit/io/fba/): fixtures, round trips, errors, fuzz."""
import io
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fapkit
from fapkit import FapSequence, spec
from fapkit.errors import (DecodeError, EncodeError, FapkitError, FapRangeError, FormatWarning,
                           RangeWarning, TruncatedStreamError)
from fapkit.io import fba
from fapkit.stream import FapFrame

QP = spec.quant_steps()


def bits_to_bytes(bits: str) -> bytes:
    bits = bits.replace(" ", "").replace("\n", "")
    bits += "0" * (-len(bits) % 8)
    return int(bits, 2).to_bytes(len(bits) // 8, "big") if bits else b""


# --------------------------------------------------------------------------- fixtures
# One I-plane carrying open_jaw = 8 MNS and lower_t_midlip = -2 MNS at fap_quant 1, then a
# P-plane two frames later with open_jaw = 12, lower_t_midlip = -2. Every bit by hand:
OBJECT = "00000000 00000000 00000001 10111010"        # fba_object_start_code 0x000001BA
STUFF_ALIGNED = "01111111"                            # next_start_code() when byte-aligned
PLANE_SC = "00000000 00000000 00000001 10111011"      # fba_object_plane start code 0x1BB
I_HEADER = (
    "1"            # is_intra
    " 01"          # fba_object_mask: FAPs only
    " 1"           # is_frame_rate
    " 00011001"    # frame_rate = 25
    " 0000"        # seconds = 0 (sixteenths)
    " 0"           # frequency_offset = 0
    " 0"           # is_time_code = 0
    " 0"           # skip_frames = 0 -> frame 0
)
I_DATA = (
    "00001"                                  # fap_quant = 1
    " 1 00"                                  # group 1: marker, mask type 0 (no viseme/expr)
    " 1 01 1100000000000000"                 # group 2: marker, type 1, FAPs 3,4 of 3..18 on
    + " 1 00" * 8 +                          # groups 3..10: marker, type 0
    " 0"                                     # suggested_gender
    " 0"                                     # coding_type = predictive
    " 0 0 0 0"                               # no new I/P max/min bounds
)
# The low-level segment: open_jaw q = 8/4 = 2 in the default I alphabet -1080..1080
# (index 1082 of 2161); lower_t_midlip q = -2/2 = -1 in -600..600 (index 599 of 1201).
#   symbol 1082: r = 65536, C[s] = 1079, C[s+1] = 1078 -> [32692, 32721]:
#     0, then eight times low >= HALF: 11111111, then one middle step (pending 1)
#   symbol 599: r = 30720 -> [35852, 35877]: 1 + the pending 0, then 000 11 0000
#   flush: pending 1 -> 0 then 1
I_SEGMENT = "0 11111111 10 000 11 0000 01"
# P-plane, frame 3: open_jaw d = 12 - 8 = 4 -> q 1 (index 361 of -360..360, 721 symbols),
# lower_t_midlip d = 0 -> q 0 (index 180 of -180..180, 361 symbols).
P_HEADER = (
    "0"            # is_intra = 0
    " 01"          # FAPs
    " 1 0010"      # skip_frames = 1, one 4-bit piece: skip 2 -> frame 0 + 1 + 2 = 3
)
#   symbol 361: [32631, 32721]: 0 then 1111111; symbol 180: 10100100, then a middle step
#   (pending 1); flush: pending 2 -> 0 then 11
P_SEGMENT = "0 1111111 10100100 011"
END = "00000000 00000000 00000001 10110001"   # end code 0x000001B1


def end_stuffing(nbits: int) -> str:
    k = 8 - nbits % 8
    return "0" + "1" * (k - 1)


def fixture_bits(with_p=True) -> str:
    body = OBJECT + STUFF_ALIGNED + PLANE_SC + I_HEADER + I_DATA + I_SEGMENT
    if with_p:
        body += P_HEADER + P_SEGMENT
    n = len(body.replace(" ", ""))
    return body + end_stuffing(n) + END


def fixture_seq(with_p=True):
    tracks = {"open_jaw": [8, 12], "lower_t_midlip": [-2, -2]}
    if not with_p:
        tracks = {k: v[:1] for k, v in tracks.items()}
    return FapSequence.from_tracks(tracks, 25, frame_numbers=[0, 3][: 2 if with_p else 1])


@pytest.mark.parametrize("with_p", [False, True])
def test_hand_built_fixture_decodes(with_p):
    seq = fba.decode_fba(bits_to_bytes(fixture_bits(with_p)))
    assert seq == fixture_seq(with_p)
    assert seq.fps == 25.0


@pytest.mark.parametrize("with_p", [False, True])
def test_encoder_writes_the_fixture_bit_for_bit(with_p):
    assert fba.encode_fba(fixture_seq(with_p), fap_quant=1) == bits_to_bytes(fixture_bits(with_p))


def test_fixture_stream_info():
    info = fba.stream_info(io.BytesIO(bits_to_bytes(fixture_bits())))
    assert info["i_planes"] == 1 and info["p_planes"] == 1 and info["frames"] == 2
    assert info["fap_quant"] == 1 and info["mask_types"] == [0, 1]
    assert info["bits"] == len(fixture_bits().replace(" ", ""))
    assert info["duration"] == pytest.approx(4 / 25)
    assert info["bit_rate"] == pytest.approx(info["bits"] / (4 / 25), abs=0.1)
    assert info["suggested_gender"] == 0 and info["time_code"] is None


# --------------------------------------------------------------------------- round trips
def random_sequence(rng, n, fq, hl=True, gaps=True, mask_changes=True, full_range=True):
    """Random masks, values spread over what fap_quant can carry, optional gaps."""
    qstep = np.maximum(QP * max(fq, 1), 1)
    limit = spec.MAX_BOUND_STEPS // fq if fq else spec.MAX_BOUND_STEPS
    top = (limit * qstep) if fq else np.full(68, spec.MAX_BOUND_STEPS)
    frames = np.cumsum(rng.integers(1, 4 if gaps else 2, n)) - 1 + (rng.integers(0, 40) if gaps else 0)
    base = rng.random(68) < 0.6
    base[:2] = hl and rng.random() < 0.8
    masks = np.repeat(base[None], n, 0)
    if mask_changes:
        for t in np.flatnonzero(rng.random(n) < 0.05):
            masks[t:] = rng.random(68) < 0.5
    vals = np.zeros((n, 68), np.int64)
    walk = np.cumsum(rng.normal(0, 1, (n, 68)) * top * 0.05, axis=0)
    vals[:] = np.clip(walk, -top, top).astype(np.int64)
    if full_range:   # some frames at the extremes, including jumps P bounds cannot carry
        for t in rng.integers(0, n, 4):
            vals[t] = top * rng.choice([-1, 1], 68)
    vis = np.stack([rng.integers(0, 15, n), rng.integers(0, 15, n), rng.integers(0, 64, n),
                    rng.integers(0, 2, n)], 1)
    exp = np.stack([rng.integers(0, 7, n), rng.integers(0, 64, n), rng.integers(0, 7, n),
                    rng.integers(0, 64, n), rng.integers(0, 2, n), rng.integers(0, 2, n)], 1)
    return FapSequence(25, frames, masks, vals, vis, exp)


@pytest.mark.parametrize("fq", range(32))
def test_round_trip_equals_reconstruction(fq):
    rng = np.random.default_rng(fq)
    seq = random_sequence(rng, 60, fq, hl=fq % 3 != 1, gaps=fq % 2 == 0)
    kw = dict(fap_quant=fq, i_interval=[None, 7, 1][fq % 3])
    data = fba.encode_fba(seq, **kw)
    dec = fba.decode_fba(data)
    rec = fba.reconstruct(seq, **kw)
    assert dec == rec
    assert np.array_equal(dec.frame_numbers, seq.frame_numbers)
    assert np.array_equal(dec.mask, seq.mask)
    # the reconstruction error is bounded by half a quantiser step (nothing clipped)
    qstep = np.maximum(QP * fq, 1)
    err = np.abs(dec.values - seq.values)
    assert (err <= qstep // 2).all()
    if fq == 0:
        assert dec == seq


def test_reconstruction_by_formula():
    # Independent of the encoder: one I-plane, then P-planes predicting from the previous
    # reconstruction, rounding half away from zero (profile "Quantisation and alphabets").
    rng = np.random.default_rng(5)
    n, fq = 40, 3
    vals = rng.integers(-300, 300, (n, 68))
    seq = FapSequence.from_arrays(vals, 25)
    qstep = QP * fq

    def q(x):
        return np.sign(x) * np.floor(np.abs(x) / qstep + 0.5).astype(np.int64)

    expect = np.zeros((n, 68), np.int64)
    expect[0] = q(vals[0]) * qstep
    for t in range(1, n):
        expect[t] = expect[t - 1] + q(vals[t] - expect[t - 1]) * qstep
    expect[:, :2] = 0
    dec = fba.decode_fba(fba.encode_fba(seq, fap_quant=fq))
    assert np.array_equal(dec.values, expect)


def test_high_level_reconstruction_by_formula():
    # fap_quant 2: blend 63 quantises to 32 -> 64, clamped to 63; P-planes predict from the
    # clamped value. Selects are sent exactly.
    vis = np.array([[3, 4, 63, 1], [3, 5, 63, 0], [14, 0, 0, 1], [0, 14, 1, 0]])
    exp = np.array([[1, 63, 2, 10, 1, 0], [6, 33, 0, 0, 0, 1], [6, 32, 0, 63, 1, 1], [0, 0, 0, 0, 0, 0]])
    mask = np.zeros((4, 68), bool)
    mask[:, :2] = True
    seq = FapSequence(25, np.arange(4), mask, np.zeros((4, 68)), vis, exp)
    dec = fba.decode_fba(fba.encode_fba(seq, fap_quant=2))
    # blend: 63 -> q 32 -> 64 -> 63; 63 - 63 = 0; 0 - 63 -> q(-31.5) = -32 -> -1 -> 0;
    # 1 - 0 -> q(0.5) = 1 -> 2 (round half away from zero)
    assert dec.viseme.tolist() == [[3, 4, 63, 1], [3, 5, 63, 0], [14, 0, 0, 1], [0, 14, 2, 0]]
    # intensities: I 63 -> q 32 -> 63 (clamped); P 33 - 63 = -30 -> -15 -> 33;
    # 32 - 33 = -1 -> q(-0.5) = -1 -> 31; 0 - 31 -> q(-15.5) = -16 -> -1 -> clamped 0
    assert dec.expression[:, 1].tolist() == [63, 33, 31, 0]
    assert dec.expression[:, 3].tolist() == [10, 0, 63, 0]
    assert dec.expression[:, [0, 2, 4, 5]].tolist() == exp[:, [0, 2, 4, 5]].tolist()


def test_all_faps_at_table_min_zero_max():
    # Driven by the table: each low-level FAP at its default I min, 0 and max (FAPU), and at
    # the largest value any bound carries (1860 steps), at fap_quant 1.
    lo = spec.bound_column("i_min") * QP
    hi = spec.bound_column("i_max") * QP
    big = spec.MAX_BOUND_STEPS * QP
    vals = np.stack([lo, np.zeros(68, np.int64), hi, -big, big, np.zeros(68, np.int64)])
    seq = FapSequence.from_arrays(vals, 25)
    dec = fba.decode_fba(fba.encode_fba(seq, fap_quant=1))
    assert dec == seq


def test_lossless_mode_is_exact_within_1860():
    rng = np.random.default_rng(2)
    vals = rng.integers(-1860, 1861, (50, 68))
    seq = FapSequence.from_arrays(vals, 30)
    assert fba.decode_fba(fba.encode_fba(seq, fap_quant=0)) == seq


def test_lossless_mode_refuses_values_beyond_1860():
    seq = FapSequence.from_tracks({"open_jaw": [0, 100, 1861]}, 25)
    with pytest.raises(FapRangeError, match=r"FAP 3 \(open_jaw\) at frame 2: value 1861 MNS"):
        fba.encode_fba(seq, fap_quant=0)


def test_value_no_bound_can_carry_is_an_error_not_clipped():
    too_big = spec.MAX_BOUND_STEPS * 170 + 170
    seq = FapSequence.from_tracks({"head_yaw": [0, too_big]}, 25)
    with pytest.raises(FapRangeError, match=r"FAP 49 \(head_yaw\) at frame 1: value 316370 AU.*at most \+-316284 AU.*1860 steps of 170"):
        fba.encode_fba(seq, fap_quant=1)


def test_mask_change_forces_i_plane_and_residual_overflow_too():
    mask = np.zeros((6, 68), bool)
    mask[:, 2] = True
    mask[3:, 3] = True      # mask changes at row 3
    vals = np.zeros((6, 68))
    vals[5, 2] = 1800 * 4   # a jump of 1800 steps: beyond the P default (360), within 1860
    vals[4, 2] = 0
    seq = FapSequence(25, np.arange(6), mask, vals)
    info = fba.stream_info(io.BytesIO(fba.encode_fba(seq, fap_quant=1)))
    assert info["i_planes"] == 2 and info["p_planes"] == 4   # the jump is sent with new P bounds
    vals[4, 2] = -1500 * 4        # then a jump of 3000 steps: no P bound carries it
    vals[5, 2] = 1500 * 4
    seq = FapSequence(25, np.arange(6), mask, vals)
    data = fba.encode_fba(seq, fap_quant=1)
    info = fba.stream_info(io.BytesIO(data))
    assert info["i_planes"] == 3
    assert fba.decode_fba(data) == fba.reconstruct(seq, fap_quant=1)


def test_i_interval_counts_coded_planes():
    seq = FapSequence.from_tracks({"open_jaw": np.arange(10) * 8}, 25, frame_numbers=np.arange(10) * 3)
    info = fba.stream_info(io.BytesIO(fba.encode_fba(seq, i_interval=4)))
    assert (info["i_planes"], info["p_planes"]) == (3, 7)


def test_gaps_are_skip_frames():
    fn = np.array([5, 6, 30, 31, 400])
    seq = FapSequence.from_tracks({"open_jaw": [0, 4, 8, 8, 4]}, 25, frame_numbers=fn)
    skip = fba.encode_fba(seq)
    dec = fba.decode_fba(skip)
    assert np.array_equal(dec.frame_numbers, fn)
    hold = fba.encode_fba(seq, gaps="hold")
    dec_hold = fba.decode_fba(hold)
    assert np.array_equal(dec_hold.frame_numbers, np.arange(5, 401))
    assert len(skip) < len(hold)


def test_tight_bounds_beat_the_baseline():
    rng = np.random.default_rng(3)
    n = 250
    t = np.arange(n)
    vals = 200 * np.sin(t[:, None] / 9 + np.arange(68)) + rng.normal(0, 5, (n, 68))
    seq = FapSequence.from_arrays(vals, 25)
    tight = fba.encode_fba(seq, fap_quant=4)
    base = fba.encode_fba(seq, fap_quant=4, bounds="max")
    assert len(tight) < 0.7 * len(base)
    assert fba.decode_fba(tight) == fba.decode_fba(base)   # same reconstruction


def test_bitrate_picks_the_quantiser():
    rng = np.random.default_rng(4)
    vals = np.cumsum(rng.normal(0, 20, (250, 68)), axis=0)
    seq = FapSequence.from_arrays(vals, 25)
    rates = {fq: len(fba.encode_fba(seq, fap_quant=fq)) * 8 / seq.duration for fq in (1, 4, 31)}
    target = rates[4] + 1
    data = fba.encode_fba(seq, bitrate=target)
    info = fba.stream_info(io.BytesIO(data))
    assert info["bit_rate"] <= target
    fq = info["fap_quant"]
    assert fq <= 4
    if fq > 1:   # the next finer quantiser would overshoot
        assert len(fba.encode_fba(seq, fap_quant=fq - 1)) * 8 / seq.duration > target
    with pytest.warns(RangeWarning, match="not reachable"):
        data = fba.encode_fba(seq, bitrate=10)
    assert fba.stream_info(io.BytesIO(data))["fap_quant"] == 31
    with pytest.raises(EncodeError, match="not both"):
        fba.encode_fba(seq, bitrate=1000, fap_quant=2)


@pytest.mark.parametrize("rate,fields", [(25, (25, 0, 0)), (12.5, (12, 8, 0)), (30, (30, 0, 0)),
                                         (29.97, (30, 0, 1)), (23.976, (24, 0, 1)),
                                         (30000 / 1001, (30, 0, 1))])
def test_frame_rate_fields(rate, fields):
    assert fba.rate_fields(rate) == fields
    seq = FapSequence.from_tracks({"open_jaw": [0, 4]}, rate)
    dec = fba.decode_fba(fba.encode_fba(seq))
    assert dec.fps == pytest.approx(rate, rel=1e-4)
    assert dec == fba.reconstruct(seq)


@pytest.mark.parametrize("rate", [33.3333, 0, -5, 300, 1e308, 1e-308, 5e-324, 2147483648])
def test_bad_frame_rate_is_encode_error(rate):
    with pytest.raises(EncodeError, match="frame rate"):
        fba.rate_fields(rate)


def test_bitstream_rate_range_is_declared():
    # issue 12 item 5: what the rate fields carry is one entry of the frame-rate table.
    from fapkit.rates import FRAME_RATES
    carried = FRAME_RATES["bitstream"]
    assert carried.low == pytest.approx(fba.rate_value(0, 1, 1))
    assert carried.high == pytest.approx(fba.rate_value(255, 15, 0))
    assert 1e308 not in carried and 25 in carried


def test_time_code_round_trip():
    seq = FapSequence.from_tracks({"open_jaw": np.arange(10)}, 25, frame_numbers=np.arange(10) * 1000)
    data = fba.encode_fba(seq, time_code=True, i_interval=2)
    info = fba.stream_info(io.BytesIO(data))
    assert info["time_code"] == "00:00:00"
    dec = fba.FbaDecoder(io.BytesIO(data))
    list(dec)
    # I-planes at frames 0, 2000, 4000, ...: 0 s, 80 s, 160 s
    assert dec.info["time_codes"][:3] == [(0, 0, 0), (0, 1, 20), (0, 2, 40)]
    assert fba.decode_fba(data) == fba.reconstruct(seq, time_code=True, i_interval=2)


def test_encoder_input_errors():
    seq = FapSequence.from_tracks({"open_jaw": [0, 1]}, 25, frame_numbers=[3, 3])
    with pytest.raises(EncodeError, match="frame numbers must increase: frame 3 follows 3"):
        fba.encode_fba(seq)
    with pytest.raises(EncodeError, match="fap_quant must be an integer 0..31"):
        fba.encode_fba(fixture_seq(), fap_quant=32)
    with pytest.raises(EncodeError, match="i_interval"):
        fba.encode_fba(fixture_seq(), i_interval=0)
    vis = np.array([[15, 0, 0, 0]])
    seq = FapSequence.from_tracks({}, 25, viseme=vis)
    with pytest.raises(FapRangeError, match="viseme_select1 at frame 0: value 15 outside 0..14"):
        fba.encode_fba(seq)
    seq = FapSequence.from_tracks({"open_jaw": [0]}, 25, frame_numbers=[-1])
    with pytest.raises(EncodeError, match=">= 0"):
        fba.encode_fba(seq)


def test_empty_sequence():
    data = fba.encode_fba(FapSequence.empty(25))
    assert data == bits_to_bytes(OBJECT + STUFF_ALIGNED + END)
    with pytest.warns(FormatWarning, match="no frame rate"):
        seq = fba.decode_fba(data)
    assert len(seq) == 0


# --------------------------------------------------------------------------- streaming
class Trickle(io.RawIOBase):
    """A non-seekable reader that hands out at most 7 bytes per read."""

    def __init__(self, data):
        self.data, self.pos = data, 0

    def readable(self):
        return True

    def read(self, n=-1):
        k = 7 if n < 0 else min(n, 7)
        out = self.data[self.pos:self.pos + k]
        self.pos += len(out)
        return out


def test_streaming_encoder_and_decoder():
    rng = np.random.default_rng(11)
    seq = random_sequence(rng, 120, 2)
    buf = io.BytesIO()
    with fba.FbaEncoder(buf, seq.fps, fap_quant=2, buffer_frames=50) as enc:
        for a in range(0, len(seq), 7):
            enc.write(seq[a:a + 7])
    data = buf.getvalue()
    dec = fba.FbaDecoder(Trickle(data))
    frames = list(dec)
    got = FapSequence.from_frames(frames, dec.fps)
    assert np.array_equal(got.frame_numbers, seq.frame_numbers)
    assert (np.abs(got.values - seq.values) <= np.maximum(QP * 2, 1) // 2).all()
    assert got == fba.decode_fba(data)
    assert isinstance(frames[0], FapFrame)



@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 32 - 1), st.integers(1, 40), st.lists(st.integers(1, 30), min_size=1))
def test_streaming_blocks_do_not_depend_on_the_chunks(seed, block, sizes):
    # Every buffer_frames frames start an I-plane however the frames arrive: the bytes equal
    # those of the whole sequence cut into blocks.
    seq = random_sequence(np.random.default_rng(seed), 60, 3, mask_changes=False, full_range=False)
    whole = io.BytesIO()
    with fba.FbaEncoder(whole, seq.fps, fap_quant=3, buffer_frames=block) as enc:
        for a in range(0, len(seq), block):
            enc.write_sequence(seq[a:a + block])
    chunked = io.BytesIO()
    with fba.FbaEncoder(chunked, seq.fps, fap_quant=3, buffer_frames=block) as enc:
        a, k = 0, 0
        while a < len(seq):
            n = sizes[k % len(sizes)]
            enc.write(seq[a:a + n])
            a, k = a + n, k + 1
    assert chunked.getvalue() == whole.getvalue()


def test_streaming_encoder_writes_a_path_atomically(tmp_path):
    seq = fixture_seq()
    out = tmp_path / "s.fba"
    out.write_bytes(b"old")
    with fba.FbaEncoder(out, 25, "ignored") as enc:
        enc.write(seq[:1])
        assert out.read_bytes() == b"old"            # nothing at the path before close
        enc.write(seq[1:])
    assert out.read_bytes() == fba.encode_fba(seq)
    with pytest.raises(RuntimeError):
        with fba.FbaEncoder(out, 25) as enc:
            enc.write(seq)
            raise RuntimeError("producer failed")
    enc2 = fba.FbaEncoder(out, 25)
    enc2.write(seq)
    enc2.abort()
    assert out.read_bytes() == fba.encode_fba(seq)   # left as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.fba"]   # no temporary files
    with pytest.raises(EncodeError, match="write after close"):
        enc2.write(seq)


def test_streaming_encoder_refuses_bad_options_before_any_file(tmp_path):
    out = tmp_path / "x.fba"
    for kw in (dict(fap_quant=40), dict(rdo=-1), dict(bounds="loose")):
        with pytest.raises(EncodeError):
            fba.FbaEncoder(out, 25, **kw)
    with pytest.raises(EncodeError, match="frame rate"):
        fba.FbaEncoder(out, 0.3)
    assert not any(tmp_path.iterdir())


def test_registry_open_writer_is_the_encoder(tmp_path):
    from fapkit.io import registry
    seq = fixture_seq()
    out = tmp_path / "r.fba"
    with registry.open_writer(out, 25, "name", fap_quant=2) as w:
        assert isinstance(w, fba.FbaEncoder)
        w.write(seq)
    assert out.read_bytes() == fba.encode_fba(seq, fap_quant=2)
    with pytest.raises(EncodeError, match=r"r2\.fba: fap_quant must be an integer"):
        registry.open_writer(tmp_path / "r2.fba", 25, fap_quant=99)

def test_streaming_decoder_memory_is_bounded(monkeypatch):
    # A smaller window and chunk than the defaults (256 KiB, 64 KiB) keep the test quick.
    monkeypatch.setattr(fba._BitSource, "KEEP", 1 << 13)
    n = 1500
    rng = np.random.default_rng(0)
    seq = FapSequence.from_arrays(rng.integers(-500, 500, (n, 68)), 25)
    data = fba.encode_fba(seq, fap_quant=1)
    assert len(data) > 100_000
    src = io.BytesIO(data)
    dec = fba.FbaDecoder(src)
    dec._src.chunk = 1 << 12
    biggest = 0
    count = 0
    for _ in dec:
        biggest = max(biggest, len(dec._src.raw))
        count += 1
    assert count == n
    assert biggest < (1 << 13) + 3 * (1 << 12)   # the loaded window, not the whole stream
    assert FapSequence.from_frames(iter_frames(data), 25) == fba.decode_fba(data)


def iter_frames(data):
    return fba.iter_fba_frames(io.BytesIO(data))


# --------------------------------------------------------------------------- registry
def test_registry_read_write(tmp_path):
    rng = np.random.default_rng(8)
    seq = random_sequence(rng, 40, 3)
    path = tmp_path / "x.fba"
    fapkit.write(seq, path, fap_quant=3, i_interval=10)
    back = fapkit.read(path)
    assert back == fba.reconstruct(seq, fap_quant=3, i_interval=10)
    assert fba.read_fba(str(path)) == back
    fba.write_fba(seq, tmp_path / "y.fba", fap_quant=3, i_interval=10)
    assert (tmp_path / "y.fba").read_bytes() == path.read_bytes()
    assert fba.stream_info(path)["fap_quant"] == 3


# --------------------------------------------------------------------------- bad input
GOOD = bits_to_bytes(fixture_bits())


def flip_to(bits: str, index: int, value: str) -> bytes:
    b = bits.replace(" ", "")
    return bits_to_bytes(b[:index] + value + b[index + 1:])


def offset_of(*parts) -> int:
    return len("".join(parts).replace(" ", ""))


def decode_error(data, cls=DecodeError):
    with pytest.raises(cls) as info:
        fba.decode_fba(data)
    return info.value


def test_bad_object_start_code():
    e = decode_error(b"\x00\x00\x01\xB0" + GOOD[4:])
    assert "expected the fba_object start code 0x000001BA, found 0x000001B0" in str(e)
    assert e.bit_offset == 0


def test_version1_start_code():
    e = decode_error(b"\x00\x00\x01\x01" + GOOD[4:])
    assert "version-1 start code 0x00000101 is not supported" in str(e)


def test_garbage():
    e = decode_error(b"hello, world, this is not a bitstream")
    assert "not an FBA stream" in str(e)


def test_marker_bit_zero_in_group_mask():
    pos = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC, I_HEADER, "00001")
    e = decode_error(flip_to(fixture_bits(), pos, "0"))
    assert e.plane == 0 and e.bit_offset == pos
    assert "marker bit is 0" in str(e) and "plane 0" in str(e) and f"bit {pos}" in str(e)


def test_body_animation_plane():
    pos = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC) + 1
    e = decode_error(flip_to(fixture_bits(), pos, "1"))   # mask 11
    assert "body animation not supported" in str(e) and e.plane == 0


def test_mask_00():
    pos = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC) + 2
    e = decode_error(flip_to(fixture_bits(), pos, "0"))
    assert "fba_object_mask 00" in str(e)


def test_dct_coding_type():
    pos = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC, I_HEADER, I_DATA) - 5
    e = decode_error(flip_to(fixture_bits(), pos, "1"))
    assert "DCT coding mode not supported" in str(e) and e.bit_offset == pos


def test_p_plane_first():
    pos = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC)
    e = decode_error(flip_to(fixture_bits(), pos, "0"))
    assert "first plane is a P-plane" in str(e)


def test_frame_rate_zero():
    bits = fixture_bits().replace(" 00011001", " 00000000", 1)
    e = decode_error(bits_to_bytes(bits))
    assert "frame rate 0" in str(e) and e.plane == 0


@pytest.mark.parametrize("cut", [3, 8, 10, 20, 25, 27])
def test_truncated(cut):
    e = decode_error(GOOD[:cut], TruncatedStreamError)
    assert isinstance(e, DecodeError) and e.bit_offset is not None
    assert "ends" in str(e)


def test_truncated_keeps_the_planes_before():
    e = decode_error(GOOD[:-4], TruncatedStreamError)   # the end code cut off
    assert e.plane == 2  # after the I- and the P-plane
    assert e.partial == fixture_seq()
    e = decode_error(GOOD[:-5], TruncatedStreamError)   # cut inside the P-plane's segment
    assert e.plane == 1 and "low-level FAP segment" in str(e)
    assert e.partial == fixture_seq(False)


def test_missing_end_code():
    e = decode_error(GOOD[:-4], TruncatedStreamError)
    assert "stream ends inside a start code" in str(e) and e.plane == 2
    e = decode_error(GOOD[:-2], TruncatedStreamError)
    assert "stream ends inside a start code" in str(e)


def test_corrupt_stuffing_bit():
    # Every FAP at the top of the widest alphabet: each symbol codes as a long run of 0s,
    # so the segment carries stuffing 1s. Turn the first into a 0.
    seq = FapSequence.from_arrays((spec.MAX_BOUND_STEPS * QP)[None, :], 25)
    buf = io.BytesIO()
    enc = fba.FbaEncoder(buf, 25, fap_quant=1, bounds="max")
    enc.write_sequence(seq)
    enc.close()
    seg = 32 + enc.stats["start_code_bits"] + enc.stats["i_header_bits"] + enc.stats["i_bounds_bits"]
    bits = "".join(f"{b:08b}" for b in buf.getvalue())
    at = bits.find("0" * 22 + "1", seg)
    assert seg <= at < seg + enc.stats["i_segment_bits"]
    assert fba.decode_fba(buf.getvalue()) == seq
    e = decode_error(flip_to(bits, at + 22, "0"))
    assert "stuffing 1 bit is missing" in str(e) and e.bit_offset == at + 22 and e.plane == 0


def test_trailing_bytes_warn():
    with pytest.warns(FormatWarning, match="3 byte\\(s\\) after the end code ignored"):
        seq = fba.decode_fba(GOOD + b"abc")
    assert seq == fixture_seq()


def test_frame_rate_change_warns():
    seq = FapSequence.from_tracks({"open_jaw": [0, 4, 8]}, 25)
    data = fba.encode_fba(seq, i_interval=1)
    bits = "".join(f"{b:08b}" for b in data)
    # the third I-plane's frame_rate field: 25 -> 30
    idx = [i for i in range(len(bits)) if bits.startswith("1011" + "00011001", i)]
    second = idx[-1] + 4
    data2 = bits_to_bytes(bits[:second] + "00011110" + bits[second + 8:])
    with pytest.warns(FormatWarning, match="changes the frame rate to 30"):
        out = fba.decode_fba(data2)
    assert out.fps == 25.0


# --------------------------------------------------------------------------- fuzz
def fuzz_corpus():
    rng = np.random.default_rng(21)
    seqs = [random_sequence(rng, 12, fq, gaps=True) for fq in (0, 1, 5)]
    out = [GOOD]
    for s, fq in zip(seqs, (0, 1, 5)):
        out.append(fba.encode_fba(s, fap_quant=fq, i_interval=4, time_code=True))
    return out


CORPUS = fuzz_corpus()


def decode_quietly(data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fba.decode_fba(data)
        except FapkitError as exc:
            assert isinstance(exc, DecodeError)
            assert exc.bit_offset is not None or exc.plane is not None
            if exc.plane is not None and exc.plane > 0:
                assert isinstance(exc.partial, FapSequence)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(range(len(CORPUS))), st.lists(st.tuples(st.integers(0, 10 ** 6),
                                                               st.integers(0, 255)), max_size=6),
       st.integers(0, 10 ** 6), st.booleans())
def test_fuzz_mutated_and_truncated(which, edits, cut, truncate):
    data = bytearray(CORPUS[which])
    for pos, val in edits:
        data[pos % len(data)] = val
    if truncate:
        data = data[:cut % (len(data) + 1)]
    decode_quietly(bytes(data))


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_garbage_after_start_code(tail):
    decode_quietly(b"\x00\x00\x01\xBA" + tail)


def test_marker_bit_zero_in_bounds():
    data = fba.encode_fba(fixture_seq(False), bounds="max")
    bits = "".join(f"{b:08b}" for b in data)
    pos = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC, I_HEADER, I_DATA)   # first bound marker
    assert bits[pos - 4:pos + 1] == "11111"                              # four flags, marker
    e = decode_error(flip_to(bits, pos, "0"))
    assert "marker bit is 0 (in the new bounds)" in str(e) and e.bit_offset == pos


# I-plane header with a time code: 1 01 | 1 frame rate (13 bits) | 1 hours(5) minutes(6) marker seconds(6)
TC_AT = offset_of(OBJECT, STUFF_ALIGNED, PLANE_SC) + 1 + 2 + 1 + 13 + 1


def test_marker_bit_zero_in_time_code():
    bits = "".join(f"{b:08b}" for b in fba.encode_fba(fixture_seq(False), time_code=True))
    assert bits[TC_AT + 11] == "1"
    e = decode_error(flip_to(bits, TC_AT + 11, "0"))
    assert "marker bit is 0 (in the time code)" in str(e) and e.bit_offset == TC_AT + 11


def test_time_code_out_of_range():
    bits = "".join(f"{b:08b}" for b in fba.encode_fba(fixture_seq(False), time_code=True))
    bad = bits[:TC_AT + 5] + "111100" + bits[TC_AT + 11:]     # minutes = 60
    e = decode_error(bits_to_bytes(bad))
    assert "time code 0:60:00 out of range" in str(e) and e.bit_offset == TC_AT


def test_missing_frame_rate_warns_and_assumes_25():
    no_rate = I_HEADER.replace(" 1 00011001 0000 0", " 0")
    assert no_rate != I_HEADER
    body = OBJECT + STUFF_ALIGNED + PLANE_SC + no_rate + I_DATA + I_SEGMENT
    n = offset_of(body)
    data = bits_to_bytes(body + end_stuffing(n) + END)
    with pytest.warns(FormatWarning, match="first I-plane has no frame rate; assuming 25 fps"):
        seq = fba.decode_fba(data)
    assert seq == fixture_seq(False) and seq.fps == 25.0


@pytest.mark.parametrize("gap", [14, 15, 16, 29, 30, 31, 300, 15 * 20000 + 7])
def test_skip_frames_round_trip_around_multiples_of_15(gap):
    # skip_frames pieces are written as one run of 1 bits (not one field per piece).
    seq = FapSequence.from_tracks({"open_jaw": [1, 2, 3]}, fps=25)
    seq.frame_numbers[:] = [gap, 2 * gap + 1, 3 * gap + 2]
    back = fba.decode_fba(fba.encode_fba(seq))
    assert back.frame_numbers.tolist() == seq.frame_numbers.tolist()
    assert back == fba.reconstruct(seq)


def test_empty_stream_warns_that_its_frame_rate_is_lost():
    with pytest.warns(FormatWarning, match="30 fps is lost and a decoder assumes 25"):
        data = fba.encode_fba(FapSequence.empty(30))
    with pytest.warns(FormatWarning, match="no frame rate in the stream"):
        assert fba.decode_fba(data).fps == 25


# --------------------------------------------------------------------------- RDO (spec D15)
def low_level_errors_ok(seq, dec, fq):
    """D15's guarantees on the masked low-level values: multiples of qstep, within
    (1860 // fq) steps, at most qstep // 2 + qstep from the input."""
    qstep = (QP * fq).astype(np.int64)
    m = seq.mask.copy()
    m[:, :2] = False
    rec = dec.values.astype(np.int64)
    qs = np.broadcast_to(qstep, rec.shape)
    assert (rec[m] % qs[m] == 0).all()
    assert (np.abs(rec[m]) <= (spec.MAX_BOUND_STEPS // fq) * qs[m]).all()
    err = np.abs(rec - seq.values)
    assert (err[m] <= qs[m] // 2 + qs[m]).all()
    return err[m]


@pytest.mark.parametrize("fq", [1, 2, 5, 8, 17, 31])
@pytest.mark.parametrize("rdo", [0.0, 0.05, 0.3, 3.0])
def test_rdo_round_trip_equals_reconstruction(fq, rdo):
    rng = np.random.default_rng(1000 + fq)
    seq = random_sequence(rng, 60, fq, hl=fq % 3 != 1, gaps=fq % 2 == 0)
    kw = dict(fap_quant=fq, rdo=rdo, i_interval=[None, 7][fq % 2])
    data = fba.encode_fba(seq, **kw)
    dec = fba.decode_fba(data)
    assert dec == fba.reconstruct(seq, **kw)
    assert np.array_equal(dec.frame_numbers, seq.frame_numbers)
    assert np.array_equal(dec.mask, seq.mask)
    low_level_errors_ok(seq, dec, fq)
    # the high-level fields are coded as without rdo
    plain = fba.reconstruct(seq, fap_quant=fq, i_interval=kw["i_interval"])
    assert np.array_equal(dec.viseme, plain.viseme) and np.array_equal(dec.expression, plain.expression)


@pytest.mark.parametrize("fq", [1, 3, 8, 31])
def test_rdo_zero_is_byte_identical_to_plain(fq):
    rng = np.random.default_rng(40 + fq)
    for seq in (random_sequence(rng, 80, fq), random_sequence(rng, 50, fq, mask_changes=False)):
        for kw in (dict(), dict(i_interval=5), dict(bounds="max", gaps="hold")):
            assert fba.encode_fba(seq, fap_quant=fq, rdo=0, **kw) == fba.encode_fba(seq, fap_quant=fq, **kw)


def test_rdo_reconstruction_by_formula():
    # Independent of the encoder: bounds="max" fixes every P alphabet at -620..620 steps
    # (fap_quant 3), one I-plane, then per FAP the choice of D15 from a model of
    # frequencies that starts at all ones and counts every chosen residual.
    rng = np.random.default_rng(6)
    n, fq, lam = 50, 3, 0.4
    vals = np.cumsum(rng.normal(0, 8, (n, 68)), axis=0).astype(np.int64)
    vals[:, ::5] = (vals[:, ::5] // 6) * 6          # some values on the half-step grid
    seq = FapSequence.from_arrays(vals, 25)
    qstep = (QP * fq).astype(np.int64)
    hi = spec.MAX_BOUND_STEPS // fq
    expect = np.zeros((n, 68), np.int64)
    for c in range(2, 68):
        qs = int(qstep[c])
        f = [1] * (2 * hi + 1)

        def q(x):
            return (1 if x >= 0 else -1) * ((2 * abs(x) + qs) // (2 * qs))
        expect[0, c] = q(int(vals[0, c])) * qs
        for t in range(1, n):
            d = int(vals[t, c]) - int(expect[t - 1, c])
            q0 = q(d)
            k = q0
            if q0:
                a = q0 - (1 if q0 > 0 else -1)
                gain = lam * qs * qs * (math.log2(f[a + hi]) - math.log2(f[q0 + hi]))
                if (d - a * qs) ** 2 - (d - q0 * qs) ** 2 < gain:
                    k = a
            f[k + hi] += 1
            expect[t, c] = expect[t - 1, c] + k * qs
    dec = fba.decode_fba(fba.encode_fba(seq, fap_quant=fq, rdo=lam, bounds="max"))
    assert np.array_equal(dec.values, expect)
    assert not np.array_equal(expect, fba.reconstruct(seq, fap_quant=fq, bounds="max").values)


def test_rdo_residual_beyond_the_bounds_starts_an_i_plane():
    # fap_quant 31: at most 60 steps (of 124 MNS for open_jaw) in a residual. The plain
    # quantiser follows -59.4 steps up to -59 and then needs +60 to reach 0.6 steps; RDO
    # stays at -60 (a rare +1 costs more than the error) and would need +61: an I-plane.
    qs = int(QP[2]) * 31
    jaw = [-60 * qs] * 6 + [int(-59.4 * qs), int(0.6 * qs), int(0.6 * qs)]
    seq = FapSequence.from_tracks({"open_jaw": jaw}, 25)
    plain = fba.encode_fba(seq, fap_quant=31)
    rdo = fba.encode_fba(seq, fap_quant=31, rdo=1.0)
    assert fba.stream_info(io.BytesIO(plain))["i_planes"] == 1
    assert fba.stream_info(io.BytesIO(rdo))["i_planes"] == 2
    dec = fba.decode_fba(rdo)
    assert dec == fba.reconstruct(seq, fap_quant=31, rdo=1.0)
    assert dec.values[:, 2].tolist() == [-60 * qs] * 7 + [qs, qs]   # the new I-plane: q(0.6) = 1
    low_level_errors_ok(seq, dec, 31)


def test_rdo_streaming_encoder_and_bitrate():
    rng = np.random.default_rng(12)
    seq = random_sequence(rng, 90, 4, full_range=False)
    top = (QP * 1500).astype(np.int64)   # values every fap_quant carries (bitrate tries several)
    seq = FapSequence(seq.fps, seq.frame_numbers, seq.mask, np.clip(seq.values, -top, top),
                      seq.viseme, seq.expression)
    buf = io.BytesIO()
    with fba.FbaEncoder(buf, seq.fps, fap_quant=4, buffer_frames=30, rdo=0.2) as enc:
        for a in range(0, len(seq), 13):
            enc.write(seq[a:a + 13])
    got = fba.decode_fba(buf.getvalue())
    # every block of 30 frames starts with an I-plane, so it is coded as a sequence of its own
    assert got == FapSequence.concatenate(
        [fba.reconstruct(seq[a:a + 30], fap_quant=4, rdo=0.2) for a in (0, 30, 60)])
    low_level_errors_ok(seq, got, 4)
    target = len(fba.encode_fba(seq, fap_quant=6, rdo=0.2)) * 8 / seq.duration + 1
    data = fba.encode_fba(seq, bitrate=target, rdo=0.2)
    assert fba.stream_info(io.BytesIO(data))["bit_rate"] <= target
    assert fba.decode_fba(data) == fba.reconstruct(seq, bitrate=target, rdo=0.2)


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.1", True])
def test_rdo_argument_errors(bad):
    seq = fixture_seq()
    with pytest.raises(EncodeError, match="rdo must be a finite number >= 0"):
        fba.encode_fba(seq, rdo=bad)


def test_rdo_refuses_lossless_mode():
    with pytest.raises(EncodeError, match="fap_quant 0 is lossless"):
        fba.encode_fba(fixture_seq(), fap_quant=0, rdo=0.1)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 32 - 1), st.integers(1, 31), st.sampled_from([0.0, 0.01, 0.1, 0.5, 2.0]),
       st.booleans())
def test_rdo_property_decode_equals_reconstruction(seed, fq, rdo, tight):
    rng = np.random.default_rng(seed)
    seq = random_sequence(rng, 25, fq, full_range=bool(seed % 2))
    kw = dict(fap_quant=fq, rdo=rdo, bounds="tight" if tight else "max")
    dec = fba.decode_fba(fba.encode_fba(seq, **kw))
    assert dec == fba.reconstruct(seq, **kw)
    low_level_errors_ok(seq, dec, fq)


def test_convert_rdo_option(tmp_path, capsys):
    from fapkit.cli.main import main
    rng = np.random.default_rng(2)
    src = tmp_path / "in.fap"
    fapkit.write(FapSequence.from_arrays(np.cumsum(rng.normal(0, 30, (40, 68)), axis=0), 25), src)
    seq = fapkit.read(src)
    out = tmp_path / "out.fba"
    assert main(["convert", str(src), str(out), "--fap-quant", "4", "--rdo", "0.1"]) == 0
    assert fapkit.read(out) == fba.reconstruct(seq, fap_quant=4, rdo=0.1)
    with pytest.raises(SystemExit):
        main(["convert", str(src), str(tmp_path / "x.fba"), "--rdo", "-1"])
    assert "argument --rdo: expected a number >= 0, got '-1'" in capsys.readouterr().err


def test_rdo_run_that_needs_wider_bounds_is_redone(monkeypatch):
    # With the bounds of the plain residuals no run needs wider ones (an RDO residual is
    # at most one step beyond the plain one, and then its neighbour nearer zero fits), so
    # the first run of each encode is made to see a one-symbol alphabet: it must report the
    # residuals that did not fit, and the encoder must redo the period with bounds that
    # carry them.
    rng = np.random.default_rng(13)
    seq = FapSequence.from_arrays(np.cumsum(rng.normal(0, 40, (40, 68)), axis=0), 25)
    real = fba._arith.rdo_residuals
    runs = []

    def narrow_first(x, start, qstep, lo, hi, lam, limit, sym, rec, need_lo, need_hi):
        if not runs:
            lo, hi = np.zeros_like(lo), np.zeros_like(hi)
        elif len(runs) == 1:   # the redone run carries what the first one needed
            assert (hi >= runs[0][2]).all() and (lo <= runs[0][1]).all()
        out = real(x, start, qstep, lo, hi, lam, limit, sym, rec, need_lo, need_hi)
        runs.append((out[0], need_lo.copy(), need_hi.copy()))
        return out
    monkeypatch.setattr(fba._arith, "rdo_residuals", narrow_first)
    data = fba.encode_fba(seq, fap_quant=2, rdo=0.1)
    assert runs[0][0] == fba._arith.RDO_WIDEN and runs[-1][0] == fba._arith.RDO_OK
    assert len(runs) >= 2
    runs.clear()
    rec = fba.reconstruct(seq, fap_quant=2, rdo=0.1)   # the same path again
    dec = fba.decode_fba(data)
    assert dec == rec
    low_level_errors_ok(seq, dec, 2)


def test_forced_bound_flags_for_the_floor_analysis():
    # tools/bench_codec.py --floor replaces the choice of new-bound flags; the stream still
    # decodes to the same values, and flags that cannot carry the values are refused.
    rng = np.random.default_rng(14)
    walk = random_sequence(rng, 30, 2, mask_changes=False, full_range=False)
    small = FapSequence.from_tracks({"open_jaw": [0, 8, 12, 4], "raise_b_midlip": [5, 0, -9, 3]}, 25)
    for seq, sends in ((walk, (True, True, True, True)), (small, (False, False, False, False)),
                       (small, (False, True, True, False))):
        buf = io.BytesIO()
        enc = fba.FbaEncoder(buf, seq.fps, fap_quant=2, buffer_frames=len(seq))
        enc._force_sends = sends
        enc.write_sequence(seq)
        enc.close()
        assert fba.decode_fba(buf.getvalue()) == fba.reconstruct(seq, fap_quant=2)
    big = FapSequence.from_tracks({"open_jaw": [0, 1800 * 4]}, 25)   # P residual beyond +-360 steps
    enc = fba.FbaEncoder(io.BytesIO(), 25, fap_quant=1)
    enc._force_sends = (False, False, False, False)
    with pytest.raises(EncodeError, match=r"the forced new-bound flags \(False, False, False, False\) "
                                          "cannot carry these values"):
        enc.write_sequence(big)
