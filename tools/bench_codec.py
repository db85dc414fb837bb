"""Benchmark of the binary FBA codec (fapkit/io/fba/): bit rates, errors, speed.

For every stream in ../shared/fap_corpus/*.fap (read with fapkit.read) and for synthetic
68-FAP streams, prints per fap_quant 1, 2, 4, 8, 16, 31:

* bit/s of fapkit's encoder (tight bounds from the data, I-planes only where needed, gaps
  as skip_frames),
* bit/s of the baseline configuration of the same encoder that behaves like the only other
  known encoder (visage): one I-plane, bounds always +-1860 (sent), gaps filled by held
  frames instead of skip_frames; both reconstruct identically, so the error is equal,
* their ratio, the RMS and max reconstruction error (FAPU; AU for rotations) over the
  masked low-level values, and the text .fap file's size as bit/s,
* "floor": fapkit's bits with the P residuals costing only their empirical entropy (no model
  learning) over the baseline's -- the ratio no encoder sending the same symbols can beat.

Then where the bits go for Xface anger.fap; the rate-distortion comparison at equal error
(below); and encode/decode speed in frames/s for a 30 fps stream with all 66 low-level FAPs
(target >= 3000 frames/s each, i.e. 100x real time), plain and with rdo, side by side with
the pure-Python run of the same arithmetic-coder loop (numba's py_func).

Rate-distortion comparison (``rd_compare``). For each stream, three kinds of RD point (bit/s,
RMS error): the baseline, fapkit plain and fapkit with ``rdo=L`` (spec/fba-bitstream.md D15),
each at fap_quant 1..31. A curve keeps the points that have fewer bits than every point with
less or equal error, and "rate at equal error" interpolates log(bit/s) linearly in log(RMS)
between neighbouring points of one curve; "rdo best" is, at each error, the least rate of the
plain curve and the rdo curves. The BD-rate is the mean of log(rate_fapkit / rate_baseline)
over the RMS range both sides cover (200 points uniform in log RMS), printed as a percentage
change (Bjontegaard's delta rate with piecewise-linear instead of cubic interpolation). Two error measures: RMS in FAPU (AU for
rotations) over the masked low-level values, as the tables above, which the FAPs with big
quantiser steps (eyeballs, head rotations) dominate; and RMS of error / QP (the table's step
of each FAP, so every FAP counts the same in its own steps).

``--floor`` (about a minute): the least bits any placement of I-planes achieves with the plain
quantiser for anger.fap at fap_quant 8 (a dynamic programme over I-plane positions; see
``floor``).

``--against ROOT``: only the speed section, for this checkout and the one at ROOT side by side
(alternating runs in one session, best of ``--repeat``; e.g. ``--against /work/main``).

Usage: python tools/bench_codec.py [--corpus DIR] [--quick] [--floor] [--no-rd] [--plot FILE.png]
       python tools/bench_codec.py --against ROOT [--repeat N]
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import io
import os
import subprocess
import sys
import time
import warnings

import numpy as np

if "fapkit" not in sys.modules:   # a --against worker has already imported the other tree's
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import fapkit  # noqa: E402
from fapkit import FapSequence, spec  # noqa: E402
from fapkit.io import _arith, fba  # noqa: E402

QUANTS = (1, 2, 4, 8, 16, 31)
#: rdo multipliers of the RD comparison (rdo=None is the plain quantiser).
RDO_LAMBDAS = (0.005, 0.02, 0.05, 0.1, 0.2)
HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_CORPUS = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "fap_corpus"))


def synthetic(n_frames=300, fps=30.0, seed=0, hl=True):
    """Smooth random trajectories for all 66 low-level FAPs (+ viseme/expression),
    amplitudes a third of each FAP's typical range."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    lo = spec.bound_column("typical_min").astype(float)
    hi = spec.bound_column("typical_max").astype(float)
    amp = np.maximum(np.abs(lo), np.abs(hi)) / 3
    vals = np.zeros((n_frames, 68))
    for k in range(2, 68):
        for _ in range(3):
            f = rng.uniform(0.2, 3.0)
            vals[:, k] += amp[k] / 3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 6.3))
    mask = np.zeros((n_frames, 68), bool)
    mask[:, 2:] = True
    vis = exp = None
    if hl:
        mask[:, :2] = True
        seg = np.repeat(rng.integers(0, 15, n_frames // 5 + 1), 5)[:n_frames]
        vis = np.stack([seg, np.roll(seg, 5), (np.arange(n_frames) % 5) * 15, np.zeros(n_frames, int)], 1)
        e1 = np.repeat(rng.integers(0, 7, n_frames // 30 + 1), 30)[:n_frames]
        ramp = np.clip((np.arange(n_frames) % 30) * 4, 0, 63)
        exp = np.stack([e1, ramp, np.zeros(n_frames, int), np.zeros(n_frames, int),
                        np.zeros(n_frames, int), np.zeros(n_frames, int)], 1)
    return FapSequence(fps, np.arange(n_frames), mask, vals, vis, exp, name="synthetic")


def encode_stats(seq, **kw):
    buf = io.BytesIO()
    enc = fba.FbaEncoder(buf, seq.fps, buffer_frames=max(len(seq), 1), **kw)
    enc.write_sequence(seq)
    enc.close()
    return buf.getvalue(), enc.stats


def errors(seq, dec):
    # compare on the original frame numbers (the baseline adds held frames in gaps)
    keep = np.isin(dec.frame_numbers, seq.frame_numbers)
    d = dec[keep]
    m = seq.mask.copy()
    m[:, :2] = False
    if not m.any():
        return 0.0, 0
    e = (d.values - seq.values)[m].astype(np.float64)
    return float(np.sqrt(np.mean(e ** 2))), int(np.abs(e).max())


def errors_qp(seq, dec):
    """RMS of error / QP (each FAP in its own table steps) over the masked low-level values."""
    keep = np.isin(dec.frame_numbers, seq.frame_numbers)
    m = seq.mask.copy()
    m[:, :2] = False
    if not m.any():
        return 0.0
    e = (dec[keep].values - seq.values) / spec.quant_steps()[None, :]
    return float(np.sqrt(np.mean(e[m] ** 2)))


def fits(seq, fq):
    try:
        fba.encode_fba(seq[:1] if len(seq) else seq, fap_quant=fq)
        return True
    except fapkit.errors.EncodeError:
        return False


def rate_table(name, seq, text_bytes=None):
    dur = seq.duration
    rows = []
    print(f"\n{name}: {len(seq)} frames, {seq.fps:g} fps, {dur:.2f} s, {len(seq.faps_used())} FAPs"
          + (f", text {text_bytes} bytes = {text_bytes * 8 / dur:.0f} bit/s" if text_bytes else ""))
    print(f"  {'fq':>3} {'fapkit b/s':>11} {'baseline b/s':>13} {'ratio':>6} {'rms err':>8} "
          f"{'max err':>8} {'I':>3} {'P':>5} {'floor':>6}")
    for fq in QUANTS:
        try:
            data, st = encode_stats(seq, fap_quant=fq)
            base, _ = encode_stats(seq, fap_quant=fq, bounds="max", gaps="hold")
        except fapkit.errors.EncodeError as exc:
            print(f"  {fq:>3}  cannot encode: {exc}")
            continue
        dec = fba.decode_fba(data)
        dec_b = fba.decode_fba(base)
        rms, mx = errors(seq, dec)
        rms_b, mx_b = errors(seq, dec_b)
        assert (rms, mx) == (rms_b, mx_b), "baseline must reconstruct identically"
        r, rb = len(data) * 8 / dur, len(base) * 8 / dur
        rows.append((fq, r, rb))
        # floor: fapkit's bits with the P residuals costing only their empirical (order-0,
        # per-FAP) entropy, i.e. no model learning, over the baseline's. An adaptive
        # frequency-count model cannot code a sequence below that entropy, so for the same
        # symbols no choice of alphabets gets the ratio under this column.
        ent_floor = (len(data) * 8 - st["p_segment_bits"] + st["p_entropy_bits"]) / (len(base) * 8)
        print(f"  {fq:>3} {r:>11.0f} {rb:>13.0f} {r / rb:>6.2f} {rms:>8.1f} {mx:>8d} "
              f"{st['i_planes']:>3} {st['p_planes']:>5} {ent_floor:>6.2f}")
    return rows


def where_bits_go(name, seq, fq):
    data, st = encode_stats(seq, fap_quant=fq)
    total = len(data) * 8
    dur = seq.duration
    learn = st["p_segment_bits"] - st["p_entropy_bits"]
    other = total - (st["i_header_bits"] + st["i_bounds_bits"] + st["i_segment_bits"]
                     + st["p_header_bits"] + st["p_segment_bits"])
    print(f"\nwhere the bits go: {name} at fap_quant {fq}: {total} bits = {total / dur:.0f} bit/s")
    parts = [("I-plane headers (rate, quant, masks)", st["i_header_bits"]),
             ("I-plane new bounds", st["i_bounds_bits"]),
             ("I-plane symbols", st["i_segment_bits"]),
             ("P-plane headers (is_intra, mask, skip)", st["p_header_bits"]),
             ("P residuals: empirical entropy", st["p_entropy_bits"]),
             ("P residuals: model learning (coded - entropy)", learn),
             ("start codes, end code, stuffing", other)]
    for label, b in parts:
        print(f"  {label:<48} {b:>8.0f} bits {100 * b / total:>5.1f} %  {b / dur:>7.0f} bit/s")
    print(f"  {st['p_symbols']} P symbols: {st['p_segment_bits'] / max(st['p_symbols'], 1):.2f} bits each "
          f"(entropy {st['p_entropy_bits'] / max(st['p_symbols'], 1):.2f})")


# --------------------------------------------------------------------------- floor
#: stats entries that make up one I-plane period's bits after its plane start code.
_PERIOD_PARTS = ("i_header_bits", "i_bounds_bits", "i_segment_bits", "p_header_bits",
                 "p_segment_bits")
_FLAG_COMBOS = [(a, b) for a in (False, True) for b in (False, True)]


class _RecordingEncoder(fba.FbaEncoder):
    """The encoder, remembering which new-bound flags its last I-plane sent."""

    def _choose_bounds(self, *a, **kw):
        out = super()._choose_bounds(*a, **kw)
        self.sends = out[4]
        return out


def period_bits(seq, i, j, fq, sends=None):
    """Bits of frames [i, j) coded as one I-plane period with the plain quantiser: from the
    I-plane header to the end of the last P-plane (the stuffing and plane start code in front
    are not counted). ``sends`` forces the four new-bound flags. Returns (bits, flags sent),
    or None when the frames cannot be one period (a mask change, a residual no P bound
    carries) or the forced flags cannot carry the values."""
    sub = seq[i:j]
    # renumber so that the I-plane's skip_frames is what it would be in the whole stream
    off = 0 if i == 0 else int(seq.frame_numbers[i - 1]) + 1
    sub = FapSequence(sub.fps, sub.frame_numbers - off, sub.mask, sub.values, sub.viseme,
                      sub.expression)
    enc = _RecordingEncoder(io.BytesIO(), sub.fps, fap_quant=fq, buffer_frames=len(sub))
    enc._force_sends = sends
    try:
        enc.write_sequence(sub)
        enc.close()
    except fapkit.errors.EncodeError:
        return None
    if enc.stats["i_planes"] != 1:
        return None
    return sum(enc.stats[k] for k in _PERIOD_PARTS), enc.sends


def exact_period_bits(seq, i, j, fq):
    """Least bits of frames [i, j) as one period over all 16 choices of new-bound flags, or
    None. A sent flag sends the tightest bounds; wider sent bounds (which only enlarge the
    alphabets at the same bounds cost) are not tried.

    The I flags change only the bounds bits and the I-plane segment, the P flags only the
    bounds bits and the P-plane segments, so the cost separates: 1 + 3 + 3 encodes."""
    own = period_bits(seq, i, j, fq)
    if own is None:
        return None
    b0, (imx, imn, pmx, pmn) = own
    best = b0
    for k, combos in ((0, [(a, b, pmx, pmn) for a, b in _FLAG_COMBOS if (a, b) != (imx, imn)]),
                      (2, [(imx, imn, a, b) for a, b in _FLAG_COMBOS if (a, b) != (pmx, pmn)])):
        d = 0
        for sends in combos:
            r = period_bits(seq, i, j, fq, sends)
            if r is not None:
                d = min(d, r[0] - b0)
        best += d
    return best


def placement_dp(n, cost):
    """Least stream bits over all I-plane placements, exactly, given ``cost[i][j]`` (bits of
    frames [i, j) as one period after its start code, None if impossible).

    The stream is the 32-bit object start code, then per period the stuffing to the next byte
    (8 - pos % 8 bits, never 0), a 32-bit plane start code and the period's bits, then the
    stuffing and the 32-bit end code. Only the stuffing depends on where a period starts, and
    after a start code the position is byte-aligned, so a period ends at position
    ``cost % 8`` (mod 8) whatever came before: the state is (frame, position mod 8).
    Returns (total bits, [start frame of each period])."""
    inf = float("inf")
    best = np.full((n + 1, 8), inf)
    back = {}
    best[0, 0] = 32
    for j in range(1, n + 1):
        for i in range(j):
            c = cost[i][j]
            if c is None:
                continue
            a2 = c % 8
            for a in range(8):
                v = best[i, a] + (8 - a) + 32 + c
                if v < best[j, a2]:
                    best[j, a2] = v
                    back[j, a2] = (i, a)
    ends = best[n] + (8 - np.arange(8)) + 32
    a = int(np.argmin(ends))
    total = int(ends[a])
    starts, j = [], n
    while j > 0:
        i, a = back[j, a]
        starts.append(i)
        j = i
    return total, starts[::-1]


def encode_placement(seq, fq, starts):
    """Encode ``seq`` with I-planes exactly at ``starts`` (each a block of FbaEncoder)."""
    buf = io.BytesIO()
    enc = fba.FbaEncoder(buf, seq.fps, fap_quant=fq, buffer_frames=len(seq))
    for a, b in zip(starts, starts[1:] + [len(seq)]):
        enc.write_sequence(seq[a:b])
    enc.close()
    assert enc.stats["i_planes"] == len(starts)
    return buf.getvalue()


def floor(name, seq, fq=8):
    """The least bits any conforming placement of I-planes achieves with the plain quantiser
    (same fap_quant, mask, bounds rule), by a dynamic programme over I-plane positions."""
    n = len(seq)
    dur = seq.duration
    t0 = time.perf_counter()
    own = [[None] * (n + 1) for _ in range(n + 1)]
    exact = [[None] * (n + 1) for _ in range(n + 1)]
    for i in range(n):
        for j in range(i + 1, n + 1):
            r = period_bits(seq, i, j, fq)
            own[i][j] = None if r is None else r[0]
            exact[i][j] = exact_period_bits(seq, i, j, fq) if r is not None else None
    secs = time.perf_counter() - t0
    default = len(fba.encode_fba(seq, fap_quant=fq)) * 8
    t_own, starts_own = placement_dp(n, own)
    check = len(encode_placement(seq, fq, starts_own)) * 8
    t_exact, starts_exact = placement_dp(n, exact)
    better = sum(1 for i in range(n) for j in range(i + 1, n + 1)
                 if own[i][j] is not None and exact[i][j] < own[i][j])
    print(f"\nfloor: {name} at fap_quant {fq}, plain quantiser, every placement of I-planes "
          f"({n * (n + 1) // 2} candidate periods, {secs:.0f} s)")
    print(f"  fapkit's encoder (one I-plane)                  {default:>6} bits = {default / dur:>6.0f} bit/s")
    print(f"  best placement, encoder's choice of bound flags {t_own:>6} bits = {t_own / dur:>6.0f} bit/s, "
          f"I-planes at frames {starts_own} (encoded: {check} bits)")
    print(f"  best placement, best of all 16 flag choices     {t_exact:>6} bits = {t_exact / dur:>6.0f} bit/s, "
          f"I-planes at frames {starts_exact}")
    two = min(((32 + 8 + 32 + exact[0][k] + (8 - exact[0][k] % 8) + 32 + exact[k][n]
                + (8 - exact[k][n] % 8) + 32, k) for k in range(1, n)
               if exact[0][k] is not None and exact[k][n] is not None), default=None)
    if two:
        print(f"  cheapest with two I-planes                       {two[0]:>6} bits = "
              f"{two[0] / dur:>6.0f} bit/s, the second at frame {two[1]}")
    print(f"  periods where another flag choice beats the encoder's: {better}")


# --------------------------------------------------------------------------- RD comparison
def rd_points(seq, **kw):
    """(bit/s, RMS FAPU, RMS QP steps, max err, fq) for fap_quant 1..31 (those that encode)."""
    out = []
    for fq in range(1, 32):
        try:
            data = fba.encode_fba(seq, fap_quant=fq, **kw)
        except fapkit.errors.EncodeError:
            continue
        dec = fba.decode_fba(data)
        rms, mx = errors(seq, dec)
        out.append((len(data) * 8 / seq.duration, rms, errors_qp(seq, dec), mx, fq))
    return out


def rd_curve(points, col):
    """The RD curve of ``points``: [(log err, log rate)] sorted by error, keeping a point only
    when it has fewer bits than every point with less or equal error (so a point another beats
    in both error and bits, such as anger.fap's plain fap_quant 10, is not on it)."""
    pts = sorted({(float(p[col]), float(p[0])) for p in points if p[col] > 0})
    out, best = [], np.inf
    for e, r in pts:
        if r < best:
            out.append((np.log(e), np.log(r)))
            best = r
    return np.array(out).reshape(-1, 2)


def log_rate(curves, x):
    """log bit/s at log errors ``x`` (array): each curve interpolated linearly in log-log,
    the least over ``curves`` (a list) where any is defined, nan elsewhere."""
    x = np.atleast_1d(np.asarray(x, float))
    out = np.full(len(x), np.inf)
    for c in curves:
        if len(c) == 0:
            continue
        y = np.interp(x, c[:, 0], c[:, 1])
        y[(x < c[0, 0]) | (x > c[-1, 0])] = np.inf
        out = np.minimum(out, y)
    out[~np.isfinite(out)] = np.nan
    return out


def rate_at(curves, err):
    """bit/s of the best of ``curves`` at RMS ``err``, nan outside their range."""
    return float(np.exp(log_rate(curves, np.log(err))[0]))


def bd_rate(curves_a, curves_b):
    """Mean of log(rate_a / rate_b) over the errors both cover, as a % rate change (each side
    the best of its list of curves at every error)."""
    def span(cs):
        cs = [c for c in cs if len(c)]
        return (min(c[0, 0] for c in cs), max(c[-1, 0] for c in cs)) if cs else (np.inf, -np.inf)
    (la, ha), (lb, hb) = span(curves_a), span(curves_b)
    lo, hi = max(la, lb), min(ha, hb)
    if not hi > lo:
        return np.nan
    x = np.linspace(lo, hi, 200)
    d = log_rate(curves_a, x) - log_rate(curves_b, x)
    d = d[np.isfinite(d)]
    return float(100 * (np.exp(d.mean()) - 1)) if len(d) else np.nan


def rd_compare(streams, plot=None):
    """RD curves of baseline, plain and rdo for each stream; rates at equal error and BD-rates."""
    print("\nrate at equal error (RD curves over fap_quant 1..31; see the module docstring)")
    print(f"  rdo curves: L = {', '.join(f'{x:g}' for x in RDO_LAMBDAS)}; 'rdo best' = at each error "
          "the least rate of plain and the rdo curves")
    print(f"  {'stream':<44} {'err':>4} {'plain/base BD':>14} {'rdo best/base BD':>17} "
          f"{'rdo best/plain BD':>18}")
    curves = {}
    t0 = time.perf_counter()
    for name, seq in streams:
        base = rd_points(seq, bounds="max", gaps="hold")
        plain = rd_points(seq)
        rdo = {lam: rd_points(seq, rdo=lam) for lam in RDO_LAMBDAS}
        curves[name] = (base, plain, rdo)
        for col, label in ((1, "FAPU"), (2, "QP")):
            eb, ep = [rd_curve(base, col)], [rd_curve(plain, col)]
            er = ep + [rd_curve(v, col) for v in rdo.values()]
            print(f"  {name[:44]:<44} {label:>4} {bd_rate(ep, eb):>+13.1f}% {bd_rate(er, eb):>+16.1f}% "
                  f"{bd_rate(er, ep):>+17.1f}%")
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if plot:
        rd_plot(curves, plot)
    return curves


def rd_table(name, curves):
    """Per rdo L: the BD-rate against plain, and the rates at plain's own errors."""
    base, plain, rdo = curves
    print(f"\n  {name}: rdo curves against plain at equal error (BD-rate over the common range)")
    for col, label in ((1, "RMS FAPU"), (2, "RMS QP steps")):
        ep = [rd_curve(plain, col)]
        row = ", ".join(f"L {lam:g}: {bd_rate([rd_curve(pts, col)], ep):+.1f}%" for lam, pts in rdo.items())
        print(f"    {label:<13} {row}")


def anger_rdo_table(name, seq, curves):
    """anger.fap: plain fap_quant 8..12 next to rdo at fap_quant <= 8, with the plain rate
    interpolated at each rdo point's error (equal-error comparison)."""
    dur = seq.duration
    _, plain, _ = curves
    ep = [rd_curve(plain, 1)]
    eq = [rd_curve(plain, 2)]

    def row(label, fq, lam):
        data = fba.encode_fba(seq, fap_quant=fq, rdo=lam)
        dec = fba.decode_fba(data)
        rms, mx = errors(seq, dec)
        rq = errors_qp(seq, dec)
        r = len(data) * 8 / dur
        print(f"  {label:<22} {r:>7.0f} {rms:>8.1f} {mx:>8d} {rq:>8.2f} {rate_at(ep, rms):>11.0f} "
              f"{rate_at(eq, rq):>11.0f}")
        return r

    print(f"\n{name}: plain against rdo (target: under 2000 bit/s at fap_quant <= 8)")
    print(f"  {'':<22} {'bit/s':>7} {'RMS FAPU':>8} {'max':>8} {'RMS QP':>8} "
          f"{'plain@FAPU':>11} {'plain@QP':>11}")
    print("  (plain@...: bit/s of the plain curve interpolated at the same RMS error)")
    for fq in (8, 9, 10, 11, 12):
        row(f"plain fq {fq}", fq, None)
    grid = (0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)
    for lam in grid:
        row(f"rdo fq 8 L {lam:g}", 8, lam)
    best = None
    for fq in range(1, 9):
        for lam in grid:
            r = len(fba.encode_fba(seq, fap_quant=fq, rdo=lam)) * 8 / dur
            if best is None or r < best[0]:
                best = (r, fq, lam)
    print(f"  lowest bit rate at fap_quant <= 8 (L up to {grid[-1]:g}):")
    row(f"rdo fq {best[1]} L {best[2]:g}", best[1], best[2])
    ok = [(fq, lam) for fq in range(1, 9) for lam in grid
          if len(fba.encode_fba(seq, fap_quant=fq, rdo=lam)) * 8 / dur < 2000]
    if ok:
        fq, lam = min(ok, key=lambda t: errors(seq, fba.decode_fba(fba.encode_fba(seq, fap_quant=t[0], rdo=t[1])))[0])
        print("  least RMS FAPU error among those under 2000 bit/s at fap_quant <= 8:")
        row(f"rdo fq {fq} L {lam:g}", fq, lam)


def rd_plot(curves, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    n = len(curves)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4 * rows), squeeze=False)
    for ax, (name, (base, plain, rdo)) in zip(axes.flat, curves.items()):
        for pts, label, style in [(base, "baseline", "k:"), (plain, "plain", "b-")] + \
                [(v, f"rdo {lam:g}", "-") for lam, v in rdo.items()]:
            e = rd_curve(pts, 1)
            ax.plot(np.exp(e[:, 0]), np.exp(e[:, 1]), style, marker=".", label=label, lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(name[:40], fontsize=8)
        ax.set_xlabel("RMS error (FAPU)")
        ax.set_ylabel("bit/s")
        ax.grid(True, which="both", alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"  RD plot written to {path}")


#: The speed section's encoder settings.
SPEED_CONFIGS = (("fap_quant 1", dict(fap_quant=1)), ("fap_quant 8", dict(fap_quant=8)),
                 ("fap_quant 8, i_interval 25", dict(fap_quant=8, i_interval=25)),
                 ("fap_quant 8, rdo 0.02", dict(fap_quant=8, rdo=0.02)),
                 ("fap_quant 8, rdo 0.2", dict(fap_quant=8, rdo=0.2)),
                 ("fap_quant 1, rdo 0.02", dict(fap_quant=1, rdo=0.02)),
                 ("fq 8, i_interval 25, rdo 0.02", dict(fap_quant=8, i_interval=25, rdo=0.02)),
                 ("baseline fap_quant 8", dict(fap_quant=8, bounds="max", gaps="hold")),
                 ("baseline fap_quant 1", dict(fap_quant=1, bounds="max", gaps="hold")))


def speed(repeat=3, n=3000):
    seq = synthetic(n, 30.0, seed=1, hl=False)
    print(f"\nspeed: {n} frames at 30 fps, 66 low-level FAPs (best of {repeat}; 2 shared cores)")
    print(f"  {'config':<29} {'encode f/s':>11} {'decode f/s':>11} {'x real time':>12} {'bit/s':>8}")
    fba.decode_fba(fba.encode_fba(seq[:10]))   # compile / load the numba cache
    for label, kw in SPEED_CONFIGS:
        te, td = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            data = fba.encode_fba(seq, **kw)
            t1 = time.perf_counter()
            fba.decode_fba(data)
            t2 = time.perf_counter()
            te.append(t1 - t0)
            td.append(t2 - t1)
        fe, fd = n / min(te), n / min(td)
        print(f"  {label:<29} {fe:>11.0f} {fd:>11.0f} {min(fe, fd) / 30:>12.0f} "
              f"{len(data) * 8 / seq.duration:>8.0f}")
    # The hot loop compiled vs the same function run by the Python interpreter.
    rng = np.random.default_rng(0)
    sizes = np.full(66, 121)
    k = 66 * 100
    ids = np.tile(np.arange(66), 100).astype(np.int64)
    syms = np.clip(np.rint(rng.normal(60, 3, k)), 0, 120).astype(np.int64)
    res = {}
    for label, fn in (("numba", _arith.encode_segment), ("pure Python", _arith.encode_segment.py_func)):
        md = _arith.Models(sizes)
        buf = np.zeros(k * 4 + 64, np.uint8)
        t0 = time.perf_counter()
        fn(buf, 0, md.freq, md.tree, md.total, md.base, ids, syms)
        res[label] = k / (time.perf_counter() - t0)
    print(f"  arithmetic coder alone: numba {res['numba']:.0f} symbols/s, pure Python "
          f"{res['pure Python']:.0f} symbols/s (x{res['numba'] / res['pure Python']:.0f})")



# --------------------------------------------------------------------------- side by side
# ``--against ROOT``: the speed section for this checkout and another one (e.g. main) at once.
# One worker process per checkout; the timed runs alternate between them config by config, so
# both see the same load on a shared machine, and the best of ``repeat`` is kept for each. The
# time is the worker's CPU time (the codec is single-threaded): wall time on cores shared with
# other jobs varies by 2x from run to run.
_WORKER = """
import runpy, sys
sys.path.insert(0, sys.argv[1])
import fapkit
runpy.run_path(sys.argv[2], run_name="bench_codec_worker")["_speed_worker"](int(sys.argv[3]))
"""


def _speed_worker(n):
    """Serve timed runs on stdin: a config index in, 'encode_s decode_s sha1' out."""
    seq = synthetic(n, 30.0, seed=1, hl=False)
    fba.decode_fba(fba.encode_fba(seq[:10]))   # compile / load the numba cache
    print("ready", os.path.dirname(os.path.dirname(fapkit.__file__)), flush=True)
    for line in sys.stdin:
        kw = SPEED_CONFIGS[int(line)][1]
        t0 = time.process_time()
        data = fba.encode_fba(seq, **kw)
        t1 = time.process_time()
        fba.decode_fba(data)
        t2 = time.process_time()
        print(t1 - t0, t2 - t1, hashlib.sha1(data).hexdigest(), flush=True)


def speed_against(other, repeat=15, n=3000):
    """Encode/decode frames/s of this checkout (A) and ``other`` (B), best of ``repeat``."""
    roots = (os.path.normpath(os.path.join(HERE, "..")), os.path.abspath(other))
    procs = [subprocess.Popen([sys.executable, "-c", _WORKER, root, os.path.abspath(__file__), str(n)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, PYTHONWARNINGS="ignore")) for root in roots]
    try:
        loaded = [p.stdout.readline().split(None, 1)[1].strip() for p in procs]
        print(f"\nspeed side by side: {n} frames at 30 fps, 66 low-level FAPs, best of {repeat} "
              f"alternating runs, frames per second of process CPU time (on shared cores wall "
              f"time mostly measures the neighbours)\n  A = {loaded[0]}\n  B = {loaded[1]}")
        print(f"  {'config':<29} {'enc A':>7} {'enc B':>7} {'A/B':>5} {'dec A':>7} {'dec B':>7} "
              f"{'A/B':>5}  bytes")
        for k, (label, _) in enumerate(SPEED_CONFIGS):
            best = [[np.inf, np.inf], [np.inf, np.inf]]
            digests = set()
            for r in range(repeat):
                order = (0, 1) if r % 2 == 0 else (1, 0)
                for i in order:
                    procs[i].stdin.write(f"{k}\n")
                    procs[i].stdin.flush()
                    te, td, digest = procs[i].stdout.readline().split()
                    best[i] = [min(best[i][0], float(te)), min(best[i][1], float(td))]
                    digests.add(digest)
            (ea, da), (eb, db) = (n / best[0][0], n / best[0][1]), (n / best[1][0], n / best[1][1])
            print(f"  {label:<29} {ea:>7.0f} {eb:>7.0f} {ea / eb:>5.2f} {da:>7.0f} {db:>7.0f} "
                  f"{da / db:>5.2f}  {'same' if len(digests) == 1 else 'DIFFER'}")
    finally:
        for p in procs:
            p.stdin.close()
            p.wait()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default=DEFAULT_CORPUS)
    ap.add_argument("--quick", action="store_true", help="skip the speed section")
    ap.add_argument("--floor", action="store_true",
                    help="also the I-plane placement floor for anger.fap at fap_quant 8 (slow)")
    ap.add_argument("--no-rd", action="store_true", help="skip the rate-distortion comparison")
    ap.add_argument("--plot", metavar="FILE.png", help="write the RD curves (needs matplotlib)")
    ap.add_argument("--against", metavar="ROOT",
                    help="only the speed section, side by side with the checkout at ROOT")
    ap.add_argument("--repeat", type=int, default=15, help="runs per config with --against")
    args = ap.parse_args(argv)
    if args.against:
        speed_against(args.against, args.repeat)
        return
    warnings.simplefilter("ignore", fapkit.FapkitWarning)
    all_rows = []
    anger = None
    streams = []
    for path in sorted(glob.glob(os.path.join(args.corpus, "*.fap"))):
        seq = fapkit.read(path)
        name = os.path.basename(path)
        if "anger" in name and "xface" in name:
            anger = (name, seq)
        if len(seq) < 2:
            print(f"\n{name}: {len(seq)} frame(s), skipped")
            continue
        rows = rate_table(name, seq, os.path.getsize(path))
        all_rows += rows
        if rows:
            streams.append((name, seq))
    for seed, (n, fps) in enumerate(((300, 30.0), (750, 25.0))):
        name = f"synthetic 68-FAP #{seed} ({n} frames)"
        seq = synthetic(n, fps, seed)
        all_rows += rate_table(name, seq)
        streams.append((name, seq))
    if all_rows:
        ratios = np.array([r / b for _, r, b in all_rows])
        print(f"\nfapkit / baseline bit rate over all streams and quantisers: median {np.median(ratios):.2f}, "
              f"worst {ratios.max():.2f} (target <= 0.70)")
    if anger:
        for fq in (8, 16):
            where_bits_go(anger[0], anger[1], fq)
        print("  anger.fap bit/s by fap_quant:",
              ", ".join(f"{fq}: {len(fba.encode_fba(anger[1], fap_quant=fq)) * 8 / anger[1].duration:.0f}"
                        for fq in range(1, 17)))
    if not args.no_rd:
        curves = rd_compare(streams, args.plot)
        for name, c in curves.items():
            rd_table(name, c)
        if anger:
            anger_rdo_table(anger[0], anger[1], curves[anger[0]])
    if args.floor and anger:
        floor(anger[0], anger[1], 8)
    if not args.quick:
        speed()


if __name__ == "__main__":
    main()
