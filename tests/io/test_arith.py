"""The FBA arithmetic coder (fapkit/io/_arith.py) against a plain reference.

The reference below is written straight from spec/fba-bitstream.md ("The arithmetic coder"),
with lists of bits and lists of frequencies and none of the compiled code's structure, so the
two implementations check each other bit for bit.
"""
import math

import numpy as np
import pytest

from fapkit.io import _arith as A


# --------------------------------------------------------------------------- reference
class RefModel:
    def __init__(self, n):
        self.f = [1] * n

    def C(self):
        c = [0] * (len(self.f) + 1)
        for j in range(len(self.f) - 1, -1, -1):
            c[j] = c[j + 1] + self.f[j]
        return c

    def update(self, s):
        if sum(self.f) >= 16383:
            self.f = [(x + 1) // 2 for x in self.f]
        self.f[s] += 1


def ref_encode(pairs, models):
    """pairs: [(model index, symbol)] -> list of bits of one segment (with stuffing)."""
    bits = []
    zeros = [0]

    def out(b):
        if zeros[0] == 22:
            bits.append(1)
            zeros[0] = 0
        bits.append(b)
        zeros[0] = zeros[0] + 1 if b == 0 else 0

    low, high, pending = 0, 65535, 0

    def emit(b):
        nonlocal pending
        out(b)
        for _ in range(pending):
            out(1 - b)
        pending = 0

    for m, s in pairs:
        C = models[m].C()
        r = high - low + 1
        high, low = low - 1 + r * C[s] // C[0], low + r * C[s + 1] // C[0]
        while True:
            if high < 32768:
                emit(0)
            elif low >= 32768:
                emit(1)
                low -= 32768
                high -= 32768
            elif low >= 16384 and high < 49152:
                pending += 1
                low -= 16384
                high -= 16384
            else:
                break
            low, high = 2 * low, 2 * high + 1
        models[m].update(s)
    pending += 1
    emit(0 if low < 16384 else 1)
    return bits


def ref_decode(bits, start, model_seq, models):
    """Decode len(model_seq) symbols from bits[start:]; returns (symbols, end position)."""
    pos = [start]
    zeros = [0]
    positions = []  # raw position after each arithmetic bit

    def rd():
        if zeros[0] >= 22:
            if pos[0] < len(bits) and bits[pos[0]] == 1:
                pos[0] += 1
                zeros[0] = 0
        b = bits[pos[0]] if pos[0] < len(bits) else 0
        pos[0] += 1
        zeros[0] = zeros[0] + 1 if b == 0 else 0
        positions.append(pos[0])
        return b

    code = 0
    for _ in range(16):
        code = 2 * code + rd()
    low, high, R = 0, 65535, 0
    out = []
    for m in model_seq:
        C = models[m].C()
        r = high - low + 1
        t = ((code - low + 1) * C[0] - 1) // r
        k = 1
        while C[k] > t:
            k += 1
        s = k - 1
        out.append(s)
        high, low = low - 1 + r * C[s] // C[0], low + r * C[s + 1] // C[0]
        while True:
            if high < 32768:
                pass
            elif low >= 32768:
                low, high, code = low - 32768, high - 32768, code - 32768
            elif low >= 16384 and high < 49152:
                low, high, code = low - 16384, high - 16384, code - 16384
            else:
                break
            low, high, code = 2 * low, 2 * high + 1, 2 * code + rd()
            R += 1
        models[m].update(s)
    return out, positions[R + 2 - 1]


# --------------------------------------------------------------------------- helpers
def unpack(data: bytes, nbits: int):
    return [int(b) for b in np.unpackbits(np.frombuffer(data, np.uint8))[:nbits]]


def fresh(sizes):
    return A.Models(sizes)


def compiled_segment(pairs, sizes, prefix=()):
    models = fresh(sizes)
    w = A.BitWriter()
    for v, n in prefix:
        w.write(v, n)
    start = w.pos
    ids = np.array([m for m, _ in pairs], np.int64)
    syms = np.array([s for _, s in pairs], np.int64)
    w.write_segment(models, ids, syms)
    return w, start, models


def random_pairs(rng, sizes, n, skew=0.7):
    pairs = []
    for _ in range(n):
        m = int(rng.integers(len(sizes)))
        k = sizes[m]
        # mostly small symbols (as residuals are), sometimes anything
        s = int(min(k - 1, abs(rng.normal(0, 2)))) if rng.random() < skew else int(rng.integers(k))
        pairs.append((m, s))
    return pairs


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("seed", range(6))
def test_random_runs_match_reference_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    sizes = [1, 2, 3, 5, 16, 64, 121, 721, 3721][: 3 + seed]
    pairs = random_pairs(rng, sizes, 3000)
    ref_bits = ref_encode(pairs, [RefModel(n) for n in sizes])
    w, start, _ = compiled_segment(pairs, sizes)
    assert unpack(w.getvalue(), w.pos) == ref_bits
    # decode with the compiled decoder ...
    models = fresh(sizes)
    out = np.zeros(len(pairs), np.int64)
    data = np.frombuffer(w.getvalue() + bytes(8), np.uint8)
    status, end = A.read_segment(data, w.pos, 0, models,
                                 np.array([m for m, _ in pairs], np.int64), out)
    assert status == A.OK and end == w.pos
    assert out.tolist() == [s for _, s in pairs]
    # ... and with the reference decoder
    syms, end2 = ref_decode(ref_bits, 0, [m for m, _ in pairs], [RefModel(n) for n in sizes])
    assert syms == [s for _, s in pairs] and end2 == len(ref_bits)


def zero_runs(bits):
    runs, cur = [], 0
    for b in bits:
        if b == 0:
            cur += 1
        else:
            runs.append(cur)
            cur = 0
    return runs + [cur]


def test_stuffing_after_22_zeros():
    # Coding the last symbol of a large alphabet keeps the interval at the bottom: long runs
    # of 0 bits that the stuffing layer must break.
    sizes = [3721]
    pairs = [(0, 3720)] * 200
    w, _, _ = compiled_segment(pairs, sizes)
    bits = unpack(w.getvalue(), w.pos)
    assert bits == ref_encode(pairs, [RefModel(3721)])
    runs = zero_runs(bits)
    assert max(runs) == 22            # never 23 zeros in a row: no start-code emulation
    assert runs.count(22) >= 5        # and stuffing really happened
    models = fresh(sizes)
    out = np.zeros(len(pairs), np.int64)
    buf = np.frombuffer(w.getvalue() + bytes(8), np.uint8)
    status, end = A.read_segment(buf, w.pos, 0, models, np.zeros(len(pairs), np.int64), out)
    assert status == A.OK and end == w.pos and (out == 3720).all()


def test_halving_at_total_16383():
    sizes = [2, 5]
    rng = np.random.default_rng(7)
    pairs = [(int(m), int(rng.integers(2) if m == 0 else rng.integers(5))) for m in rng.integers(0, 2, 40000)]
    ref_models = [RefModel(n) for n in sizes]
    ref_bits = ref_encode(pairs, ref_models)
    w, _, models = compiled_segment(pairs, sizes)
    assert unpack(w.getvalue(), w.pos) == ref_bits
    # the model state after halving agrees with the reference's frequencies
    for m, rm in enumerate(ref_models):
        assert models.cumulative(m) == rm.C()
        assert models.frequencies(m).tolist() == rm.f
        assert sum(rm.f) < 16383
    assert max(models.total) > 8000  # totals did get near the limit, then halved


def test_update_halves_rounding_up():
    models = fresh([3])
    models.set_frequencies(0, [1, 16381, 1])   # total 16383: C = 16383, 16382, 1, 0
    models.update(0, 0)                         # halve -> 1, 8191, 1, then f[0] += 1
    assert models.cumulative(0) == [8194, 8192, 1, 0]
    models.update(0, 2)
    assert models.cumulative(0) == [8195, 8193, 2, 0] and models.total[0] == 8195


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 9, 100, 3721])
def test_models_cumulative_after_random_updates(n):
    rng = np.random.default_rng(n)
    models = fresh([n, 5])
    rm = RefModel(n)
    assert models.cumulative(0) == rm.C() == list(range(n, -1, -1))
    for s in rng.integers(0, n, 3000):
        models.update(0, int(s))
        rm.update(int(s))
    assert models.cumulative(0) == rm.C() and models.total[0] == rm.C()[0]
    assert models.cumulative(1) == [5, 4, 3, 2, 1, 0]


