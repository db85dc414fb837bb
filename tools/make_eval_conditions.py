#!/usr/bin/env python3
"""Recording-condition variants of a labelled evaluation set (issue 10, item 4 "pauses that close").

Reads a set in the corpus layout (tools/make_eval_sets.py, tools/make_real_corpus.py) and writes,
per condition, ``OUT_PREFIX<condition>/`` with the changed audio and the clean set's labels
(``.segs``, ``.lab``, ``.npz`` hard-linked: every condition keeps the timing of the speech, so the
phone-derived reference is the clean one). Seeded (``--seed``), so a rerun writes the same files.

Conditions (CONDITIONS):

* ``noise26``: the clip brought to a peak of -1 dBFS (a normalised recording), then steady pink
  noise (1/f power, 50 Hz - 8 kHz) at -26 dBFS RMS added to the whole clip, in the pauses and
  under the speech (the issue's "steady noise at -26 dBFS").
* ``hum``: the clip at a -1 dBFS peak plus mains hum, 50 Hz and its harmonics up to 450 Hz
  (amplitudes 1/k), -30 dBFS RMS.
* ``reverb``: a room: the clip convolved with an exponentially decaying noise impulse response
  (RT60 0.6 s, direct path kept, direct-to-reverberant ratio about 0 dB), peak restored; the
  tails ring into the pauses. (Not the image method: no pyroomacoustics here.)
* ``mp3``: MP3 round trip through PyAV (libmp3lame, 32 kbit/s, 16 kHz mono).
* ``opus``: Opus round trip through PyAV (libopus, 16 kbit/s, 16 kHz mono).
  Both codecs: decoded and re-aligned to the clean clip by cross-correlation (encoder delay
  removed; lag searched within +-100 ms), trimmed or padded to the clean length.
* ``level-40``, ``level-20``, ``level0``: the clip scaled to a peak of -40, -20 or 0 dBFS.

Breaths are not made: a synthetic breath would be a guess at what breaths sound like.

    python tools/make_eval_conditions.py /work/corpus/eval_mfa --out-prefix /work/corpus/eval_mfa_
"""
from __future__ import annotations

import argparse
import io
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_speech_corpus import link_or_copy  # noqa: E402

RATE = 16000
CONDITIONS = ("noise26", "hum", "reverb", "mp3", "opus", "level-40", "level-20", "level0")


def dbfs(x: np.ndarray) -> float:
    """RMS level in dBFS (full scale = 1.0)."""
    return float(10 * np.log10(max(np.mean(np.square(x, dtype=np.float64)), 1e-20)))


