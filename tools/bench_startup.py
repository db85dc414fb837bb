"""Start-up time of the ``fapkit`` command, as a ratio to ``python -c pass`` in the same run.

Each command runs as a fresh process (as a user runs it), several times, interleaved with the
``python -c pass`` baseline and with the other trees, so that a noisy or drifting machine slows
all of them alike; the table gives the minimum and the median wall time, and the median's ratio
to the baseline's median.

    python tools/bench_startup.py                       # this tree
    python tools/bench_startup.py --tree /work/main --tree .   # two trees side by side

A tree is put first on PYTHONPATH, so its code runs whatever is installed. Commands: ``import
fapkit``, ``fapkit --help`` and ``fapkit info FILE`` (FILE: a small text stream, by default
tests/data/fap_text/canonical.fap of this repository).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: What the ``fapkit`` console script runs (pyproject.toml's entry point).
ENTRY = "import sys; from fapkit.cli.main import main; sys.exit(main({argv!r}))"


def _commands(small: Path) -> list:
    return [("import fapkit", "import fapkit"),
            ("fapkit --help", ENTRY.format(argv=["--help"])),
            (f"fapkit info {small.name}", ENTRY.format(argv=["info", str(small)]))]


#: The children run here: ``python -c`` puts its working folder first on sys.path, and a folder
#: holding a fapkit tree would shadow the tree being timed.
NEUTRAL = tempfile.mkdtemp(prefix="bench_startup_")


def _run_once(code: str, tree: str | None) -> float:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if tree is not None:
        env["PYTHONPATH"] = tree
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], env=env, cwd=NEUTRAL,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{code!r} in {tree}: exit {proc.returncode}: {proc.stderr.decode()[-500:]}")
    return elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", action="append", metavar="DIR",
                    help="a fapkit source tree to time (repeatable; default: this one)")
    ap.add_argument("--repeat", type=int, default=15, help="runs of each command (default 15)")
    ap.add_argument("--input", type=Path, default=REPO / "tests" / "data" / "fap_text" / "canonical.fap",
                    help="the stream for 'fapkit info'")
    args = ap.parse_args(argv)
    trees = [str(Path(t).resolve()) for t in (args.tree or [str(REPO)])]
    args.input = args.input.resolve()
    cases = [("python -c pass", "pass", None)]
    cases += [(label, code, tree) for tree in trees for label, code in _commands(args.input)]

    for _, code, tree in cases:      # warm the file cache and the byte-code caches
        _run_once(code, tree)
    times = {i: [] for i in range(len(cases))}
    for _ in range(args.repeat):     # round robin: drift and noise hit every case alike
        for i, (_, code, tree) in enumerate(cases):
            times[i].append(_run_once(code, tree))

    base = statistics.median(times[0])
    print(f"python {sys.version.split()[0]} ({sys.executable}), {os.cpu_count()} cpus, "
          f"{args.repeat} runs each, interleaved; input {args.input}")
    print(f"{'tree':<28} {'command':<28} {'min s':>7} {'median s':>9} {'x pass':>7}")
    for i, (label, _, tree) in enumerate(cases):
        t = times[i]
        name = "-" if tree is None else (tree if len(tree) <= 28 else "..." + tree[-25:])
        print(f"{name:<28} {label:<28} {min(t):7.3f} {statistics.median(t):9.3f} "
              f"{statistics.median(t) / base:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
