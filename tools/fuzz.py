"""Fuzz every reader through ``fapkit.read`` (content detection): each input must decode or end
in a fapkit error, within a time and a memory-growth limit.

Inputs are made from seeds (fapkit-encoded ``.fba`` streams at every fap_quant, long
skip_frames runs, many empty planes, trailing data, the corpus streams of
``../shared/fap_corpus`` as text and as ``.fba``, its ``.fdp`` files) by bit flips, byte
overwrites, insertions, deletions, splices, truncation, repeated slices and appended data,
with a seeded generator. An input detected as a face file (``.fdp``) is also read by
``fapkit.io.fdp.read_fdp``.

Inputs run in batches in a worker subprocess: per input a timer (``--time-limit``), and the
growth of the peak resident memory (``VmHWM``, reset per input through
``/proc/self/clear_refs``) against ``--mem-limit``; the worker's address space is capped
(RLIMIT_AS) so a runaway input meets MemoryError instead of the machine's limit, and the parent
kills a worker that stops answering. Anything other than a FapkitError (or a fapkit warning),
a timeout or a memory overrun is a failure: the input is saved to ``--out`` and the run exits 1.

    python tools/fuzz.py --inputs 400 --seed 0      # the test suite's run (tests/io/test_fuzz_gate.py)
    python tools/fuzz.py --long 3600                 # random inputs for an hour
    python tools/fuzz.py --atheris [libFuzzer args]  # coverage-guided (pip install atheris)

Prints the number of inputs, the outcomes, and the slowest and the most memory-hungry input
per byte.
"""
from __future__ import annotations

import argparse
import collections
import io
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
CORPUS = os.path.join(ROOT, "..", "..", "shared", "fap_corpus")
if not os.path.isdir(CORPUS):
    CORPUS = "/work/shared/fap_corpus"

#: Largest input the mutations make (the targets: inputs up to 1 MB).
MAX_INPUT = 1 << 20
#: The smallest input the per-byte statistics count.
PER_BYTE_FROM = 1024
#: Seeds above this size are mutated only now and then (each takes seconds to decode).
BIG_SEED = 1 << 16


