"""The adaptive arithmetic coder of the FBA bitstream, and the bit I/O it needs.

This is the one hot loop of the binary codec (DESIGN.md "one hot loop, one place"): the
H.263 Annex E engine with 16-bit registers as ``spec/fba-bitstream.md`` ("The arithmetic
coder") states it, compiled with numba. Everything here works on plain numpy arrays so that
the compiled functions need no Python objects:

* a bit buffer is a ``uint8`` array, most significant bit first, plus a bit position;
* the adaptive models of one I-plane period live in flat ``int32`` arrays (``Models``):
  frequencies, their Fenwick tree and each model's total. The profile's descending
  cumulative table is ``C[k] = total - (f[0] + ... + f[k-1])``.

The compiled functions keep the names of the profile's quantities (low, high, code, pending,
the zero counter of the stuffing layer) so that they can be read side by side with it.
``tests/io/test_arith.py`` checks them against an independent, deliberately plain
implementation written from the same page.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# 16-bit registers (spec/fba-bitstream.md, "The arithmetic coder").
TOP = 65535
Q1 = 16384
HALF = 32768
Q3 = 49152
#: A model's total is halved when it reaches this.
MAX_TOTAL = 16383
#: After this many zeros in a row the stuffing layer inserts a 1 (start-code emulation
#: prevention: MPEG-4 start codes begin with 23 zeros).
STUFF_ZEROS = 22

# Status codes of decode_segment.
OK = 0
TRUNCATED = 1
BAD_STUFFING = 2
BAD_CODE = 3

#: Upper bound of the raw bits one symbol can add to a segment: after renormalisation the
#: range exceeds Q1, and a model total is below 16384, so a coded symbol leaves a range >= 1,
#: i.e. at most 16 shifts; plus stuffing (1 bit in 22). Used to size buffers and look-ahead.
MAX_BITS_PER_SYMBOL = 18
#: Bits a segment can add beyond its symbols (flush, pending bits, stuffing).
SEGMENT_OVERHEAD_BITS = 64


# --------------------------------------------------------------------------- models
# The profile states a model as a descending cumulative table C (C[0] = total, C[n] = 0).
# Updating such a table after symbol s touches C[0..s], and the decoder's search for the first
# C[k] <= t walks k up to s: O(n) per symbol, which for the 3721-symbol alphabets of
# fap_quant 1 with +-1860 bounds dominates decoding. fapkit keeps the same numbers in a
# Fenwick tree of the frequencies instead (A[k] = f[0] + ... + f[k-1], so C[k] = total - A[k]):
# O(log n) per symbol, identical arithmetic. ``Models.cumulative`` gives back the profile's C.
@njit(cache=True)
def _fw_reset(freq, tree, total, base):
    for m in range(len(base) - 1):
        b = base[m]
        n = base[m + 1] - b
        for i in range(1, n + 1):
            freq[b + i - 1] = 1
            tree[b + i - 1] = i & (-i)      # a node covers lowbit(i) frequencies of 1
        total[m] = n


@njit(cache=True)
def _fw_prefix(tree, b, k):
    # A[k] = f[0] + ... + f[k-1]
    acc = 0
    i = k
    while i > 0:
        acc += tree[b + i - 1]
        i -= i & (-i)
    return acc


@njit(cache=True)
def _fw_find(tree, b, n, target):
    # The symbol s with A[s] < target <= A[s+1] (1 <= target <= total), and A[s].
    pos = 0
    acc = 0
    step = 1
    while step * 2 <= n:
        step *= 2
    while step > 0:
        nxt = pos + step
        if nxt <= n and acc + tree[b + nxt - 1] < target:
            pos = nxt
            acc += tree[b + nxt - 1]
        step //= 2
    return pos, acc


@njit(cache=True)
def _update(freq, tree, total, base, m, s):
    # Profile: if C[0] (the total) has reached the limit, halve every frequency rounding up
    # and rebuild; then f[s] += 1.
    b = base[m]
    n = base[m + 1] - b
    if total[m] >= MAX_TOTAL:
        t = 0
        for i in range(n):
            f = (freq[b + i] + 1) // 2
            freq[b + i] = f
            tree[b + i] = f
            t += f
        for i in range(1, n + 1):       # O(n) Fenwick build
            j = i + (i & (-i))
            if j <= n:
                tree[b + j - 1] += tree[b + i - 1]
        total[m] = t
    freq[b + s] += 1
    total[m] += 1
    i = s + 1
    while i <= n:
        tree[b + i - 1] += 1
        i += i & (-i)


class Models:
    """The adaptive models of one I-plane period (profile "The arithmetic coder").

    Parameters
    ----------
    sizes : array_like of int, shape (n_models,)
        Alphabet size of each model (>= 1).

    Attributes
    ----------
    freq, tree : ndarray, int32 (sum(sizes),)
        Frequencies and their Fenwick tree; model m occupies ``[base[m], base[m + 1])``.
    total : ndarray, int32 (n_models,)
        Each model's total, the profile's ``C[0]``.
    base : ndarray, int64 (n_models + 1,)
    """

    def __init__(self, sizes):
        sizes = np.asarray(sizes, dtype=np.int64)
        self.base = np.zeros(len(sizes) + 1, np.int64)
        np.cumsum(sizes, out=self.base[1:])
        self.freq = np.empty(self.base[-1], np.int32)
        self.tree = np.empty(self.base[-1], np.int32)
        self.total = np.empty(len(sizes), np.int32)
        self.reset()

    def reset(self) -> None:
        """All frequencies back to 1 (done at every I-plane)."""
        _fw_reset(self.freq, self.tree, self.total, self.base)

    def size(self, m: int) -> int:
        return int(self.base[m + 1] - self.base[m])

    def frequencies(self, m: int) -> np.ndarray:
        """Frequencies of model m, int32 (n,)."""
        return self.freq[self.base[m]:self.base[m + 1]].copy()

    def set_frequencies(self, m: int, f) -> None:
        """Overwrite model m's frequencies (for tests; each >= 1)."""
        b, n = self.base[m], self.size(m)
        f = np.asarray(f, np.int32)
        self.freq[b:b + n] = f
        self.tree[b:b + n] = f
        for i in range(1, n + 1):
            j = i + (i & -i)
            if j <= n:
                self.tree[b + j - 1] += self.tree[b + i - 1]
        self.total[m] = int(f.sum())

    def cumulative(self, m: int) -> list:
        """The profile's descending table ``C[0..n]`` of model m."""
        f = self.frequencies(m).astype(np.int64)
        return np.concatenate([np.cumsum(f[::-1])[::-1], [0]]).tolist()

    def update(self, m: int, s: int) -> None:
        """Count symbol s of model m (halving first when the total has reached 16383)."""
        _update(self.freq, self.tree, self.total, self.base, m, s)