@pytest.mark.parametrize("seed", range(4))
def test_segments_with_fixed_fields_between(seed):
    # Several segments, each followed by a few raw bits (as viseme_def / init_face follow
    # theirs): the decoder must rewind exactly to the end of each segment.
    rng = np.random.default_rng(100 + seed)
    sizes = [2, 7, 29, 721]
    models = fresh(sizes)
    w = A.BitWriter()
    plan = []
    for _ in range(60):
        n = int(rng.integers(0, 12))
        pairs = random_pairs(rng, sizes, n, skew=0.9)
        ids = np.array([m for m, _ in pairs], np.int64)
        syms = np.array([s for _, s in pairs], np.int64)
        w.write_segment(models, ids, syms)
        raw = [(int(rng.integers(0, 2 ** k)), int(k)) for k in rng.integers(1, 6, rng.integers(0, 4))]
        # sometimes all-zero raw fields right after the segment (the rare case in the
        # profile's caveat)
        if rng.random() < 0.3:
            raw = [(0, 5), (0, 5)]
        for v, k in raw:
            w.write(v, k)
        plan.append((ids, syms, raw))
    w.write(0x000001B1, 32)
    data = w.getvalue()
    buf = np.frombuffer(data + bytes(8), np.uint8)
    nbits = len(data) * 8
    models2 = fresh(sizes)
    pos = 0
    for ids, syms, raw in plan:
        out = np.zeros(len(ids), np.int64)
        status, pos = A.read_segment(buf, nbits, pos, models2, ids, out)
        assert status == A.OK
        assert out.tolist() == syms.tolist()
        for v, k in raw:
            assert A.get_bits(buf, nbits, pos, k) == v
            pos += k
    assert A.get_bits(buf, nbits, pos, 32) == 0x000001B1


