#!/usr/bin/env python3
"""Benchmark the speech-to-FAP estimator (issue 4): end to end and streaming, one core.

End to end = read the audio file, features, network, post-processing, write the ``.fap``
(what ``fapkit speech2fap`` does: frames streamed to the file as they are computed, so memory
stays flat; the rows "whole sequence in memory" are the earlier way, for comparison). The baseline, run side by side on the same audio, is a
straightforward per-block implementation (a Python loop: one block's autocorrelation with
numpy, scipy.linalg.solve_toeplitz, the network on one row, the post-processing per frame);
it is run on the first minute only and scaled, to keep the run short.

    python tools/bench_speech.py            # 10 minutes of speech (the bundled sample, tiled)
    python tools/bench_speech.py --minutes 2
    python tools/bench_speech.py --phonetic-only --speech /usr/share/sounds/alsa --long-minutes 60

The last table is the whole-file methods (issue 10): ``auto`` / ``phonetic`` / ``network`` on a
1-minute file of real speech (``--speech DIR``: its clips joined with 0.6 s pauses), each in a
fresh process so start-up (imports, the pocketsphinx model) is included, and the peak memory
(RSS) of ``auto`` for 1 minute vs ``--long-minutes``.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")       # one core, as the target says

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from importlib import resources  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import soundfile as sf  # noqa: E402


def make_audio(path: Path, minutes: float, rate: int = 16000) -> float:
    """Tile the bundled sample (plus low noise, so no two blocks are identical) to ``minutes``."""
    from fapkit.speech.corpus import load_wav16

    x = load_wav16(resources.files("fapkit") / "data" / "sample.wav")
    n = int(minutes * 60 * 16000)
    y = np.tile(x, n // len(x) + 1)[:n]
    y = y + np.random.default_rng(0).standard_normal(n).astype(np.float32) * 1e-4
    if rate != 16000:
        from scipy.signal import resample_poly
        from fractions import Fraction
        fr = Fraction(rate, 16000)
        y = resample_poly(y, fr.numerator, fr.denominator).astype(np.float32)
    sf.write(path, y, rate, subtype="PCM_16")
    return n / 16000


def make_real_audio(path: Path, minutes: float, speech_dir: Path) -> float:
    """Real clips (every ``*.wav`` of ``speech_dir``, 16 kHz after fapkit's resampling) joined
    with 0.6 s pauses of low noise and repeated to ``minutes``; written as 16 kHz PCM16."""
    import warnings
    from fapkit.speech.corpus import load_wav16

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clips = [load_wav16(p) for p in sorted(speech_dir.glob("*.wav"))]
    rng = np.random.default_rng(0)
    gap = lambda: (rng.standard_normal(int(0.6 * 16000)) * 3e-4).astype(np.float32)  # noqa: E731
    one = np.concatenate([c for clip in clips for c in (clip, gap())])
    n = int(minutes * 60 * 16000)
    y = np.tile(one, n // len(one) + 1)[:n]
    sf.write(path, y, 16000, subtype="PCM_16")
    return n / 16000


_CHILD = """
import resource, sys, time, warnings
t0 = time.perf_counter(); c0 = time.process_time()
warnings.simplefilter("ignore")
from fapkit.speech.files import speech_file_to_stream
info = speech_file_to_stream(sys.argv[1], sys.argv[2], method=sys.argv[3])
print(time.perf_counter() - t0, time.process_time() - c0,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, info["frames"])
"""


def child_run(wav: Path, out: Path, method: str) -> tuple:
    """``speech_file_to_stream`` in a fresh process (start-up included): (wall s, CPU s, peak
    RSS MiB, frames)."""
    import subprocess
    r = subprocess.run([sys.executable, "-c", _CHILD, str(wav), str(out), method], check=True,
                       capture_output=True, text=True, env={**os.environ})
    wall, cpu, rss, frames = r.stdout.split()
    return float(wall), float(cpu), float(rss), int(frames)


def phonetic_rows(tmp: Path, speech_dir: Path, long_minutes: float) -> None:
    """The whole-file methods on real speech: 1-minute file in a fresh process (start-up
    included), and peak memory for 1 minute vs ``long_minutes``."""
    one = tmp / "real_1min.wav"
    make_real_audio(one, 1.0, speech_dir)
    print(f"\nreal speech: {speech_dir} ({len(list(speech_dir.glob('*.wav')))} clips) joined "
          "with 0.6 s pauses; each row a fresh process (start-up included), one thread\n")
    print("| method | audio | wall s | CPU s | x real time (wall) | x real time (CPU) | peak RSS MiB |")
    print("|---|---|---|---|---|---|---|")
    for method in ("auto", "phonetic", "network"):
        wall, cpu, rss, _ = child_run(one, tmp / "o.fap", method)
        print(f"| {method} | 1 min | {wall:.2f} | {cpu:.2f} | {60 / wall:.1f} | {60 / cpu:.1f} | "
              f"{rss:.0f} |", flush=True)
    if long_minutes:
        long = tmp / "real_long.wav"
        make_real_audio(long, long_minutes, speech_dir)
        for method in ("auto",):
            wall, cpu, rss, _ = child_run(long, tmp / "o.fap", method)
            print(f"| {method} | {long_minutes:g} min | {wall:.1f} | {cpu:.1f} | "
                  f"{long_minutes * 60 / wall:.1f} | {long_minutes * 60 / cpu:.1f} | {rss:.0f} |",
                  flush=True)


def naive(x16: np.ndarray, fps: float = 30.0):
    """The per-block reference implementation (baseline)."""
    import scipy.linalg
    from fapkit.speech import postprocess as P
    from fapkit.speech.features import PRE_EMPHASIS, block_boundaries, PeakTracker
    from fapkit.speech.network import load_network

    net = load_network("paper")
    n = int(len(x16) / (16000 / fps)) - 1
    b = block_boundaries(0, n, fps, 16000)
    emph = np.concatenate([[x16[0]], x16[1:] - PRE_EMPHASIS * x16[:-1]])
    peak = PeakTracker()
    d = P.decay_factor(fps)
    out, prev = [], np.zeros(5)
    for i in range(n):
        seg = x16[b[i]:b[i + 1]].astype(np.float64)
        e = np.mean(seg * seg)
        w = emph[b[i]:b[i + 1]] * np.hamming(len(seg))
        r = np.array([w[:len(w) - k] @ w[k:] for k in range(11)])
        r[0] = r[0] * (1 + 1e-4) + 1e-10
        a = scipy.linalg.solve_toeplitz(r[:10], -r[1:])
        edb = 10 * np.log10(e + 1e-10)
        pk = peak.update(np.array([edb]))[0]
        y = net.forward(net.standardise(np.r_[edb - pk, a])[None])[0]
        prev = d * prev if edb < max(P.PAUSE_FLOOR_DB, pk - P.PAUSE_RELATIVE_DB) else y
        out.append(prev)
    p = np.array(out)
    return P.normalised_to_fapu(P.halved_to_normalised(P.lowpass(p, p[0], p[-1])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=int, default=16000, help="sample rate of the test file")
    ap.add_argument("--weights", default=None, help="estimator weights (default: the shipped default)")
    ap.add_argument("--speech", type=Path, default=Path("/usr/share/sounds/alsa"),
                    help="folder of real speech clips for the auto/phonetic rows (default: Debian "
                         "alsa-utils' channel names)")
    ap.add_argument("--long-minutes", type=float, default=60.0,
                    help="length of the long file of the memory row (0: skip)")
    ap.add_argument("--phonetic-only", action="store_true", help="only the auto/phonetic rows")
    args = ap.parse_args(argv)
    if args.phonetic_only:
        with tempfile.TemporaryDirectory() as tmp:
            phonetic_rows(Path(tmp), args.speech, args.long_minutes)
        return 0

    import fapkit
    from fapkit.speech.files import speech_file_to_sequence as estimate_file
    from fapkit.speech.files import speech_file_to_stream as stream_file
    from fapkit.speech import SpeechToFap
    from fapkit.speech.corpus import load_wav16
    from fapkit.speech.features import features
    from fapkit.speech.network import load_network

    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "speech.wav"
        seconds = make_audio(wav, args.minutes, args.rate)
        out = Path(tmp) / "speech.fap"
        estimate_file(wav, weights=args.weights)    # warm-up (imports, numba cache)

        rows = []
        t = time.perf_counter()
        stream_file(wav, out, weights=args.weights)
        ts = time.perf_counter() - t
        rows.append(("end to end, streamed to .fap (fapkit speech2fap)", ts, seconds / ts))
        t = time.perf_counter()
        stream_file(wav, Path(tmp) / "speech_s.fba", weights=args.weights)
        ts = time.perf_counter() - t
        rows.append(("end to end, streamed to .fba (fapkit speech2fap)", ts, seconds / ts))
        t0 = time.perf_counter()
        seq = estimate_file(wav, weights=args.weights)
        t1 = time.perf_counter()
        fapkit.write(seq, out)
        t2 = time.perf_counter()
        total = t2 - t0
        rows.append(("whole sequence in memory, then write .fap", total, seconds / total))
        rows.append(("  of which estimate_file (read, stream, estimate)", t1 - t0, seconds / (t1 - t0)))
        rows.append(("  of which write .fap", t2 - t1, seconds / (t2 - t1)))
        t = time.perf_counter()
        fapkit.write(seq, Path(tmp) / "speech.fba")
        tw = time.perf_counter() - t
        rows.append(("  (write .fba instead, for comparison)", tw, seconds / tw))

        x16 = load_wav16(wav) if args.rate == 16000 else None
        if x16 is not None:
            t = time.perf_counter()
            f = features(x16)
            tf = time.perf_counter() - t
            rows.append(("  features alone (energy + LPC, all blocks)", tf, seconds / tf))
            net = load_network("paper")
            z = net.standardise(f["inputs"])
            t = time.perf_counter()
            net.forward(z)
            tn = time.perf_counter() - t
            rows.append(("  network alone (paper 11-20-15-5, no viseme head)", tn, seconds / tn))
            m = min(len(x16), 60 * 16000)
            t = time.perf_counter()
            naive(x16[:m])
            tb = (time.perf_counter() - t) * (len(x16) / m)
            rows.append(("baseline: per-block Python loop (scaled from 1 min)", tb, seconds / tb))

        w = load_network(args.weights)
        print(f"audio: {seconds / 60:.1f} min at {args.rate} Hz, {len(seq)} frames; one thread; "
              f"weights {args.weights or 'default'} ({w.n_inputs}-"
              f"{'-'.join(str(W.shape[1]) for W in w.weights)}"
              f"{', viseme head' if w.has_viseme_head else ''})\n")
        print("| stage | seconds | x real time | vs baseline |")
        print("|---|---|---|---|")
        base = rows[-1][1] if x16 is not None else None
        for name, sec, rt in rows:
            vs = f"{base / sec:.1f}x" if base else "-"
            print(f"| {name} | {sec:.3f} | {rt:,.0f} | {vs} |")

        # streaming per-chunk cost
        x = load_wav16(wav)[: 60 * 16000]
        print("\n| streaming chunk | chunks | us per chunk | chunk duration (us) | x real time |")
        print("|---|---|---|---|---|")
        for ms in (10, 33.333, 100, 1000):
            k = int(round(ms * 16))
            est = SpeechToFap(args.weights)
            chunks = [x[i:i + k] for i in range(0, len(x), k)]
            t = time.perf_counter()
            for c in chunks:
                est.feed(c)
            est.flush()
            dt = time.perf_counter() - t
            print(f"| {ms:g} ms ({k} samples) | {len(chunks)} | {1e6 * dt / len(chunks):.0f} | "
                  f"{ms * 1000:.0f} | {len(x) / 16000 / dt:,.0f} |")
        if args.speech.is_dir():
            phonetic_rows(Path(tmp), args.speech, args.long_minutes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