# --------------------------------------------------------------------------- raw bits
@njit(cache=True)
def put_bits(buf, pos, value, n):
    """Write the ``n`` low bits of ``value`` at bit ``pos`` (MSB first); returns the new pos.

    ``buf`` (uint8) must be zero from ``pos`` on and large enough.
    """
    for i in range(n - 1, -1, -1):
        if (value >> i) & 1:
            buf[pos >> 3] |= np.uint8(128 >> (pos & 7))
        pos += 1
    return pos


@njit(cache=True)
def get_bits(buf, nbits, pos, n):
    """Read ``n`` bits at ``pos``; -1 if they run past ``nbits``."""
    if pos + n > nbits:
        return -1
    v = 0
    for i in range(n):
        p = pos + i
        v = (v << 1) | ((buf[p >> 3] >> (7 - (p & 7))) & 1)
    return v


# --------------------------------------------------------------------------- encoder
@njit(cache=True)
def _emit(buf, pos, zeros, bit, pending):
    """The encoder's output of ``bit`` and then ``pending`` opposite bits, each through the
    stuffing layer (a 1 before the next bit once STUFF_ZEROS zeros have gone out in a row);
    the inverse of the decoder's ``_next_bit``. Returns (pos, zeros)."""
    for k in range(pending + 1):
        out = bit if k == 0 else 1 - bit
        if zeros >= STUFF_ZEROS:
            buf[pos >> 3] |= np.uint8(128 >> (pos & 7))
            pos += 1
            zeros = 0
        if out:
            buf[pos >> 3] |= np.uint8(128 >> (pos & 7))
            zeros = 0
        else:
            zeros += 1
        pos += 1
    return pos, zeros


