"""fapkit's FBA codec against a second, deliberately plain writer of the profile.

The writer below is written from spec/fba-bitstream.md alone, with strings of '0'/'1', Python
ints and the reference arithmetic coder of test_arith.py; it shares no code with
the fapkit/io/fba package. It can write things fapkit's encoder never does (a start code before
P-planes, mask type 2, I-planes without frame rate, arbitrary subsets of new bounds), so the
decoder is checked on those too. In the other direction, fapkit's encoder with
``bounds="max"`` follows the same fixed policy as the writer and must match it byte for byte.
"""
import importlib.util
import io
import math
import pathlib
from fractions import Fraction

import numpy as np
import pytest

from fapkit import FapSequence, spec
from fapkit.errors import DecodeError
from fapkit.io import fba

_spec = importlib.util.spec_from_file_location(
    "fba_reference_arith", pathlib.Path(__file__).with_name("test_arith.py"))
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)

GROUP_SIZES = [len(g.faps) for g in spec.groups()]
QP = [int(v) for v in spec.quant_steps()]
HL = {1: [f for f in spec.high_level_fields(1) if f.coded == "ae"],
      2: [f for f in spec.high_level_fields(2) if f.coded == "ae"]}
RAW = {1: [f for f in spec.high_level_fields(1) if f.coded != "ae"],
       2: [f for f in spec.high_level_fields(2) if f.coded != "ae"]}


def u(v, n):
    return format(v, f"0{n}b") if n else ""


