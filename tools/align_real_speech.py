#!/usr/bin/env python3
"""Phone labels for real speech recordings, for the evaluation of issue 4.

Each input recording is mixed to mono, resampled to 16 kHz (fapkit.speech.audio, scipy's
polyphase resampler) and force-aligned to its transcript with pocketsphinx 5.1.1
(``pip install pocketsphinx==5.1.1``, BSD; its bundled US English acoustic model, 10 ms
resolution; the same aligner settings as ``tools/make_speech_corpus.py --align pocketsphinx``).
Written to OUT: ``<name>.wav`` (16 kHz PCM16) and ``<name>.lab`` (HTK labels: start end phone,
100 ns units, pauses as ``pau``), the layout ``tools/eval_speech.py --real OUT`` reads; and
``<name>.segs``, ``<name>.npz`` and ``corpus.json`` (split ``--split``, default ``test``), the
corpus layout that ``tools/eval_speech.py --set OUT`` and ``fapkit train`` read. An alignment
that tools/make_real_corpus.py's check (``alignment_problems``: speech under pause labels,
silence under phones, squeezed phones) finds wrong is reported and skipped unless
``--keep-suspect``. The recordings are only read, never copied into fapkit.

Transcripts: ``--text "words"`` for a single recording, ``--transcripts FILE`` (lines
``<file stem> <words...>``), or ``--from-filename`` (the file stem with ``_`` as spaces, e.g.
Debian alsa-utils' ``/usr/share/sounds/alsa/Front_Center.wav`` says "front center").

    python tools/align_real_speech.py /usr/share/sounds/alsa/{Front,Rear,Side}_*.wav \\
        --from-filename -o /work/corpus/real_alsa
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_real_corpus import Aligner, alignment_problems  # noqa: E402
from make_speech_corpus import targets_for, write_segs, write_targets  # noqa: E402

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
    ap.add_argument("--split", default="test", help="split written to corpus.json (default test)")
    ap.add_argument("--keep-suspect", action="store_true",
                    help="keep alignments that the check finds wrong (they are reported)")
    args = ap.parse_args(argv)
    words = transcripts(args)
    args.out.mkdir(parents=True, exist_ok=True)
    failed = 0
    aligner = Aligner()
    index = []
    for p in args.inputs:
        stem = Path(p).stem
        if stem not in words:
            print(f"{p}: no transcript, skipped")
            failed += 1
            continue
        x, _ = load_audio(p)                              # float32 (n,) at 16 kHz, mono
        pcm = (np.clip(x, -1, 1) * 32767).astype("<i2")
        text = " ".join(re.findall(r"[a-z]+(?:'[a-z]+)*", words[stem].lower()))
        missing = aligner.missing(text)
        phones = [] if missing else aligner.align(pcm, text)
        if not phones:
            why = f"words not in the dictionary: {' '.join(missing)}" if missing else \
                "pocketsphinx rejected the alignment"
            print(f"{p}: {why} ({words[stem]!r}), skipped")
            failed += 1
            continue
        problems = alignment_problems(pcm / 32768.0, phones)
        if problems:
            print(f"{p}: the alignment looks wrong: {'; '.join(problems)}"
                  + ("" if args.keep_suspect else ", skipped"))
            if not args.keep_suspect:
                failed += 1
                continue
        with atomic_output(args.out / f"{stem}.wav") as f:
            sf.write(f, pcm, 16000, subtype="PCM_16", format="WAV")
        write_lab(args.out / f"{stem}.lab", phones)
        write_segs(args.out / f"{stem}.segs", phones)
        tg = targets_for(phones, len(pcm), 16000)
        write_targets(args.out / stem, tg)
        index.append({"id": stem, "voice": "real", "split": args.split, "text": words[stem],
                      "frames": int(len(tg["fap"])), "rate": 16000, "align": "pocketsphinx",
                      "seconds": round(len(pcm) / 16000, 3), "source": str(p), "stretch": 1.0})
        speech = [q for *_, q in phones if q != "pau"]
        print(f"{stem}: {len(pcm) / 16000:.2f} s, {words[stem]!r} -> {' '.join(speech)}")
    with atomic_output(args.out / "corpus.json", "w") as f:
        f.write(json.dumps(index, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
