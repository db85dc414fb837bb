"""Benchmark of the binary FBA codec (fapkit/io/fba.py): bit rates, errors, speed.

For every stream in ../shared/fap_corpus/*.fap (read with fapkit.read) and for synthetic
68-FAP streams, prints per fap_quant 1, 2, 4, 8, 16, 31:

* bit/s of fapkit's encoder (tight bounds from the data, I-planes only where needed, gaps
  as skip_frames),
* bit/s of the baseline configuration of the same encoder that behaves like the only other
  known encoder (visage): one I-plane, bounds always +-1860 (sent), gaps filled by held
  frames instead of skip_frames; both reconstruct identically, so the error is equal,
* their ratio, the RMS and max reconstruction error (FAPU; AU for rotations) over the
  masked low-level values, and the text .fap file's size as bit/s.

Then where the bits go for Xface anger.fap, and encode/decode speed in frames/s for a 30 fps
stream with all 66 low-level FAPs (target >= 3000 frames/s each, i.e. 100x real time),
side by side with the pure-Python run of the same arithmetic-coder loop (numba's py_func).

Usage: python tools/bench_codec.py [--corpus DIR] [--quick]
"""
from __future__ import annotations

import argparse
import glob
import io
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import fapkit  # noqa: E402
from fapkit import FapSequence, spec  # noqa: E402
from fapkit.io import _arith, fba  # noqa: E402

QUANTS = (1, 2, 4, 8, 16, 31)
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
          f"{'max err':>8} {'I':>3} {'P':>5}")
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
        print(f"  {fq:>3} {r:>11.0f} {rb:>13.0f} {r / rb:>6.2f} {rms:>8.1f} {mx:>8d} "
              f"{st['i_planes']:>3} {st['p_planes']:>5}")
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


def speed(repeat=3, n=3000):
    seq = synthetic(n, 30.0, seed=1, hl=False)
    print(f"\nspeed: {n} frames at 30 fps, 66 low-level FAPs (best of {repeat}; 2 shared cores)")
    print(f"  {'config':<26} {'encode f/s':>11} {'decode f/s':>11} {'x real time':>12} {'bit/s':>8}")
    fba.decode_fba(fba.encode_fba(seq[:10]))   # compile / load the numba cache
    for label, kw in (("fap_quant 1", dict(fap_quant=1)), ("fap_quant 8", dict(fap_quant=8)),
                      ("fap_quant 8, i_interval 25", dict(fap_quant=8, i_interval=25)),
                      ("baseline fap_quant 8", dict(fap_quant=8, bounds="max", gaps="hold")),
                      ("baseline fap_quant 1", dict(fap_quant=1, bounds="max", gaps="hold"))):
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
        print(f"  {label:<26} {fe:>11.0f} {fd:>11.0f} {min(fe, fd) / 30:>12.0f} "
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default=DEFAULT_CORPUS)
    ap.add_argument("--quick", action="store_true", help="skip the speed section")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", fapkit.FapkitWarning)
    all_rows = []
    anger = None
    for path in sorted(glob.glob(os.path.join(args.corpus, "*.fap"))):
        seq = fapkit.read(path)
        name = os.path.basename(path)
        if "anger" in name and "xface" in name:
            anger = (name, seq)
        if len(seq) < 2:
            print(f"\n{name}: {len(seq)} frame(s), skipped")
            continue
        all_rows += rate_table(name, seq, os.path.getsize(path))
    for seed, (n, fps) in enumerate(((300, 30.0), (750, 25.0))):
        all_rows += rate_table(f"synthetic 68-FAP #{seed} ({n} frames)", synthetic(n, fps, seed))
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
    if not args.quick:
        speed()


if __name__ == "__main__":
    main()