def test_empty_segment_is_two_bits():
    # No symbols: R = 0, the flush writes pending + 1 bit: "01" (low = 0 < Q1).
    w, _, _ = compiled_segment([], [5])
    assert unpack(w.getvalue(), w.pos) == [0, 1]


def test_truncated_segment_reports_truncation():
    sizes = [721]
    pairs = [(0, 300)] * 20
    w, _, _ = compiled_segment(pairs, sizes)
    data = w.getvalue()
    cut = w.pos - 5
    models = fresh(sizes)
    out = np.zeros(len(pairs), np.int64)
    buf = np.frombuffer(data + bytes(8), np.uint8)
    status, end = A.read_segment(buf, cut, 0, models, np.zeros(len(pairs), np.int64), out)
    assert status == A.TRUNCATED and end > cut


def test_missing_stuffing_bit_is_corrupt():
    pairs = [(0, 3720)] * 60
    w, _, _ = compiled_segment(pairs, [3721])
    bits = unpack(w.getvalue(), w.pos)
    runs_at = [i for i in range(22, len(bits)) if bits[i] == 1 and bits[i - 22:i] == [0] * 22]
    assert runs_at
    i = runs_at[0]
    bad = bits[:i] + [0] + bits[i + 1:]   # the stuffing 1 turned into a 0
    data = np.packbits(np.array(bad + [0] * 64, np.uint8)).tobytes()
    models = fresh([3721])
    out = np.zeros(len(pairs), np.int64)
    status, where = A.read_segment(np.frombuffer(data, np.uint8), len(bad), 0, models,
                                   np.zeros(len(pairs), np.int64), out)
    assert status == A.BAD_STUFFING and where == i