def pink_noise(n: int, rng, rate: int = RATE) -> np.ndarray:
    """Unit-RMS noise with 1/f power between 50 Hz and 8 kHz, float64 (n,)."""
    spec = rng.standard_normal(n // 2 + 1) + 1j * rng.standard_normal(n // 2 + 1)
    f = np.fft.rfftfreq(n, 1 / rate)
    band = (f >= 50) & (f <= 8000)
    spec[~band] = 0
    spec[band] /= np.sqrt(f[band])
    y = np.fft.irfft(spec, n)
    return y / np.sqrt(np.mean(y ** 2))


def add_at(x: np.ndarray, noise: np.ndarray, level_dbfs: float) -> np.ndarray:
    """``x`` plus ``noise`` scaled to ``level_dbfs`` RMS."""
    return x + noise * 10 ** ((level_dbfs - dbfs(noise)) / 20)


def hum(n: int, rng, rate: int = RATE, mains: float = 50.0) -> np.ndarray:
    """Mains hum: harmonics k * mains, k = 1..9, amplitude 1/k, random phases, float64 (n,)."""
    t = np.arange(n) / rate
    return sum(np.sin(2 * np.pi * k * mains * t + rng.uniform(0, 2 * np.pi)) / k
               for k in range(1, 10))


def exp_rir(rng, rt60: float = 0.6, rate: int = RATE, drr_db: float = 0.0) -> np.ndarray:
    """Exponentially decaying noise impulse response (RT60 ``rt60`` s, -60 dB at rt60), with a
    unit direct path at sample 0 and the tail scaled to ``drr_db`` direct-to-reverberant ratio."""
    n = int(rt60 * rate)
    t = np.arange(n) / rate
    tail = rng.standard_normal(n) * 10 ** (-3 * t / rt60)
    tail[: int(0.002 * rate)] = 0           # first reflections start 2 ms after the direct sound
    tail *= 10 ** (-drr_db / 20) / np.sqrt(np.sum(tail ** 2))
    tail[0] = 1.0
    return tail


def reverberate(x: np.ndarray, rng, rt60: float = 0.6) -> np.ndarray:
    from scipy.signal import fftconvolve
    y = fftconvolve(x, exp_rir(rng, rt60))[: len(x)]
    return y * (np.max(np.abs(x)) / max(np.max(np.abs(y)), 1e-12))


def codec_roundtrip(x: np.ndarray, fmt: str, codec: str, bit_rate: int) -> np.ndarray:
    """Encode and decode through PyAV; float64 (m,) at RATE (not yet aligned)."""
    import av
    buf = io.BytesIO()
    with av.open(buf, "w", format=fmt) as c:
        s = c.add_stream(codec, rate=RATE)
        s.bit_rate = bit_rate
        s.layout = "mono"
        pcm = (np.clip(x, -1, 32767 / 32768) * 32768).astype(np.int16)
        frame = av.AudioFrame.from_ndarray(pcm[None, :], format="s16", layout="mono")
        frame.sample_rate = RATE
        for p in s.encode(frame):
            c.mux(p)
        for p in s.encode(None):
            c.mux(p)
    buf.seek(0)
    out = []
    with av.open(buf) as c:
        rs = av.AudioResampler(format="flt", layout="mono", rate=RATE)
        for f in c.decode(audio=0):
            out.extend(g.to_ndarray().reshape(-1) for g in rs.resample(f))
        out.extend(g.to_ndarray().reshape(-1) for g in rs.resample(None))
    return np.concatenate(out).astype(np.float64)


def realign(ref: np.ndarray, y: np.ndarray, max_lag: int = RATE // 10) -> tuple:
    """``y`` shifted to line up with ``ref`` (cross-correlation, lag within +-max_lag samples)
    and cut or zero-padded to ``len(ref)``; (aligned float64 (len(ref),), lag in samples)."""
    from scipy.signal import correlate
    c = correlate(y, ref, mode="full", method="fft")
    lags = np.arange(-len(ref) + 1, len(y))
    ok = np.abs(lags) <= max_lag
    lag = int(lags[ok][np.argmax(c[ok])])
    z = np.zeros(len(ref))
    src = y[max(lag, 0):]
    dst = max(-lag, 0)
    m = min(len(src), len(ref) - dst)
    z[dst:dst + m] = src[:m]
    return z, lag


def peak_to(x: np.ndarray, peak_dbfs: float) -> np.ndarray:
    """``x`` scaled to a peak of ``peak_dbfs``."""
    return x * (10 ** (peak_dbfs / 20) / max(np.max(np.abs(x)), 1e-12))


def apply(cond: str, x: np.ndarray, rng) -> np.ndarray:
    """Clip ``x`` (float64 (n,) at RATE) under condition ``cond`` (module doc)."""
    if cond == "noise26":
        return add_at(peak_to(x, -1.0), pink_noise(len(x), rng), -26.0)
    if cond == "hum":
        return add_at(peak_to(x, -1.0), hum(len(x), rng), -30.0)
    if cond == "reverb":
        return reverberate(x, rng)
    if cond in ("mp3", "opus"):
        fmt, codec, br = ("mp3", "libmp3lame", 32000) if cond == "mp3" else ("ogg", "libopus", 16000)
        return realign(x, codec_roundtrip(x, fmt, codec, br))[0]
    if cond.startswith("level"):
        return peak_to(x, float(cond[len("level"):]))
    raise SystemExit(f"make_eval_conditions: unknown condition {cond!r} (one of {CONDITIONS})")


def main(argv=None) -> int:
    import soundfile as sf

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path, help="a labelled set (corpus.json + wav + labels)")
    ap.add_argument("--out-prefix", required=True,
                    help="condition c goes to OUT_PREFIX + c (e.g. /work/corpus/eval_mfa_)")
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    index = json.loads((args.src / "corpus.json").read_text())
    for cond in args.conditions:
        out = Path(args.out_prefix + cond)
        out.mkdir(parents=True, exist_ok=True)
        rng = np.random.default_rng([args.seed, CONDITIONS.index(cond)])   # same noise whatever the list
        entries = []
        for e in index:
            x, rate = sf.read(args.src / f"{e['id']}.wav", dtype="float64")
            if rate != RATE:
                raise SystemExit(f"{args.src / e['id']}.wav: {rate} Hz, expected {RATE}")
            y = apply(cond, x, rng)
            clipped = float(np.mean(np.abs(y) >= 1.0))
            sf.write(out / f"{e['id']}.wav", np.clip(y, -1, 32767 / 32768), RATE, subtype="PCM_16")
            for suffix in (".segs", ".lab", ".npz", ".fap"):
                a = args.src / f"{e['id']}{suffix}"
                if a.exists():
                    link_or_copy(a, out / f"{e['id']}{suffix}")
            entries.append({**e, "condition": cond, "clean_set": str(args.src),
                            "clipped_share": round(clipped, 5)})
        tmp = out / "corpus.json.tmp"
        tmp.write_text(json.dumps(entries, indent=1))
        os.replace(tmp, out / "corpus.json")
        print(f"{out}: {len(entries)} clips")
    return 0


if __name__ == "__main__":
    sys.exit(main())