# --------------------------------------------------------------------------- seeds
def _fba_seeds():
    from fapkit import FapSequence
    from fapkit.io import fba

    rng = np.random.default_rng(1)
    out = []
    for fq in range(fba.MAX_FAP_QUANT + 1):   # every fap_quant
        n = int(rng.integers(8, 30))
        mask = np.repeat((rng.random(68) < 0.5)[None], n, 0)
        mask[:, :2] = bool(fq % 2)
        mask[n // 2:, 10] = ~mask[n // 2:, 10]   # a mask change: a second I-plane
        top = 1800 if fq == 0 else 3000
        vals = np.clip(np.cumsum(rng.normal(0, 60, (n, 68)), 0), -top, top)
        vis = np.stack([rng.integers(0, 15, n), rng.integers(0, 15, n), rng.integers(0, 64, n),
                        rng.integers(0, 2, n)], 1)
        exp = np.stack([rng.integers(0, 7, n), rng.integers(0, 64, n), rng.integers(0, 7, n),
                        rng.integers(0, 64, n), rng.integers(0, 2, n), rng.integers(0, 2, n)], 1)
        fn = np.cumsum(rng.integers(1, 3, n))
        seq = FapSequence(25, fn, mask, vals, vis, exp)
        out.append((f"fap_quant{fq}.fba", fba.encode_fba(seq, fap_quant=fq, i_interval=8,
                                                       time_code=bool(fq % 3))))
    # long skip runs: a gap of 10 million frames is 0.33 MB of 4-bit pieces
    seq = FapSequence.from_tracks({"open_jaw": [1, 2, 3, 4]}, 25,
                                  frame_numbers=[0, 1, 10_000_000, 10_000_001])
    out.append(("skip_run.fba", fba.encode_fba(seq, fap_quant=1)))
    # many empty planes: an I-plane with an empty mask, then 4-bit P-planes
    # (two a byte, 0x22: spliced into a short stream's run, the same bytes the encoder makes)
    seq = FapSequence(25, np.arange(10), np.zeros((10, 68), bool), np.zeros((10, 68)))
    data = fba.encode_fba(seq, fap_quant=1)
    i, j = data.index(b"\x22\x22"), data.index(b"\x7f\x00\x00\x01\xb1")
    out.append(("empty_planes.fba", data[:i] + b"\x22" * 100_000 + data[j:]))
    # trailing data after the end code
    out.append(("trailing.fba", out[1][1] + bytes(MAX_INPUT - len(out[1][1]))))
    return out


def _corpus_seeds():
    from fapkit.errors import FapkitError
    from fapkit.io import fba, read

    out = []
    if not os.path.isdir(CORPUS):
        return out
    for name in sorted(os.listdir(CORPUS)):
        if not name.endswith((".fap", ".fdp")):
            continue
        with open(os.path.join(CORPUS, name), "rb") as f:
            data = f.read()
        out.append((name, data))
        if name.endswith(".fap"):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    out.append((name + ".fba", fba.encode_fba(read(io.BytesIO(data)))))
            except FapkitError:
                pass
    return out


def seeds():
    """``[(name, bytes)]``: the seed inputs, small ones first."""
    return sorted(_fba_seeds() + _corpus_seeds(), key=lambda s: len(s[1]))


# --------------------------------------------------------------------------- mutations
def mutate(rng, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(8))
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
        elif op == 5:
            del b[i:]
        elif op == 6:   # a slice repeated: long runs of planes, lines, skip pieces
            piece = bytes(b[i:i + int(rng.integers(1, 64))])
            k = int(rng.integers(2, max(3, (MAX_INPUT - len(b)) // max(len(piece), 1) // 4 + 3)))
            b[i:i] = piece * k
        else:           # data appended
            b += bytes([int(rng.integers(256))]) * int(rng.integers(1, 1 << 16))
    return bytes(b[:MAX_INPUT])


def schedule(rng, seed_list, n):
    """``n`` (name, bytes) inputs: every seed as it is, then mutations."""
    small = [s for s in seed_list if len(s[1]) <= BIG_SEED]
    big = [s for s in seed_list if len(s[1]) > BIG_SEED]
    for k in range(n):
        if k < len(seed_list):
            yield seed_list[k]
            continue
        pool = big if big and k % 50 == 0 else small
        name, data = pool[int(rng.integers(len(pool)))]
        yield f"{name}~{k}", mutate(rng, data)


# --------------------------------------------------------------------------- the check
def check(data: bytes) -> str:
    """Read ``data`` as fapkit would read a file: the outcome's name. Raises for anything
    that is not a fapkit error."""
    import fapkit
    from fapkit.errors import FapkitError, UnknownFormatError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fapkit.read(io.BytesIO(data))
            return "read"
        except UnknownFormatError as exc:
            if getattr(exc, "file_kind", None) != "face":
                return type(exc).__name__
        except FapkitError as exc:
            return type(exc).__name__
        from fapkit.io.fdp import read_fdp
        try:
            read_fdp(io.BytesIO(data))
            return "read fdp"
        except FapkitError as exc:
            return "fdp " + type(exc).__name__


def _status_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


class _Timeout(BaseException):
    pass


def worker(batch_file: str, time_limit: float, mem_limit_mb: float) -> int:
    """Run the inputs of ``batch_file`` (JSON list of paths); one JSON line per input."""
    # import every reader (and load the compiled coder) before the first measurement
    from fapkit import FapSequence
    from fapkit.io import fap_text, fba
    tiny = FapSequence.from_tracks({"open_jaw": [1, 2]}, 25)
    for data in (b"", fba.encode_fba(tiny), fap_text.encode_fap_text(tiny),
                 b'<?xml version="1.0"?><FDP></FDP>'):
        check(data)
    headroom = int(max(2 * mem_limit_mb, 1024) * 2 ** 20)
    vm = _status_kb("VmSize") * 1024
    resource.setrlimit(resource.RLIMIT_AS, (vm + headroom, vm + headroom))

    def alarm(signum, frame):
        raise _Timeout()

    signal.signal(signal.SIGALRM, alarm)
    with open(batch_file) as f:
        paths = json.load(f)
    for path in paths:
        with open(path, "rb") as f:
            data = f.read()
        print(json.dumps({"start": path}), flush=True)
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")          # resets VmHWM to the current RSS
        except OSError:
            pass
        rss0 = _status_kb("VmRSS")
        t, cpu = time.perf_counter(), time.process_time()
        outcome, detail = None, None
        signal.setitimer(signal.ITIMER_REAL, time_limit)
        try:
            outcome = check(data)
        except _Timeout:
            outcome = "TIMEOUT"
        except MemoryError:
            outcome = "MEMORY"
        except Exception:  # noqa: BLE001 - the point of the tool
            outcome, detail = "NOT A FAPKIT ERROR", traceback.format_exc()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        dt, cpu = time.perf_counter() - t, time.process_time() - cpu
        grow = max(_status_kb("VmHWM") - rss0, 0) * 1024
        print(json.dumps({"path": path, "outcome": outcome, "seconds": dt, "cpu": cpu, "grow": grow,
                          "detail": detail}), flush=True)
    return 0


# --------------------------------------------------------------------------- the driver
def run(inputs, time_limit, mem_limit_mb, out_dir, batch=200, log=print) -> dict:
    """Run (name, bytes) inputs in worker batches; the summary dict."""
    outcomes = collections.Counter()
    failures = []
    slow = (0.0, 0, "")       # seconds per byte, size, name
    hungry = (0.0, 0, "")     # bytes of growth per byte
    worst_t = (0.0, "")
    worst_m = (0, "")
    count = 0
    t0 = time.perf_counter()
    tmp = tempfile.mkdtemp(prefix="fapkit-fuzz-")
    pending = []

    def flush():
        nonlocal slow, hungry, worst_t, worst_m, count
        todo = list(pending)
        pending.clear()
        while todo:
            paths = [p for p, _ in todo]
            names = dict(todo)
            batch_file = os.path.join(tmp, "batch.json")
            with open(batch_file, "w") as f:
                json.dump(paths, f)
            cmd = [sys.executable, os.path.abspath(__file__), "--worker", batch_file,
                   "--time-limit", str(time_limit), "--mem-limit", str(mem_limit_mb)]
            env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
            done, started = set(), None
            deadline = time.monotonic() + 60 + len(paths) * (time_limit + 1)
            for line in proc.stdout:
                msg = json.loads(line)
                if "start" in msg:
                    started = msg["start"]
                    continue
                done.add(msg["path"])
                count += 1
                name, size = names[msg["path"]], os.path.getsize(msg["path"])
                o, dt, grow = msg["outcome"], msg["seconds"], msg["grow"]
                if o in ("TIMEOUT", "MEMORY", "NOT A FAPKIT ERROR") or dt > time_limit \
                        or grow > mem_limit_mb * 2 ** 20:
                    o = o if o in ("TIMEOUT", "MEMORY", "NOT A FAPKIT ERROR") else "OVER LIMIT"
                    failures.append(_save(out_dir, msg["path"], name, o, dt, grow, msg["detail"], log))
                outcomes[o] += 1
                # the slowest by CPU time (on shared cores wall time measures the neighbours);
                # per byte over inputs of PER_BYTE_FROM bytes or more (below, the constant
                # cost of a read is all one sees)
                if size >= PER_BYTE_FROM and msg["cpu"] / size > slow[0]:
                    slow = (msg["cpu"] / size, size, name)
                if size >= PER_BYTE_FROM and grow / size > hungry[0]:
                    hungry = (grow / size, size, name)
                if msg["cpu"] > worst_t[0]:
                    worst_t = (msg["cpu"], name)
                if grow > worst_m[0]:
                    worst_m = (grow, name)
                if time.monotonic() > deadline:
                    break
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            todo = [(p, n) for p, n in todo if p not in done]
            if todo:
                # the worker died (or stopped answering) on the input it had started
                culprit = started if started in names else todo[0][0]
                count += 1
                outcomes["WORKER DIED"] += 1
                failures.append(_save(out_dir, culprit, names[culprit], "WORKER DIED", 0, 0,
                                      f"exit code {proc.returncode}", log))
                todo = [(p, n) for p, n in todo if p != culprit]
        for p in os.listdir(tmp):
            os.remove(os.path.join(tmp, p))

    for k, (name, data) in enumerate(inputs):
        path = os.path.join(tmp, f"{k:08d}.bin")
        with open(path, "wb") as f:
            f.write(data)
        pending.append((path, name))
        if len(pending) >= batch:
            flush()
    flush()
    os.rmdir(tmp)
    return dict(inputs=count, seconds=time.perf_counter() - t0, outcomes=dict(outcomes),
                failures=failures, slowest_per_byte=slow, most_memory_per_byte=hungry,
                slowest=worst_t, most_memory=worst_m)


def _save(out_dir, path, name, outcome, dt, grow, detail, log):
    os.makedirs(out_dir, exist_ok=True)
    target = os.path.join(out_dir, f"fuzz-fail-{len(os.listdir(out_dir)) + 1}.bin")
    with open(path, "rb") as src, open(target, "wb") as dst:
        dst.write(src.read())
    log(f"{outcome}: {name} ({os.path.getsize(target)} bytes, {dt:.2f} s, "
        f"+{grow / 2 ** 20:.0f} MB) saved as {target}")
    if detail:
        log(detail)
    return dict(outcome=outcome, name=name, saved=target)


def report(s, log=print) -> None:
    log(f"{s['inputs']} inputs in {s['seconds']:.1f} s; outcomes: {s['outcomes']}; "
        f"failures: {len(s['failures'])}")
    v, n, name = s["slowest_per_byte"]
    log(f"slowest per byte (inputs >= {PER_BYTE_FROM} bytes): {v * 1e6:.2f} us/byte of CPU time "
        f"({name}, {n} bytes); "
        f"slowest: {s['slowest'][0]:.2f} s CPU ({s['slowest'][1]})")
    v, n, name = s["most_memory_per_byte"]
    log(f"most memory per byte (inputs >= {PER_BYTE_FROM} bytes): {v:.1f} bytes of peak RSS growth "
        f"per input byte ({name}, {n} bytes); "
        f"most memory: +{s['most_memory'][0] / 2 ** 20:.1f} MB ({s['most_memory'][1]})")


def atheris_mode(argv) -> int:
    try:
        import atheris
    except ImportError:
        print("atheris is not installed: pip install atheris (or use --inputs N)", file=sys.stderr)
        return 2
    argv = list(argv)
    if not any(not a.startswith("-") for a in argv):
        folder = tempfile.mkdtemp(prefix="fuzz-corpus-")
        for i, (name, data) in enumerate(seeds()):
            if len(data) <= BIG_SEED:
                with open(os.path.join(folder, f"seed{i}"), "wb") as f:
                    f.write(data)
        argv.append(folder)
        print(f"corpus: {folder}", file=sys.stderr)
    atheris.Setup([sys.argv[0]] + argv, check)
    atheris.Fuzz()
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=2000, metavar="N", help="run N inputs (default 2000)")
    ap.add_argument("--long", type=float, metavar="SECONDS",
                    help="run random inputs for this long instead of N")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=10.0, help="seconds per input (default 10)")
    ap.add_argument("--mem-limit", type=float, default=500.0,
                    help="MB of peak memory growth per input (default 500)")
    ap.add_argument("--out", default="fuzz-failures", help="folder for failing inputs")
    ap.add_argument("--atheris", action="store_true", help="run as an atheris harness")
    ap.add_argument("--worker", metavar="BATCH", help=argparse.SUPPRESS)
    args, rest = ap.parse_known_args(argv)
    if args.worker:
        return worker(args.worker, args.time_limit, args.mem_limit)
    if args.atheris:
        return atheris_mode(rest)
    rng = np.random.default_rng(args.seed)
    seed_list = seeds()
    if args.long:
        stop = time.monotonic() + args.long
        inputs = (x for x in schedule(rng, seed_list, 1 << 62) if time.monotonic() < stop)
    else:
        inputs = schedule(rng, seed_list, args.inputs)
    summary = run(inputs, args.time_limit, args.mem_limit, args.out)
    report(summary)
    return 1 if summary["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