@njit(cache=True)
def encode_segment(buf, pos, freq, tree, total, base, model_ids, symbols):
    """Arithmetic-code one segment (coder reset, symbols, flush) at bit ``pos``.

    Parameters
    ----------
    buf : ndarray, uint8
        Output buffer, zero from ``pos`` on, with room for
        ``MAX_BITS_PER_SYMBOL * len(symbols) + SEGMENT_OVERHEAD_BITS`` more bits.
    pos : int
        Bit position where the segment starts.
    freq, tree, total, base : ndarray
        The adaptive models (``Models``' arrays); updated as symbols are coded.
    model_ids : ndarray, int64 (k,)
        Model of each symbol.
    symbols : ndarray, int64 (k,)
        Symbol indices, ``0 <= symbols[i] < n`` of their model.

    Returns
    -------
    int
        Bit position after the segment.
    """
    low = 0
    high = TOP
    pending = 0
    zeros = 0
    for i in range(len(symbols)):
        m = model_ids[i]
        b = base[m]
        s = symbols[i]
        tot = total[m]
        c_next = tot - _fw_prefix(tree, b, s + 1)     # C[s+1]
        c_s = c_next + freq[b + s]                     # C[s]
        r = high - low + 1
        high = low - 1 + (r * c_s) // tot
        low = low + (r * c_next) // tot
        while True:
            if high < HALF:
                bit = 0
            elif low >= HALF:
                bit = 1
                low -= HALF
                high -= HALF
            elif low >= Q1 and high < Q3:
                pending += 1
                low -= Q1
                high -= Q1
                low = 2 * low
                high = 2 * high + 1
                continue
            else:
                break
            pos, zeros = _emit(buf, pos, zeros, bit, pending)
            pending = 0
            low = 2 * low
            high = 2 * high + 1
        _update(freq, tree, total, base, m, s)
    # flush: one more pending bit, then 0 if low < Q1 else 1
    pos, zeros = _emit(buf, pos, zeros, 0 if low < Q1 else 1, pending + 1)
    return pos


# --------------------------------------------------------------------------- decoder
@njit(cache=True)
def _next_bit(buf, nbits, p, zeros, nread, bad_k, bad_pos, ring):
    """The decoder's next arithmetic bit at bit ``p``: first skips the stuffed 1 due after
    STUFF_ZEROS zeros (the first place where it is missing goes to bad_k / bad_pos), reads 0
    past the end, and records the position after each bit in ``ring`` (for the segment-end
    rewind). Returns (bit, p, zeros, nread, bad_k, bad_pos)."""
    if zeros >= STUFF_ZEROS:
        sb = 0 if p >= nbits else (buf[p >> 3] >> (7 - (p & 7))) & 1
        if sb == 1:
            p += 1
            zeros = 0
        elif bad_k < 0:
            bad_k = nread + 1
            bad_pos = p
    bit = 0 if p >= nbits else (buf[p >> 3] >> (7 - (p & 7))) & 1
    p += 1
    zeros = zeros + 1 if bit == 0 else 0
    nread += 1
    ring[nread & 15] = p
    return bit, p, zeros, nread, bad_k, bad_pos


@njit(cache=True)
def decode_segment(buf, nbits, pos, freq, tree, total, base, model_ids, out):
    """Decode one segment at bit ``pos``; the inverse of ``encode_segment``.

    Bits past ``nbits`` read as 0 (the look-ahead may legitimately run into them); whether
    the segment itself fits is decided at the end, from the rewind position.

    Parameters
    ----------
    buf : ndarray, uint8
        Input bits (MSB first).
    nbits : int
        Number of valid bits in ``buf``.
    pos : int
        Bit position of the segment's first bit.
    freq, tree, total, base : ndarray
        The adaptive models (``Models``' arrays), updated as in the encoder.
    model_ids : ndarray, int64 (k,)
        Model of each symbol to decode.
    out : ndarray, int64 (k,)
        Receives the symbol indices.

    Returns
    -------
    (status, position) : (int, int)
        ``OK`` and the bit position just after the segment (the profile's rewind: after the
        (R + 2)-th arithmetic bit); ``TRUNCATED`` and the rewind position when that lies past
        ``nbits``; ``BAD_STUFFING`` and the position of a 0 where a stuffing 1 was due inside
        the segment; ``BAD_CODE`` (the code register left the interval: cannot happen for any
        input, kept as a guard) and the current position.
    """
    # ring[k % 16]: raw position just after the k-th arithmetic bit (k from 1); the decoder
    # reads R + 16 arithmetic bits and rewinds to just after the (R + 2)-th, 14 back.
    ring = np.zeros(16, np.int64)
    nread = 0
    zeros = 0
    bad_stuff_k = -1
    bad_stuff_pos = -1
    p = pos
    code = 0
    for _ in range(16):
        bit, p, zeros, nread, bad_stuff_k, bad_stuff_pos = _next_bit(
            buf, nbits, p, zeros, nread, bad_stuff_k, bad_stuff_pos, ring)
        code = 2 * code + bit
    low = 0
    high = TOP
    shifts = 0
    for i in range(len(model_ids)):
        m = model_ids[i]
        b = base[m]
        n = base[m + 1] - b
        tot = total[m]
        if code < low or code > high:
            return BAD_CODE, p
        r = high - low + 1
        t = ((code - low + 1) * tot - 1) // r
        # The first k >= 1 with C[k] <= t, i.e. A[k] >= tot - t; the symbol is k - 1.
        s, a_s = _fw_find(tree, b, n, tot - t)
        out[i] = s
        c_s = tot - a_s                # C[s]
        c_next = c_s - freq[b + s]     # C[s+1]
        high = low - 1 + (r * c_s) // tot
        low = low + (r * c_next) // tot
        while True:
            if high < HALF:
                pass
            elif low >= HALF:
                low -= HALF
                high -= HALF
                code -= HALF
            elif low >= Q1 and high < Q3:
                low -= Q1
                high -= Q1
                code -= Q1
            else:
                break
            low = 2 * low
            high = 2 * high + 1
            shifts += 1
            bit, p, zeros, nread, bad_stuff_k, bad_stuff_pos = _next_bit(
                buf, nbits, p, zeros, nread, bad_stuff_k, bad_stuff_pos, ring)
            code = 2 * code + bit
        _update(freq, tree, total, base, m, s)
    end = ring[(shifts + 2) & 15]
    if end > nbits:
        return TRUNCATED, end
    if bad_stuff_k >= 0 and bad_stuff_k <= shifts + 2:
        return BAD_STUFFING, bad_stuff_pos
    return OK, end


