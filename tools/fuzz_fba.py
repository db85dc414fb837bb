"""Fuzz the FBA decoder: mutated and truncated streams must end in a fapkit error or decode.

Two modes:

* ``python tools/fuzz_fba.py --random N`` (no extra package): N inputs made from a seed
  corpus of fapkit-encoded streams by bit flips, byte overwrites, insertions, deletions,
  splices and truncation, with a seeded generator. Prints how many inputs ran, how many
  decoded, how many raised which fapkit error, and the slowest input's time per input byte.
* ``python tools/fuzz_fba.py --atheris [libFuzzer args]``: the same check as an atheris
  harness (``pip install atheris``; optional, not a fapkit dependency).

Anything other than a FapkitError (or a fapkit warning) is a bug: the input is written to
``fuzz-crash-<n>.fba`` and the traceback printed.
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import time
import traceback
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from fapkit import FapSequence  # noqa: E402
from fapkit.errors import FapkitError  # noqa: E402
from fapkit.io import fba  # noqa: E402


def seed_corpus():
    rng = np.random.default_rng(1)
    out = []
    for fq, n, hl in ((0, 20, True), (1, 40, False), (4, 30, True), (31, 25, True)):
        mask = np.repeat((rng.random(68) < 0.5)[None], n, 0)
        mask[:, :2] = hl
        mask[n // 2:, 10] = ~mask[n // 2:, 10]   # a mask change: a second I-plane
        top = 1800 if fq == 0 else 3000
        vals = np.clip(np.cumsum(rng.normal(0, 60, (n, 68)), 0), -top, top)
        vis = np.stack([rng.integers(0, 15, n), rng.integers(0, 15, n), rng.integers(0, 64, n),
                        rng.integers(0, 2, n)], 1)
        exp = np.stack([rng.integers(0, 7, n), rng.integers(0, 64, n), rng.integers(0, 7, n),
                        rng.integers(0, 64, n), rng.integers(0, 2, n), rng.integers(0, 2, n)], 1)
        fn = np.cumsum(rng.integers(1, 3, n))
        seq = FapSequence(25, fn, mask, vals, vis, exp)
        out.append(fba.encode_fba(seq, fap_quant=fq, i_interval=8, time_code=True))
    return out


def check(data: bytes):
    """Decode; return the outcome name. Raises for anything that is not a fapkit error."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fba.decode_fba(data)
            return "decoded"
        except FapkitError as exc:
            return type(exc).__name__


def mutate(rng, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = rng.integers(6)
        if not b:
            break
        i = int(rng.integers(len(b)))
        if op == 0:
            b[i] ^= 1 << int(rng.integers(8))
        elif op == 1:
            b[i] = int(rng.integers(256))
        elif op == 2:
            b[i:i] = rng.integers(0, 256, int(rng.integers(1, 8))).astype(np.uint8).tobytes()
        elif op == 3:
            del b[i:i + int(rng.integers(1, 8))]
        elif op == 4:
            j = int(rng.integers(len(b)))
            b[i:i + 8] = b[j:j + 8]
        else:
            del b[i:]
    return bytes(b)


def random_mode(n: int, seed: int) -> int:
    rng = np.random.default_rng(seed)
    corpus = seed_corpus()
    outcomes = collections.Counter()
    slowest = (0.0, 0)
    bad = 0
    t0 = time.perf_counter()
    for k in range(n):
        data = mutate(rng, corpus[k % len(corpus)])
        t = time.perf_counter()
        try:
            outcomes[check(data)] += 1
        except Exception:  # noqa: BLE001 - the point of the tool
            bad += 1
            name = f"fuzz-crash-{bad}.fba"
            with open(name, "wb") as f:
                f.write(data)
            print(f"NOT A FAPKIT ERROR (input saved as {name}):")
            traceback.print_exc()
        dt = time.perf_counter() - t
        per_byte = dt / max(len(data), 1)
        if per_byte > slowest[0]:
            slowest = (per_byte, len(data))
    total = time.perf_counter() - t0
    print(f"{n} inputs in {total:.1f} s; outcomes: {dict(outcomes)}; non-fapkit exceptions: {bad}")
    print(f"slowest input: {slowest[0] * 1e6:.1f} us per byte ({slowest[1]} bytes)")
    return 1 if bad else 0


def atheris_mode(argv) -> int:
    try:
        import atheris
    except ImportError:
        print("atheris is not installed: pip install atheris (or use --random N)", file=sys.stderr)
        return 2

    import tempfile

    def one(data: bytes):
        check(data)

    argv = list(argv)
    if not any(not a.startswith("-") for a in argv):
        # No corpus folder given: start from fapkit's own streams, so libFuzzer mutates real
        # planes instead of guessing the start code.
        folder = tempfile.mkdtemp(prefix="fuzz-fba-corpus-")
        for i, data in enumerate(seed_corpus()):
            with open(os.path.join(folder, f"seed{i}.fba"), "wb") as f:
                f.write(data)
        argv.append(folder)
        print(f"corpus: {folder} ({len(seed_corpus())} seed streams)", file=sys.stderr)
    # Coverage feedback for the Python parts of the decoder. Only the fba package's own
    # functions and methods are instrumented: instrumenting numba-compiled functions breaks
    # their compilation.
    import types

    from fapkit.io.fba import _decode, _plan, _syntax
    mods = (_decode, _plan, _syntax)
    own = {m.__name__ for m in mods}
    done = {}   # function -> instrumented, so a name imported into another module gets it too
    for mod in mods:
        for name, obj in list(vars(mod).items()):
            if isinstance(obj, types.FunctionType) and obj.__module__ in own:
                done.setdefault(obj, atheris.instrument_func(obj))
                setattr(mod, name, done[obj])
            elif isinstance(obj, type) and obj.__module__ == mod.__name__:
                for attr, fn in list(vars(obj).items()):
                    if isinstance(fn, types.FunctionType):
                        setattr(obj, attr, atheris.instrument_func(fn))
    atheris.Setup([sys.argv[0]] + argv, one)
    atheris.Fuzz()
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, metavar="N", help="run N random mutations")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--atheris", action="store_true", help="run as an atheris harness")
    args, rest = ap.parse_known_args(argv)
    if args.atheris:
        return atheris_mode(rest)
    return random_mode(args.random or 10000, args.seed)


if __name__ == "__main__":
    sys.exit(main())