def round_out(v):
    m = -(-abs(v) // 60) * 60
    return m if v >= 0 else -m


def q(x, step):
    # sign(x) * floor(|x| / step + 1/2), in exact rational arithmetic
    s = -1 if x < 0 else 1
    return s * math.floor(Fraction(abs(x), step) + Fraction(1, 2))


class OutOfAlphabet(Exception):
    pass


def write_reference(seq, fq, flags=(1, 1, 1, 1), m_values=None, p_start_codes=False,
                    mask_type2=False, rate_every_i=True, i_every=None, gender=0,
                    i_start_codes=True):
    """Bits of a stream for ``seq`` (constant mask), and the reconstruction it implies."""
    n = len(seq)
    mask = [bool(v) for v in seq.mask[0]]
    out = [u(0x1BA, 32)]
    recon = np.zeros((n, 68), np.int64)
    vis_rec = np.zeros((n, 4), np.int64)
    exp_rec = np.zeros((n, 6), np.int64)
    pos = [32]

    def emit(bits):
        out.append(bits)
        pos[0] += len(bits)

    def stuffing():
        k = 8 - pos[0] % 8
        emit("0" + "1" * (k - 1))

    prev_fn = None
    for t in range(n):
        intra = t == 0 or bool(i_every and t % i_every == 0)
        if (intra and i_start_codes) or (not intra and p_start_codes):
            stuffing()
            emit(u(0x1BB, 32))
        h = u(int(intra), 1) + "01"
        if intra:
            if rate_every_i or t == 0:
                fr, sec, off = 25, 0, 0
                h += "1" + u(fr, 8) + u(sec, 4) + u(off, 1)
            else:
                h += "0"
            h += "0"   # no time code
        skip = seq.frame_numbers[t] if prev_fn is None else seq.frame_numbers[t] - prev_fn - 1
        prev_fn = seq.frame_numbers[t]
        if skip:
            h += "1"
            while skip >= 15:
                h += u(15, 4)
                skip -= 15
            h += u(skip, 4)
        else:
            h += "0"
        if intra:
            h += u(fq, 5)
            k = 0
            for size in GROUP_SIZES:
                g = mask[k:k + size]
                h += "1"
                if all(g) and not mask_type2:
                    h += "11"
                elif not any(g):
                    h += "00"
                else:
                    h += ("10" if mask_type2 else "01") + "".join("1" if b else "0" for b in g)
                k += size
            h += u(gender, 1) + "0" + "".join(str(f) for f in flags)
            bounds = [[round_out(int(v)) for v in spec.bound_column(c)]
                      for c in ("i_max", "i_min", "p_max", "p_min")]
            for which in range(4):
                if not flags[which]:
                    continue
                k = 2
                for size in GROUP_SIZES[1:]:
                    for j in range(size):
                        c = k + j
                        if j % 4 == 0:
                            h += "1"
                        if mask[c]:
                            m = m_values[which][c] if m_values else 31
                            h += u(m, 5)
                            bounds[which][c] = m * 60 if which % 2 == 0 else -m * 60
                    k += size
            models = {}
            lo_i, lo_p = {}, {}
            for c in range(2, 68):
                if not mask[c]:
                    continue

                def lo(b):
                    return b if fq == 0 else -((-b) // fq)

                def hi(b):
                    return b if fq == 0 else b // fq
                lo_i[c], lo_p[c] = lo(bounds[1][c]), lo(bounds[3][c])
                models[("I", c)] = ref.RefModel(hi(bounds[0][c]) - lo_i[c] + 1)
                models[("P", c)] = ref.RefModel(hi(bounds[2][c]) - lo_p[c] + 1)
            levels = 63 if fq == 0 else (63 + fq // 2) // fq
            for fap in (1, 2):
                for f in HL[fap]:
                    models[("I", f.name)] = ref.RefModel(levels + 1 if f.quantised else f.max + 1)
                    models[("P", f.name)] = ref.RefModel(2 * levels + 1 if f.quantised else 2 * f.p_range + 1)
        emit(h)
        kind = "I" if intra else "P"
        for fap, arr, rec in ((1, seq.viseme, vis_rec), (2, seq.expression, exp_rec)):
            if not mask[fap - 1]:
                continue
            pairs = []
            for f in HL[fap]:
                v = int(arr[t, f.index])
                if f.quantised:
                    step = fq or 1
                    if intra:
                        s = q(v, step)
                        r = s * step
                    else:
                        s = q(v - rec[t - 1, f.index], step)
                        r = rec[t - 1, f.index] + s * step
                        s += levels
                    rec[t, f.index] = min(max(r, 0), 63)
                else:
                    s = v if intra else v - rec[t - 1, f.index] + f.p_range
                    rec[t, f.index] = v
                pairs.append((("I" if intra else "P", f.name), s))
            emit("".join(map(str, ref_encode(pairs, models))))
            for f in RAW[fap]:
                rec[t, f.index] = int(arr[t, f.index])
                emit(u(rec[t, f.index], 1))
        pairs = []
        for c in range(2, 68):
            if not mask[c]:
                continue
            step = QP[c] * fq if fq else 1
            x = int(seq.values[t, c])
            if intra:
                s = q(x, step)
                recon[t, c] = s * step
                pairs.append(((kind, c), s - lo_i[c]))
            else:
                s = q(x - recon[t - 1, c], step)
                recon[t, c] = recon[t - 1, c] + s * step
                pairs.append(((kind, c), s - lo_p[c]))
            if not 0 <= pairs[-1][1] < len(models[pairs[-1][0]].f):
                raise OutOfAlphabet(c)
        if pairs:
            emit("".join(map(str, ref_encode(pairs, models))))
    stuffing()
    emit(u(0x1B1, 32))
    bits = "".join(out)
    rec_seq = FapSequence(25, seq.frame_numbers, seq.mask, recon, vis_rec, exp_rec)
    return int(bits, 2).to_bytes(len(bits) // 8, "big"), rec_seq


def ref_encode(pairs, models):
    keys = []
    index = {}
    for key, _ in pairs:
        if key not in index:
            index[key] = len(keys)
            keys.append(key)
    ms = [models[k] for k in keys]
    return ref.ref_encode([(index[k], s) for k, s in pairs], ms)


def make_seq(rng, n, fq, hl):
    mask = rng.random(68) < 0.5
    mask[:2] = hl
    limit = (1860 // fq) * QP[2] if fq else 1800
    step_scale = np.array([QP[c] * max(fq, 1) for c in range(68)])
    vals = np.zeros((n, 68), np.int64)
    vals[0] = rng.integers(-20, 20, 68) * step_scale
    for t in range(1, n):
        vals[t] = vals[t - 1] + rng.integers(-6, 7, 68) * step_scale // 2 + rng.integers(-3, 4, 68)
    vals = np.clip(vals, -limit, limit)
    fn = np.cumsum(rng.integers(1, 3, n)) + int(rng.integers(0, 30))
    vis = np.stack([rng.integers(0, 15, n), rng.integers(0, 15, n), rng.integers(0, 64, n),
                    rng.integers(0, 2, n)], 1)
    exp = np.stack([rng.integers(0, 7, n), rng.integers(0, 64, n), rng.integers(0, 7, n),
                    rng.integers(0, 64, n), rng.integers(0, 2, n), rng.integers(0, 2, n)], 1)
    return FapSequence(25, fn, np.repeat(mask[None], n, 0), vals, vis, exp)


def test_reference_quantiser_matches_profile_rule():
    for step in (1, 2, 3, 4, 16):
        for x in range(-50, 51):
            expect = (1 if x >= 0 else -1) * ((2 * abs(x) + step) // (2 * step))
            assert q(x, step) == expect


@pytest.mark.parametrize("fq", [1, 2, 5, 8, 31])
def test_encoder_matches_reference_writer_bytes(fq):
    rng = np.random.default_rng(fq)
    seq = make_seq(rng, 30, fq, hl=fq != 5)
    data, rec = write_reference(seq, fq)
    assert fba.encode_fba(seq, fap_quant=fq, bounds="max") == data
    assert fba.decode_fba(data) == rec


@pytest.mark.parametrize("seed", range(8))
def test_decoder_reads_reference_variants(seed):
    rng = np.random.default_rng(100 + seed)
    fq = int(rng.choice([0, 1, 3, 8, 17]))
    seq = make_seq(rng, 25, fq, hl=bool(seed % 2))
    # any subset of new bounds, with values that still carry the data
    flags = tuple(int(v) for v in rng.integers(0, 2, 4))
    steps = np.array([QP[c] * fq if fq else 1 for c in range(68)])
    vals = seq.values.astype(np.int64)
    m_values = []
    for which in range(4):
        # I bounds from the input values, P bounds from the input's frame-to-frame changes,
        # plus a margin of 1..2 bound units (the reconstruction differs by < 1 step)
        sym = vals / steps if which < 2 else np.diff(vals, axis=0) / steps
        need = np.ceil(np.abs(sym.max(axis=0) if which % 2 == 0 else sym.min(axis=0)) + 1)
        need = need.astype(np.int64) * max(fq, 1)
        m = np.minimum(31, -(-need // 60) + rng.integers(1, 3, 68))
        m_values.append([int(v) for v in m])
    kw = dict(m_values=m_values, p_start_codes=bool(seed % 3 == 0), mask_type2=bool(seed % 2),
              rate_every_i=bool(seed % 4 < 2), i_every=[None, 5, 7][seed % 3], gender=seed % 2,
              i_start_codes=seed % 4 != 3)   # start codes are optional before any plane
    try:
        data, rec = write_reference(seq, fq, flags=flags, **kw)
    except OutOfAlphabet:   # the defaults of an unsent bound do not carry the data
        data, rec = write_reference(seq, fq, flags=(1, 1, 1, 1), **kw)
    info = fba.stream_info(io.BytesIO(data))
    assert fba.decode_fba(data) == rec
    assert info["suggested_gender"] == seed % 2
    if seed % 2 and not all(seq.mask[0][2:]):
        assert 2 in info["mask_types"]


def test_select_out_of_range_is_corrupt():
    # A P-plane difference of +14 from viseme_select1 = 14 fits the alphabet -14..14 but
    # lands on 28: no conforming encoder writes it (spec/fba-bitstream.md D3).
    mask = np.zeros((2, 68), bool)
    mask[:, 0] = True
    seq = FapSequence(25, [0, 1], mask, np.zeros((2, 68)), np.array([[14, 0, 0, 0], [28, 0, 0, 0]]))
    data, _ = write_reference(seq, 1)
    with pytest.raises(DecodeError, match="plane 1, .*corrupt viseme segment: viseme_select1 outside 0..14"):
        fba.decode_fba(data)
