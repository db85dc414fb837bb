#!/usr/bin/env python3
"""Compare pause detectors on real speech under added recording conditions (issue 10, item 4).

Clips: one split of a corpus in fapkit's layout (``corpus.json`` + ``<id>.wav`` + ``<id>.npz``
targets with ``silent`` per block from a forced alignment), e.g. the Drascula corpus of
/work/corpus/real_train. Each clip (peak normalised to -6 dBFS) is put through every condition
below, seeded, and each detector says speech / pause per 1/30 s block. Reported per
condition: **pause**, the share of the aligned pause frames (in pauses of >= 150 ms; with
``--interior`` without the frame next to speech) called pause, and **speech**, the share of
aligned speech frames within 20 dB of the clean clip's 95th-percentile block energy (where
the mouth should be open) called speech.

Detectors: ``fapkit.speech.vad.speech_mask`` (fapkit's noise-floor tracker), the energy rule
of the paper (``postprocess.detect_pauses``, what SpeechToFap used before), and webrtcvad
(``webrtcvad-wheels`` on PyPI, modes 1-3; 10 ms frames, a block is speech when most of its
frames are), when it is installed.

    python tools/eval_vad.py /work/corpus/real_train --split train --clips 50
    python tools/eval_vad.py /work/corpus/real_train --split val --clips 51 --interior
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
from scipy import signal

from fapkit.speech import corpus, postprocess, vad
from fapkit.speech.features import FeatureExtractor, block_boundaries
from fapkit.speech.train import codec_round_trip, pink_noise, room_impulse_response

RATE = 16000
CONDITIONS = ("clean + studio floor", "room noise (pink) 30 dB under", "mains hum -30 dB",
              "breaths in the pauses", "reverberant room", "MP3 32 kbit/s", "Opus 16 kbit/s",
              "steady noise -26 dBFS", "speech at -40 dBFS", "speech at 0 dBFS",
              "fan (brown) 20 dB under")


def speech_level(x: np.ndarray) -> float:
    """RMS of the blocks within 35 dB of the 95th-percentile block (the speech), full scale."""
    e = FeatureExtractor(30.0).feed(x)["energy"]
    e = e[e > np.percentile(e, 95) * 10 ** -3.5]
    return float(np.sqrt(np.mean(e))) if len(e) else 1e-9


def breaths(y: np.ndarray, silent: np.ndarray, level: float, rng) -> np.ndarray:
    """An inhalation (band-passed noise with a slow rise and fall, 250-600 ms, 20-30 dB under
    the speech) at the end of every pause of >= 400 ms."""
    y = y.copy()
    b = block_boundaries(0, len(silent), 30.0, RATE)
    i = 0
    while i < len(silent):
        if not silent[i]:
            i += 1
            continue
        j = i
        while j < len(silent) and silent[j]:
            j += 1
        if j - i >= 12:
            n = min(int(rng.uniform(0.25, 0.6) * RATE), b[j] - b[i])
            lo, hi = rng.uniform(300, 800), rng.uniform(2500, 5000)
            br = signal.sosfilt(signal.butter(2, [lo, hi], "bandpass", fs=RATE, output="sos"),
                                rng.standard_normal(n)) * np.hanning(n) ** 1.5
            br *= level * 10 ** (-rng.uniform(20, 30) / 20) / (np.std(br) + 1e-12)
            start = max(b[i], b[j] - n - int(0.05 * RATE)) if j < len(silent) else b[i]
            y[start:start + n] += br[:len(y) - start]
        i = j
    return y


def condition(x: np.ndarray, silent: np.ndarray, name: str, rng) -> np.ndarray:
    x = x.astype(np.float64)
    x = x / (np.max(np.abs(x)) + 1e-12) * 10 ** (-6 / 20)
    s, n = speech_level(x), len(x)
    floor = pink_noise(n, rng) * s * 10 ** (-55 / 20)        # a quiet studio in every condition
    if name == "clean + studio floor":
        return x + floor
    if name == "room noise (pink) 30 dB under":
        return x + pink_noise(n, rng) * s * 10 ** (-30 / 20)
    if name == "mains hum -30 dB":
        t = np.arange(n) / RATE
        f0 = float(rng.choice([50.0, 60.0]))
        hum = sum(0.6 ** k * np.sin(2 * np.pi * f0 * (k + 1) * t + rng.uniform(0, 6.3))
                  for k in range(8))
        return x + hum / np.std(hum) * s * 10 ** (-30 / 20) + floor
    if name == "breaths in the pauses":
        return breaths(x + floor, silent, s, rng)
    if name == "reverberant room":
        y = signal.fftconvolve(x, room_impulse_response(rng))[:n]
        y = y / np.max(np.abs(y)) * 10 ** (-6 / 20)
        return y + pink_noise(n, rng) * speech_level(y) * 10 ** (-45 / 20)
    if name == "MP3 32 kbit/s":
        return codec_round_trip(x + pink_noise(n, rng) * s * 10 ** (-35 / 20), "mp3", 32000)
    if name == "Opus 16 kbit/s":
        return codec_round_trip(x + pink_noise(n, rng) * s * 10 ** (-35 / 20), "opus", 16000)
    if name == "steady noise -26 dBFS":
        w = pink_noise(n, rng) if rng.random() < 0.5 else rng.standard_normal(n)
        return x + w * 10 ** (-26 / 20)
    if name == "speech at -40 dBFS":
        return (x + floor * 10 ** (15 / 20)) * 10 ** (-34 / 20)
    if name == "speech at 0 dBFS":
        return np.clip((x + floor * 10 ** (15 / 20)) * 10 ** (6 / 20), -1, 1)
    if name == "fan (brown) 20 dB under":
        b = signal.lfilter([1.0], [1.0, -0.995], rng.standard_normal(n))
        b = signal.sosfilt(signal.butter(2, 40, "highpass", fs=RATE, output="sos"), b)
        return x + b / np.std(b) * s * 10 ** (-20 / 20)
    raise ValueError(name)


def energy_rule(y: np.ndarray) -> np.ndarray:
    f = FeatureExtractor(30.0).feed(y)
    return ~postprocess.detect_pauses(f["energy_db"], f["peak_db"])


def webrtc(mode: int):
    import webrtcvad

    def detect(y: np.ndarray) -> np.ndarray:
        v = webrtcvad.Vad(mode)
        pcm = (np.clip(y, -1, 1) * 32767).astype(np.int16)
        nf = len(pcm) // 160
        flags = np.array([v.is_speech(pcm[i * 160:(i + 1) * 160].tobytes(), RATE)
                          for i in range(nf)], bool)
        n = corpus.n_blocks(len(y), 30.0)
        b = block_boundaries(0, n, 30.0, RATE)
        blk = np.searchsorted(b, np.arange(nf) * 160 + 80, side="right") - 1
        ok = (blk >= 0) & (blk < n)
        count = np.bincount(blk[ok], minlength=n)
        speech = np.bincount(blk[ok], weights=flags[ok], minlength=n)
        return speech * 2 > count
    return detect


def long_pauses(speech: np.ndarray, min_frames: int = 5) -> np.ndarray:
    out = np.zeros(len(speech), bool)
    i = 0
    while i < len(speech):
        j = i
        while j < len(speech) and speech[j] == speech[i]:
            j += 1
        if not speech[i] and j - i >= min_frames:
            out[i:j] = True
        i = j
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus")
    ap.add_argument("--split", default="train")
    ap.add_argument("--clips", type=int, default=50, help="clips, evenly spaced in the split")
    ap.add_argument("--interior", action="store_true",
                    help="leave out the pause frame next to speech (alignment slack)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    entries = [e for e in corpus.read_index(args.corpus) if e["split"] == args.split]
    entries = entries[::max(1, len(entries) // args.clips)][:args.clips]
    clips = [corpus.load_utterance(args.corpus, e) for e in entries]
    methods = {"fapkit vad": vad.speech_mask, "energy rule (paper)": energy_rule}
    try:
        for m in (1, 2, 3):
            methods[f"webrtcvad {m}"] = webrtc(m)
    except ImportError:
        print("note: webrtcvad not installed (pip install webrtcvad-wheels); left out",
              file=sys.stderr)
    rng = np.random.default_rng(args.seed)
    print(f"{len(clips)} clips of {args.corpus} split {args.split!r}; pause / speech in %\n")
    print("| condition | " + " | ".join(methods) + " |")
    print("|---|" + "---|" * len(methods))
    totals = {m: [] for m in methods}
    for cond in CONDITIONS:
        ys = [condition(x, tg["silent"], cond, rng) for x, tg in clips]
        cells = []
        for name, detect in methods.items():
            p = np_ = s = ns = 0
            for y, (x, tg) in zip(ys, clips):
                m = detect(y)[:len(tg["silent"])]
                gt = ~tg["silent"][:len(m)]
                lp = long_pauses(gt)
                if args.interior:
                    near = gt.copy()
                    near[1:] |= gt[:-1]
                    near[:-1] |= gt[1:]
                    lp &= ~near
                e = FeatureExtractor(30.0).feed(x)["energy_db"][:len(m)]
                loud = gt & (e > np.percentile(e, 95) - 20)
                p += int(np.sum(~m & lp))
                np_ += int(lp.sum())
                s += int(np.sum(m & loud))
                ns += int(loud.sum())
            totals[name].append((p / max(np_, 1), s / max(ns, 1)))
            cells.append(f"{100 * p / max(np_, 1):.1f} / {100 * s / max(ns, 1):.1f}")
        print(f"| {cond} | " + " | ".join(cells) + " |", flush=True)
    print("| **mean (worst)** | " + " | ".join(
        f"{100 * np.mean([a for a, _ in t]):.1f} ({100 * min(a for a, _ in t):.1f}) / "
        f"{100 * np.mean([b for _, b in t]):.1f} ({100 * min(b for _, b in t):.1f})"
        for t in totals.values()) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