def read_segment(buf, nbits, pos, models: Models, model_ids, out):
    """``decode_segment`` with the arrays of ``models``; returns (status, position)."""
    return decode_segment(buf, nbits, pos, models.freq, models.tree, models.total, models.base,
                          model_ids, out)


# --------------------------------------------------------------------------- RDO
# Status codes of rdo_residuals.
RDO_OK = 0
RDO_OVERFLOW = 1
RDO_WIDEN = 2


@njit(cache=True)
def rdo_residuals(x, start, qstep, lo, hi, lam, limit, sym, rec, need_lo, need_hi):
    """Rate-distortion-optimised P-plane residuals of one I-plane period (spec D15).

    For each P-plane and FAP, with ``d = x - prev`` (prev the previous reconstruction) and
    ``q0 = q(d)`` the plain quantiser's residual, the candidates are q0 and, when q0 != 0,
    ``a = q0 - sign(q0)`` (one step nearer zero); the one in the alphabet with the least
    ``(d - q qstep)^2 + lam * R(q)`` is taken, ties to q0. ``R(q) = log2(total / f[q - lo])``
    is the exact cost of the symbol in the FAP's adaptive P model as the arithmetic coder will
    hold it at that point: the models are the coder's own (``_fw_reset``, then ``_update``
    after each choice, halving included). The models of different FAPs never
    interact, so each FAP's choices depend only on its own past.

    Parameters
    ----------
    x : ndarray, int64 (T, k)
        Values of the period's P-planes, FAPU.
    start : ndarray, int64 (k,)
        The I-plane's reconstruction, FAPU.
    qstep : ndarray, int64 (k,)
    lo, hi : ndarray, int64 (k,)
        P alphabet of each FAP: residual q is coded as symbol ``q - lo``; ``lo <= 0 <= hi``.
    lam : ndarray, float64 (k,)
        Lagrange multiplier of each FAP, FAPU^2 per bit.
    limit : int
        The largest |residual| any P bound can carry.
    sym, rec : ndarray, int64 (T, k)
        Receive the chosen residuals (steps) and the reconstructions (FAPU).
    need_lo, need_hi : ndarray, int64 (k,)
        Updated in place: the most negative / positive q0 that fitted no candidate.

    Returns
    -------
    (status, t) : (int, int)
        ``RDO_OK`` and T; ``RDO_OVERFLOW`` and the first plane t whose q0 exceeds ``limit``
        (the period must end before t; outputs are valid for planes < t); ``RDO_WIDEN`` and
        T when some q0 and its neighbour nearer zero both fell outside the alphabet (that FAP
        was clipped in this run, which the caller must discard and redo with wider bounds).
    """
    n_t, k = x.shape
    base = np.zeros(k + 1, np.int64)
    for c in range(k):
        base[c + 1] = base[c] + hi[c] - lo[c] + 1
    # The coder's own model arrays and updates (Models, _update), so the costs are those of
    # the models write_segment will hold.
    freq = np.empty(base[k], np.int32)
    tree = np.empty(base[k], np.int32)
    total = np.empty(k, np.int32)
    _fw_reset(freq, tree, total, base)
    prev = start.copy()
    status = RDO_OK
    for t in range(n_t):
        for c in range(k):
            qs = qstep[c]
            d = x[t, c] - prev[c]
            q0 = (2 * abs(d) + qs) // (2 * qs)          # q(d), round half away from zero
            if d < 0:
                q0 = -q0
            if abs(q0) > limit:
                return RDO_OVERFLOW, t
            s = q0
            if q0 != 0:
                a = q0 - 1 if q0 > 0 else q0 + 1
                if lo[c] <= q0 <= hi[c]:
                    # J(a) < J(q0)  <=>  (e_a^2 - e_0^2) < lam * log2(f[a] / f[q0])
                    b = base[c] - lo[c]
                    e0 = d - q0 * qs
                    ea = d - a * qs
                    gain = lam[c] * (math.log2(freq[b + a]) - math.log2(freq[b + q0]))
                    if ea * ea - e0 * e0 < gain:
                        s = a
                elif lo[c] <= a <= hi[c]:
                    s = a
                else:
                    status = RDO_WIDEN
                    if q0 > 0:
                        need_hi[c] = max(need_hi[c], q0)
                        s = hi[c]
                    else:
                        need_lo[c] = min(need_lo[c], q0)
                        s = lo[c]
            _update(freq, tree, total, base, c, s - lo[c])
            prev[c] += s * qs
            sym[t, c] = s
            rec[t, c] = prev[c]
    return status, n_t


