"""Benchmark of the text .fap codec: read and write of a large stream, in frames per second.

Usage::

    python tools/bench_text.py [--frames 100000] [--repeat 3]

Two streams: (1) every low-level FAP (3..68) in every frame, seeded random values in each
FAP's default I-range, 0-based frame numbers, one mask for the whole file; (2) the same values
with a random mask per frame (FAP 1 and 2 included), which defeats the one-mask shortcuts.
Both are written in the canonical form. fapkit's numpy codec is timed
side by side, in the same run, with a baseline kept in this script: a straightforward
line-by-line pure-Python reader and writer of the same canonical form. The table prints the
best of ``--repeat`` runs for each and the ratio fapkit/baseline. The target (issue 2) is
>= 20,000 frames/s for both read and write on one core.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fapkit import spec  # noqa: E402
from fapkit.io.fap_text import decode_fap_text, encode_fap_text  # noqa: E402
from fapkit.stream import FapSequence  # noqa: E402

TARGET_FPS = 20000


def make_stream(n: int, seed: int = 0, irregular: bool = False, high_level: bool = False) -> FapSequence:
    """n frames x all 66 low-level FAPs, values uniform in each FAP's default I-range (FAPU).

    ``irregular``: every frame gets its own random mask (each of the 68 FAPs, FAP 1 and 2
    included, sent with probability 0.7), which defeats the one-mask fast path.
    ``high_level``: one mask with all 68 FAPs, FAP 1 (4 numbers) and FAP 2 (6) in every frame.
    """
    rng = np.random.default_rng(seed)
    lo = np.array([f.i_range_fapu[0] if not f.is_high_level else 0 for f in spec.faps()])
    hi = np.array([f.i_range_fapu[1] if not f.is_high_level else 0 for f in spec.faps()])
    values = rng.integers(lo, hi + 1, size=(n, spec.NUM_FAPS))
    if not irregular and not high_level:
        return FapSequence.from_arrays(values, fps=25, name="bench")
    mask = rng.random((n, spec.NUM_FAPS)) < 0.7 if irregular else np.ones((n, spec.NUM_FAPS), bool)
    vis = rng.integers(0, spec.NUM_VISEMES, size=(n, 4))
    expr = rng.integers(0, spec.NUM_EXPRESSIONS, size=(n, 6))
    return FapSequence(25, np.arange(n), mask, values, vis, expr, name="bench")


# ------------------------------------------------------------------ baseline (pure Python)
def baseline_encode(seq: FapSequence) -> bytes:
    """Line by line, value by value: what a first implementation would do."""
    out = [f"2.1 {seq.name} {int(seq.fps)} {len(seq)}"]
    for i in range(len(seq)):
        mask = seq.mask[i].tolist()
        vals = seq.values[i].tolist()
        out.append(" ".join("1" if m else "0" for m in mask))
        tokens = [str(int(seq.frame_numbers[i]))]
        for k in range(spec.NUM_FAPS):
            if mask[k]:
                if k == 0:
                    tokens += [str(v) for v in seq.viseme[i].tolist()]
                elif k == 1:
                    tokens += [str(v) for v in seq.expression[i].tolist()]
                else:
                    tokens.append(str(vals[k]))
        out.append(" ".join(tokens))
    return ("\n".join(out) + "\n").encode()


def baseline_decode(data: bytes) -> FapSequence:
    lines = data.decode().split("\n")
    header = lines[0].split()
    fps = float(header[-2])
    rows = [ln for ln in lines[1:] if ln.strip()]
    n = len(rows) // 2
    fn = np.zeros(n, np.int64)
    mask = np.zeros((n, spec.NUM_FAPS), bool)
    values = np.zeros((n, spec.NUM_FAPS), np.int32)
    vis = np.zeros((n, 4), np.int32)
    expr = np.zeros((n, 6), np.int32)
    for i in range(n):
        flags = [t == "1" for t in rows[2 * i].split()[:spec.NUM_FAPS]]
        tokens = [int(t) for t in rows[2 * i + 1].split()]
        fn[i] = tokens[0]
        p = 1
        for k in range(spec.NUM_FAPS):
            if not flags[k]:
                continue
            mask[i, k] = True
            if k == 0:
                vis[i] = tokens[p:p + 4]
                p += 4
            elif k == 1:
                expr[i] = tokens[p:p + 6]
                p += 6
            else:
                values[i, k] = tokens[p]
                p += 1
    return FapSequence(fps, fn, mask, values, vis, expr, name=header[1])


def best_of(fn, repeat: int) -> tuple:
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100000, help="frames in the stream (100000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each, best is kept (3)")
    args = ap.parse_args(argv)
    n = args.frames
    print(f"text .fap codec, {n} frames, best of {args.repeat}; cpu count {os.cpu_count()} "
          "(shared machine: compare within a run)")
    print(f"{'stream':<22} {'op':<6} {'fapkit s':>9} {'frames/s':>10} {'baseline s':>11} "
          f"{'frames/s':>10} {'ratio':>6} {'target':>7}")
    for label, irregular, high in (("all 66 FAPs, one mask", False, False),
                                   ("all 68 FAPs, one mask", False, True),
                                   ("random mask per frame", True, False)):
        seq = make_stream(n, irregular=irregular, high_level=high)
        t_enc, data = best_of(lambda: encode_fap_text(seq), args.repeat)
        t_dec, back = best_of(lambda: decode_fap_text(data, source="bench"), args.repeat)
        b_enc, bdata = best_of(lambda: baseline_encode(seq), args.repeat)
        b_dec, bback = best_of(lambda: baseline_decode(bdata), args.repeat)
        assert data == bdata, "fapkit and the baseline write different bytes"
        assert back == seq and bback == seq, "a read-back differs from the stream"
        for what, t, b in (("write", t_enc, b_enc), ("read", t_dec, b_dec)):
            ok = "ok" if n / t >= TARGET_FPS else "MISSED"
            print(f"{label:<22} {what:<6} {t:>9.3f} {n / t:>10.0f} {b:>11.3f} {n / b:>10.0f} "
                  f"{b / t:>5.1f}x {ok:>7}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