def test_bitwriter_truncate_and_take_bytes():
    w = A.BitWriter(8)
    w.write(0b101, 3)
    w.write(0xFFFF, 16)
    w.truncate(5)
    assert w.pos == 5 and w.getvalue() == bytes([0b10111000])
    w.write(0b111, 3)
    w.write(0b1, 1)
    assert w.take_bytes() == bytes([0b10111111])
    assert w.pos == 1 and w.base == 8 and w.getvalue() == bytes([0b10000000])
    w.next_start_code_stuffing()
    assert w.pos == 8 and w.getvalue() == bytes([0b10111111])
    w.next_start_code_stuffing()
    assert w.getvalue() == bytes([0b10111111, 0b01111111])


# --------------------------------------------------------------------------- RDO
def ref_rdo(x, start, qstep, lo, hi, lam, limit):
    """spec/fba-bitstream.md D15 with lists and RefModel: returns (status, t, sym, rec,
    need_lo, need_hi) as rdo_residuals does."""
    T, k = len(x), len(start)
    models = [RefModel(hi[c] - lo[c] + 1) for c in range(k)]
    prev = [int(v) for v in start]
    sym = [[0] * k for _ in range(T)]
    rec = [[0] * k for _ in range(T)]
    need_lo, need_hi = [0] * k, [0] * k
    status = A.RDO_OK
    for t in range(T):
        for c in range(k):
            qs = int(qstep[c])
            d = int(x[t][c]) - prev[c]
            q0 = (1 if d >= 0 else -1) * int(math.floor(abs(d) / qs + 0.5))
            if abs(q0) > limit:
                return A.RDO_OVERFLOW, t, sym, rec, need_lo, need_hi
            cands = [q0] + ([q0 - (1 if q0 > 0 else -1)] if q0 != 0 else [])
            ok = [q for q in cands if lo[c] <= q <= hi[c]]
            if not ok:
                status = A.RDO_WIDEN
                if q0 > 0:
                    need_hi[c] = max(need_hi[c], q0)
                else:
                    need_lo[c] = min(need_lo[c], q0)
                s = min(max(q0, lo[c]), hi[c])
            else:
                # J(q) = (d - q qs)^2 + lam log2(total / f[q]); J(a) < J(q0) compared as
                # (e_a^2 - e_0^2) < lam (log2 f[a] - log2 f[q0]), so that exact ties (which
                # do occur: integer errors, power-of-two frequency ratios) go to q0 as in
                # the compiled code rather than by the rounding of two sums
                f = models[c].f
                s = q0
                if len(ok) == 2:
                    a = ok[1]
                    dd = (d - a * qs) ** 2 - (d - q0 * qs) ** 2
                    if dd < lam[c] * (math.log2(f[a - lo[c]]) - math.log2(f[q0 - lo[c]])):
                        s = a
                elif ok[0] != q0:
                    s = ok[0]
            models[c].update(s - lo[c])
            prev[c] += s * qs
            sym[t][c] = s
            rec[t][c] = prev[c]
    return status, T, sym, rec, need_lo, need_hi


def compiled_rdo(x, start, qstep, lo, hi, lam, limit):
    x = np.asarray(x, np.int64)
    sym = np.zeros(x.shape, np.int64)
    rec = np.zeros(x.shape, np.int64)
    need_lo = np.zeros(len(start), np.int64)
    need_hi = np.zeros(len(start), np.int64)
    status, t = A.rdo_residuals(x, np.asarray(start, np.int64), np.asarray(qstep, np.int64),
                                np.asarray(lo, np.int64), np.asarray(hi, np.int64),
                                np.asarray(lam, np.float64), limit, sym, rec, need_lo, need_hi)
    return status, t, sym.tolist(), rec.tolist(), need_lo.tolist(), need_hi.tolist()


