#!/usr/bin/env python3
"""Phone labels for real speech recordings, for the evaluation of issue 4.

Each input recording is mixed to mono, resampled to 16 kHz (fapkit.speech.audio, scipy's
polyphase resampler) and force-aligned to its transcript with pocketsphinx 5.1.1
(``pip install pocketsphinx==5.1.1``, BSD; its bundled US English acoustic model, 10 ms
resolution; the same aligner settings as ``tools/make_speech_corpus.py --align pocketsphinx``).
Written to OUT: ``<name>.wav`` (16 kHz PCM16) and ``<name>.lab`` (HTK labels: start end phone,
100 ns units, pauses as ``pau``), the layout ``tools/eval_speech.py --real OUT`` reads.
The recordings are only read, never copied into fapkit.

Transcripts: ``--text "words"`` for a single recording, ``--transcripts FILE`` (lines
``<file stem> <words...>``), or ``--from-filename`` (the file stem with ``_`` as spaces, e.g.
Debian alsa-utils' ``/usr/share/sounds/alsa/Front_Center.wav`` says "front center").

    python tools/align_real_speech.py /usr/share/sounds/alsa/{Front,Rear,Side}_*.wav \\
        --from-filename -o /work/corpus/real_alsa
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_speech_corpus import pocketsphinx_align  # noqa: E402

from fapkit._files import atomic_output  # noqa: E402
from fapkit.speech.audio import load_audio  # noqa: E402


def transcripts(args) -> dict:
    if args.text is not None:
        if len(args.inputs) != 1:
            sys.exit("align_real_speech: --text needs exactly one recording")
        return {Path(args.inputs[0]).stem: args.text}
    if args.transcripts:
        out = {}
        for n, line in enumerate(Path(args.transcripts).read_text().splitlines(), 1):
            if line.strip() and not line.startswith("#"):
                parts = line.split(maxsplit=1)
                if len(parts) != 2:
                    sys.exit(f"align_real_speech: {args.transcripts}, line {n}: expected "
                             "'<file stem> <words>'")
                out[parts[0]] = parts[1]
        return out
    if args.from_filename:
        return {Path(p).stem: Path(p).stem.replace("_", " ") for p in args.inputs}
    sys.exit("align_real_speech: give --text, --transcripts FILE or --from-filename")


def write_lab(path: Path, phones) -> None:
    lines = [f"{round(a * 1e7)} {round(b * 1e7)} {p}" for a, b, p in phones]
    with atomic_output(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+", help="recordings (any format soundfile reads)")
    ap.add_argument("-o", "--out", required=True, type=Path, help="output directory")
    ap.add_argument("--text", help="transcript of the single recording")
    ap.add_argument("--transcripts", help="file of '<file stem> <words>' lines")
    ap.add_argument("--from-filename", action="store_true",
                    help="the transcript is the file stem with '_' as spaces")
    args = ap.parse_args(argv)
    words = transcripts(args)
    args.out.mkdir(parents=True, exist_ok=True)
    failed = 0
    for p in args.inputs:
        stem = Path(p).stem
        if stem not in words:
            print(f"{p}: no transcript, skipped")
            failed += 1
            continue
        x, _ = load_audio(p)                              # float32 (n,) at 16 kHz, mono
        pcm = (np.clip(x, -1, 1) * 32767).astype("<i2")
        phones = pocketsphinx_align(pcm, words[stem])
        if not phones:
            print(f"{p}: pocketsphinx rejected the alignment to {words[stem]!r}, skipped")
            failed += 1
            continue
        with atomic_output(args.out / f"{stem}.wav") as f:
            sf.write(f, pcm, 16000, subtype="PCM_16", format="WAV")
        write_lab(args.out / f"{stem}.lab", phones)
        speech = [q for *_, q in phones if q != "pau"]
        print(f"{stem}: {len(pcm) / 16000:.2f} s, {words[stem]!r} -> {' '.join(speech)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