# --------------------------------------------------------------------------- writer
class BitWriter:
    """A growable MSB-first bit buffer for fixed-length fields and arithmetic segments.

    ``pos`` is the bit position relative to the buffer start; ``base`` counts the bits
    already handed out by ``take_bytes`` (so ``base + pos`` is the absolute offset).
    """

    def __init__(self, capacity: int = 4096):
        self.buf = np.zeros(max(int(capacity), 64), np.uint8)
        self.pos = 0
        self.base = 0

    def reserve(self, nbits: int) -> None:
        need = (self.pos + nbits) // 8 + 16
        if need > len(self.buf):
            new = np.zeros(max(need, 2 * len(self.buf)), np.uint8)
            new[:len(self.buf)] = self.buf
            self.buf = new

    def write(self, value: int, n: int) -> None:
        """Write the ``n`` low bits of the non-negative int ``value`` (fixed-length field)."""
        self.reserve(n)
        self.pos = put_bits(self.buf, self.pos, int(value), int(n))

    def write_segment(self, models: Models, model_ids, symbols) -> None:
        """Arithmetic-code one segment (see ``encode_segment``)."""
        self.reserve(MAX_BITS_PER_SYMBOL * len(symbols) + SEGMENT_OVERHEAD_BITS)
        self.pos = encode_segment(self.buf, self.pos, models.freq, models.tree, models.total,
                                  models.base, model_ids, symbols)


    def next_start_code_stuffing(self) -> None:
        """``next_start_code()``: a 0, then 1s up to the byte boundary (a whole 0x7F byte
        when already aligned)."""
        k = 8 - (self.pos & 7)
        self.write((1 << (k - 1)) - 1, k)

    def bits(self, start: int, n: int) -> int:
        """The ``n`` bits at ``start`` (relative), as an int; bits past ``pos`` read 0."""
        return int(get_bits(self.buf, len(self.buf) * 8, start, n))

    def truncate(self, pos: int) -> None:
        """Drop everything from bit ``pos`` on (keeps the zero-after-pos invariant)."""
        if pos >= self.pos:
            return
        first = pos >> 3
        keep = pos & 7
        if keep:
            self.buf[first] &= np.uint8((0xFF << (8 - keep)) & 0xFF)
            first += 1
        self.buf[first:(self.pos >> 3) + 1] = 0
        self.pos = pos

    def take_bytes(self) -> bytes:
        """Hand out the complete bytes written so far, keeping a partial last byte."""
        nfull = self.pos >> 3
        out = self.buf[:nfull].tobytes()
        last = self.buf[nfull]
        self.buf[:nfull + 1] = 0
        self.buf[0] = last
        self.pos -= nfull * 8
        self.base += nfull * 8
        return out

    def getvalue(self) -> bytes:
        """Everything written, the last byte padded with 0 bits."""
        return self.buf[:(self.pos + 7) >> 3].tobytes()