@pytest.mark.parametrize("seed", range(5))
def test_rdo_residuals_match_reference(seed):
    rng = np.random.default_rng(200 + seed)
    k, T = 6, 300
    qstep = rng.integers(1, 40, k)
    hi = rng.integers(3, 30, k)
    lo = -rng.integers(3, 30, k)
    lam = rng.choice([0.0, 0.01, 0.1, 0.5, 3.0], k) * qstep ** 2
    walk = np.cumsum(rng.normal(0, 1, (T, k)) * qstep * 0.8, axis=0)
    half = np.maximum(qstep // 2, 1)
    # a third of the values on the half-step grid, where residuals can tie
    x = np.where(rng.random((T, k)) < 0.3, np.rint(walk / half) * half, np.rint(walk)).astype(np.int64)
    start = np.rint(x[0] / qstep).astype(np.int64) * qstep
    got = compiled_rdo(x, start, qstep, lo, hi, lam, 1000)
    assert got == ref_rdo(x.tolist(), start, qstep, lo, hi, lam, 1000)
    assert got[0] == A.RDO_OK
    sym = np.array(got[2])
    err = np.abs(x - np.array(got[3]))
    assert (err <= qstep // 2 + qstep).all()
    assert (sym >= lo).all() and (sym <= hi).all()


def test_rdo_residuals_with_halving():
    # A 3-symbol model coding 17000 symbols: its total reaches 16383 and is halved; the
    # costs after that come from the halved frequencies.
    rng = np.random.default_rng(3)
    T = 17000
    x = np.rint(np.cumsum(rng.choice([-6, 0, 0, 0, 5, 6], T))[:, None]).astype(np.int64)
    x = np.clip(x, -50, 50)
    args = (x, [0], [10], [-1], [1], [0.3 * 100], 1000)
    got = compiled_rdo(*args)
    ref = ref_rdo(x.tolist(), *args[1:])
    assert got[0] == ref[0] == A.RDO_OK
    assert got == ref


def test_rdo_residuals_lambda_zero_is_the_plain_quantiser():
    rng = np.random.default_rng(9)
    x = rng.integers(-400, 400, (50, 4))
    qstep = np.array([8, 10, 16, 3])
    got = compiled_rdo(x, [0, 0, 0, 0], qstep, [-500] * 4, [500] * 4, [0.0] * 4, 1000)
    assert got[0] == A.RDO_OK
    prev = np.zeros(4, np.int64)
    for t in range(50):
        d = x[t] - prev
        q = np.sign(d) * ((2 * np.abs(d) + qstep) // (2 * qstep))
        assert got[2][t] == q.tolist()
        prev = prev + q * qstep


def test_rdo_residuals_overflow_and_widen():
    # overflow: the first plane whose nearest residual exceeds the limit
    x = [[0], [5], [100]]
    got = compiled_rdo(x, [0], [1], [-200], [200], [0.0], 50)
    assert got[:2] == (A.RDO_OVERFLOW, 2)
    # widen: q0 = 3 and its neighbour 2 both outside the alphabet -2..1 (1 is taken in this
    # run, which the caller discards), later q0 = -7 and -6 too: the needs are 3 and -7
    got = compiled_rdo([[3], [0], [-7]], [0], [1], [-2], [1], [0.0], 50)
    assert got[0] == A.RDO_WIDEN and got[4:] == ([-7], [3])
    # q0 = 2 outside, its neighbour 1 inside: taken without widening
    got = compiled_rdo([[2]], [0], [1], [-2], [1], [0.0], 50)
    assert got[0] == A.RDO_OK and got[2] == [[1]]
