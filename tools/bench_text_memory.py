"""Peak memory of reading a large text ``.fap`` file, as a multiple of the arrays it yields.

A file like speech2fap's output (FAPs 3, 6, 7, 12, 13 and the viseme, one mask for the whole
file) is generated once; each tree then reads it in a fresh process, which reports its peak
resident memory (VmHWM) after ``import fapkit`` and after the read. The table gives the
read's growth (peak minus the import's) and its ratio to the bytes of the final arrays
(frame numbers, mask, values, viseme and expression fields).

    python tools/bench_text_memory.py                          # this tree, 1.18 M frames
    python tools/bench_text_memory.py --tree /work/main --tree . --frames 1180000

A tree is put first on PYTHONPATH, so its code runs whatever is installed.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Peak resident memory from /proc (VmHWM, bytes): ru_maxrss survives exec on Linux, so a child
# would report its parent's peak.
CHILD = """
import sys, time, warnings
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
import fapkit
base = hwm()
t = time.perf_counter()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    seq = fapkit.read(sys.argv[1])
t = time.perf_counter() - t
peak = hwm()
arrays = sum(a.nbytes for a in (seq.frame_numbers, seq.mask, seq.values, seq.viseme, seq.expression))
print(len(seq), base * 1024, peak * 1024, arrays, t)
"""


def make_file(path: Path, frames: int) -> None:
    """A speech2fap-like stream: 5 mouth FAPs and the viseme on every frame."""
    sys.path.insert(0, str(REPO))
    import numpy as np

    import fapkit
    t = np.arange(frames)
    tracks = {name: (300 * np.sin(t / (4 + k))).astype(np.int64)
              for k, name in enumerate(("open_jaw", "lower_t_midlip", "raise_b_midlip",
                                        "stretch_l_cornerlip", "stretch_r_cornerlip"))}
    viseme = np.zeros((frames, 4), np.int64)
    viseme[:, 0] = t % 15
    viseme[:, 2] = 63
    seq = fapkit.FapSequence.from_tracks(tracks, fps=30, viseme=viseme, name="bench")
    fapkit.write(seq, path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", action="append", help="fapkit source tree (repeatable; default: this one)")
    ap.add_argument("--frames", type=int, default=1_180_000)
    ap.add_argument("--file", help="read this .fap instead of generating one")
    ap.add_argument("--make", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make:
        make_file(Path(args.make), args.frames)
        return 0
    trees = [Path(t).resolve() for t in (args.tree or [str(REPO)])]
    tmp = Path(tempfile.mkdtemp(prefix="bench_text_memory_"))
    path = Path(args.file) if args.file else tmp / "big.fap"
    if not args.file:
        # in a child, so that this process stays small (its children inherit nothing)
        subprocess.run([sys.executable, __file__, "--make", str(path), "--frames",
                        str(args.frames)], check=True)
    size = path.stat().st_size
    print(f"file {path.name}: {size / 1e6:.1f} MB")
    print(f"{'tree':40s} {'frames':>9s} {'arrays MB':>10s} {'growth MB':>10s} {'x arrays':>9s} "
          f"{'peak MB':>8s} {'s':>6s}")
    for tree in trees:
        env = dict(os.environ, PYTHONPATH=str(tree))
        out = subprocess.run([sys.executable, "-c", CHILD, str(path)], env=env, cwd=tmp,
                             capture_output=True, text=True)
        if out.returncode:
            print(f"{str(tree):40s} failed: {out.stderr.strip().splitlines()[-1:]}")
            continue
        n, base, peak, arrays, secs = out.stdout.split()
        n, base, peak, arrays, secs = int(n), int(base), int(peak), int(arrays), float(secs)
        print(f"{str(tree):40s} {n:9d} {arrays / 1e6:10.1f} {(peak - base) / 1e6:10.1f} "
              f"{(peak - base) / arrays:9.2f} {peak / 1e6:8.1f} {secs:6.1f}")
    if not args.file:
        path.unlink()
    return 0


if __name__ == "__main__":
    sys.exit(main())
