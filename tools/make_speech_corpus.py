#!/usr/bin/env python3
"""Build the synthetic speech-to-FAP training corpus (issue 4).

No offline recording pairs real speech with measured mouth motion
(shared/reference/offline-resources.md), so the corpus is synthetic: Festival speaks
fapkit's own sentences (generated combinatorially below; no copyrighted text) with several
free voices and gives the phone timings; phones map to MPEG-4 visemes and visemes to
coarticulated trajectories of FAPs 3, 6, 7, 12, 13 (fapkit.speech.visemes, dominance
functions). Each utterance gives ``<id>.wav`` (Festival's output as is), ``<id>.segs`` (phone end
times), ``<id>.npz`` (targets, see ``write_targets``) and ``<id>.fap`` when the text codec exists.

Splits: every 7th sentence is held out (``test``), the rest ``train``; the voice listed in
``--heldout-voice`` is spoken only for evaluation. ``corpus.json`` lists utterances with
voice, split, sentence and frame count.

Needs Debian packages ``festival festvox-kallpc16k festvox-kdlpc16k festvox-us-slt-hts``.

espeak-ng voices (``--espeak``; Debian ``espeak-ng``, used as an external program only, GPL-3;
plus ``pip install pocketsphinx==5.1.1``, BSD) add speakers with other acoustics: espeak-ng
speaks, pocketsphinx force-aligns the transcript to phones (10 ms resolution), written as
``<id>.segs`` like Festival's. The audio is resampled to 16 kHz and padded with 0.3 s of
silence at both ends (the aligner needs it).

    python tools/make_speech_corpus.py /work/corpus/synth --sentences 360
    python tools/make_speech_corpus.py /work/corpus/synth --sentences 360 --espeak-only \
        --espeak en-us+m3,en-gb+f2,en-us+f4 --espeak-heldout en-gb-scotland+m1
    python tools/make_speech_corpus.py /work/corpus/synth --video-targets 120
    python tools/make_speech_corpus.py /work/corpus/synth --retarget

``--retarget`` rewrites every ``<id>.npz`` / ``<id>.fap`` of an existing corpus from its
``<id>.segs`` and audio length with the current coarticulation model
(fapkit.speech.visemes; ``--pause-closure S`` sets the pause ramp, 0 = the model of the first
shipped weights): the same targets a fresh run would write, without speaking anything again.

``--video-targets`` is the paper's own route (section 5): the targets are rendered as a marker
video of the generic head (tools/make_marker_video.py) and estimated back with the video
estimator (``fapkit video2fap``); ``fapkit train --targets video`` then trains on those.
"""
from __future__ import annotations

import argparse
import itertools
import json
import random
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

VOICES = {"kal": "voice_kal_diphone", "ked": "voice_ked_diphone",
          "slt": "voice_cmu_us_slt_arctic_hts"}
FPS = 30.0

SUBJECTS = ["the old sailor", "my younger brother", "a quiet girl", "the tired doctor",
            "our neighbour", "the small boy", "every farmer", "the clever fox", "a tall woman",
            "the new teacher", "her father", "the baker", "a young pilot", "the shy poet",
            "that lazy cat", "the busy judge", "his aunt", "the brave knight", "a happy child",
            "the grumpy chef"]
VERBS = ["bought", "painted", "carried", "found", "watched", "cooked", "opened", "measured",
         "forgot", "borrowed", "pushed", "followed", "washed", "fixed", "loved", "chose"]
OBJECTS = ["a blue umbrella", "the heavy box", "seven apples", "a wooden chair",
           "the broken clock", "two shiny coins", "a bowl of soup", "the morning paper",
           "a map of Ohio", "three yellow roses", "the oak door", "a jar of jam",
           "the music sheet", "a purple scarf", "the video tape", "a fish pie"]
TAILS = ["before lunch", "near the river", "with great care", "on Tuesday", "at the market",
         "in the dark", "without a word", "after the storm", "by the window", "for his mother",
         "under the bridge", "as usual", "every evening", "in June", "too early", "at noon"]
QUESTIONS = ["why did {s} leave so soon", "where is {o}", "who {v} {o}",
             "how often does {s} visit the zoo", "is it true that {s} {v} {o}"]
EXTRA = ["Wow, that is amazing!", "Please hold the door.", "Oh no, we missed the bus again.",
         "Yes, I think so.", "Could you pass the salt, please?", "It is really cold outside.",
         "Ninety nine bottles stood on the wall.", "The sheep were chewing cheese.",
         "Thank you very much for the lovely food.", "Mom made warm muffins.",
         "Few views are as vivid as this one.", "Choose the shoe that you truly like.",
         "Zebras zigzag through the azure zoo.", "Father saw a large garage.",
         "Look at the moon, it is full tonight.", "We owe you our whole room."]


def make_sentences(n: int, seed: int = 0) -> list:
    """n distinct sentences, deterministic for a seed."""
    rng = random.Random(seed)
    combos = list(itertools.product(range(len(SUBJECTS)), range(len(VERBS)),
                                    range(len(OBJECTS)), range(len(TAILS))))
    rng.shuffle(combos)
    out = list(EXTRA)
    k = 0
    while len(out) < n:
        s, v, o, t = combos[k]
        k += 1
        form = k % 6
        if form == 5:
            q = QUESTIONS[k % len(QUESTIONS)]
            text = q.format(s=SUBJECTS[s], v=VERBS[v], o=OBJECTS[o]) + "?"
        elif form == 4:
            text = f"{TAILS[t]}, {SUBJECTS[s]} {VERBS[v]} {OBJECTS[o]}."
        elif form == 3:
            text = (f"{SUBJECTS[s]} {VERBS[v]} {OBJECTS[o]}, and then "
                    f"{SUBJECTS[(s + 3) % len(SUBJECTS)]} {VERBS[(v + 5) % len(VERBS)]} it.")
        else:
            text = f"{SUBJECTS[s]} {VERBS[v]} {OBJECTS[o]} {TAILS[t]}."
        out.append(text[0].upper() + text[1:])
    return out[:n]


def read_segs(path) -> list:
    from fapkit.speech.corpus import read_festival_segs
    return read_festival_segs(path)


#: Pause ramp of the targets (s); None = fapkit.speech.visemes.PAUSE_CLOSURE_S (``--pause-closure``).
PAUSE_CLOSURE = None


def targets_for(phones, n_samples: int, rate: int, fps: float = FPS) -> dict:
    """Frame targets (fapkit.speech.corpus.targets_for) for audio at ``rate``."""
    from fapkit.speech.corpus import targets_for as tf
    from fapkit.speech.visemes import PAUSE_CLOSURE_S
    closure = PAUSE_CLOSURE_S if PAUSE_CLOSURE is None else PAUSE_CLOSURE
    return tf(phones, -(-n_samples * 16000 // rate), fps, closure)


def retarget(out: Path) -> None:
    """``--retarget``: rewrite the targets of every utterance in ``out/corpus.json`` from its
    ``.segs`` and audio length (module doc)."""
    import soundfile as sf

    index = json.loads((out / "corpus.json").read_text())
    changed = 0
    for e in index:
        info = sf.info(str(out / f"{e['id']}.wav"))
        tg = targets_for(read_segs(out / f"{e['id']}.segs"), info.frames, info.samplerate)
        if len(tg["fap"]) != e["frames"]:
            raise SystemExit(f"{e['id']}: {len(tg['fap'])} target frames, corpus.json says "
                             f"{e['frames']}")
        old = out / f"{e['id']}.npz"
        if old.exists():
            with np.load(old) as z:
                changed += not np.array_equal(z["fap"], tg["fap"])
        else:
            changed += 1
        write_targets(out / e["id"], tg)
    print(f"retargeted {len(index)} utterances ({changed} changed)")


def write_targets(base: Path, tg: dict) -> None:
    """``base.npz`` with fap (n, 5) normalised, viseme (n,), silent (n,), times (n,) s, fps;
    plus ``base.fap`` through fapkit.write when the text codec is available."""
    np.savez_compressed(base.with_suffix(".npz"), **tg)
    try:
        import fapkit
        from fapkit.speech.network import OUTPUT_FAPS
        from fapkit.stream import FapSequence, normalization_scale

        scale = normalization_scale()
        tracks = {n: tg["fap"][:, i] * scale[n - 1] for i, n in enumerate(OUTPUT_FAPS)}
        fapkit.write(FapSequence.from_tracks(tracks, tg["fps"], name=base.name),
                     base.with_suffix(".fap"))
    except (ImportError, Exception) as exc:  # noqa: BLE001 - the .npz is the primary target
        if not getattr(write_targets, "_warned", False):
            print(f"note: .fap targets not written ({exc}); .npz only", file=sys.stderr)
            write_targets._warned = True


def synth_voice(voice: str, items: list, out: Path, stretch: float) -> None:
    """Speak ``items`` [(uid, text)] with one Festival process."""
    lines = [f"({VOICES[voice]})", f"(Parameter.set 'Duration_Stretch {stretch})"]
    for uid, text in items:
        t = text.replace('"', "").replace("\\", "")
        lines.append(f'(set! u (utt.synth (Utterance Text "{t}")))')
        lines.append(f'(utt.save.segs u "{out / uid}.segs")')
        lines.append(f"(utt.save.wave u \"{out / uid}.wav\" 'riff)")
    with tempfile.NamedTemporaryFile("w", suffix=".scm", delete=False) as f:
        f.write("\n".join(lines) + "\n")
    subprocess.run(["festival", "-b", f.name], check=True, stdout=subprocess.DEVNULL)


SAMPLE_TEXT = ("Hello, and welcome to fapkit. Watch the mouth open and close, "
               "while the voice says a few simple words.")


def make_sample(out_dir: Path) -> None:
    """The bundled demo sample: ``sample.wav`` (kal diphone voice, 16 kHz, 16-bit) and
    ``sample_phones.txt`` (start end phone, seconds), see fapkit/data/README.md."""
    import soundfile as sf

    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        synth_voice("kal", [("sample", SAMPLE_TEXT)], Path(tmp), 1.0)
        x, rate = sf.read(Path(tmp) / "sample.wav", dtype="float32")
        phones = read_segs(Path(tmp) / "sample.segs")
    sf.write(out_dir / "sample.wav", x, rate, subtype="PCM_16")
    lines = ["# start_s end_s phone  (Festival kal_diphone segment times; tools/make_speech_corpus.py --sample)"]
    lines += [f"{a:.4f} {b:.4f} {p}" for a, b, p in phones]
    (out_dir / "sample_phones.txt").write_text("\n".join(lines) + "\n")
    print(f"{out_dir / 'sample.wav'}: {len(x) / rate:.2f} s at {rate} Hz")


def espeak_one(args) -> dict | None:
    """Speak one sentence with espeak-ng and align it; returns the index entry or None."""
    voice, uid, text, out, split = args
    import re

    import soundfile as sf
    from scipy.signal import resample_poly
    from fractions import Fraction

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "e.wav"
        subprocess.run(["espeak-ng", "-v", voice, "-w", str(raw), text], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        x, rate = sf.read(raw, dtype="float32")
    fr = Fraction(16000, rate)
    y = resample_poly(x.astype(np.float64), fr.numerator, fr.denominator)
    pad = np.zeros(4800)
    y = np.concatenate([pad, y, pad])
    y *= 0.5 / max(1e-9, float(np.abs(y).max()))
    pcm = (np.clip(y, -1, 1) * 32767).astype("<i2")
    words = " ".join(re.findall(r"[a-z']+", text.lower()))
    from pocketsphinx import Decoder
    try:
        d = Decoder(samprate=16000, bestpath=False, loglevel="FATAL", beam=1e-80, wbeam=1e-60,
                    pbeam=1e-80)          # wide beams: far fewer rejected utterances
        d.set_align_text(words)
        for second in (False, True):
            if second:
                d.set_alignment()
            d.start_utt()
            d.process_raw(pcm.tobytes(), full_utt=True)
            d.end_utt()
        phones = [(ph.start / 100, (ph.start + ph.duration) / 100, ph.name.lower())
                  for w in d.get_alignment() for ph in w]
    except Exception:  # noqa: BLE001 - an utterance the aligner rejects is skipped
        return None
    if not phones:
        return None
    sf.write(out / f"{uid}.wav", pcm, 16000, subtype="PCM_16")
    segs = "#\n" + "".join(f"{b:.4f} 100 {'pau' if p == 'sil' else p}\n" for a, b, p in phones)
    (out / f"{uid}.segs").write_text(segs)
    tg = targets_for(read_segs(out / f"{uid}.segs"), len(pcm), 16000)
    write_targets(out / uid, tg)
    return {"id": uid, "voice": "espeak:" + voice, "stretch": 1.0, "text": text,
            "split": split, "frames": int(len(tg["fap"])), "rate": 16000}


def make_espeak(out: Path, sentences, split, voices, heldout, jobs) -> list:
    from concurrent.futures import ProcessPoolExecutor

    work = []
    for voice in voices + heldout:
        tag = "".join(c if c.isalnum() else "_" for c in voice)
        for i, text in enumerate(sentences):
            sp = "heldout_voice" if voice in heldout else split[i]
            if voice in heldout and split[i] != "test":
                continue            # held-out voice: the held-out sentences only
            work.append((voice, f"es_{tag}_{i:04d}", text, out, sp))
    with ProcessPoolExecutor(jobs) as ex:
        entries = [e for e in ex.map(espeak_one, work, chunksize=8) if e is not None]
    for e in entries:
        e["sentence"] = int(e["id"].rsplit("_", 1)[1])
    print(f"espeak-ng: {len(entries)} of {len(work)} utterances aligned")
    return entries


def video_target_one(job) -> str | None:
    """The paper's route for one utterance: render a marker video of its phone-derived target
    FAPs (tools/make_marker_video.py), estimate the FAPs back from the video with
    ``fapkit video2fap`` (paper section 3) and save them as ``<id>.video.npz``."""
    out, uid = job
    import fapkit
    from fapkit.speech.network import OUTPUT_FAPS
    from fapkit.stream import FapSequence, normalization_scale

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import make_marker_video as mmv

    with np.load(out / f"{uid}.npz") as z:
        tg = {k: z[k] for k in z.files}
    scale = normalization_scale()
    tracks = {n: tg["fap"][:, i] * scale[n - 1] for i, n in enumerate(OUTPUT_FAPS)}
    seq = FapSequence.from_tracks(tracks, float(tg["fps"]))
    with tempfile.TemporaryDirectory() as tmp:
        paths = mmv.make_video(Path(tmp) / "u.mp4", truth=seq)
        est_path = Path(tmp) / "u.est.fap"
        r = subprocess.run([sys.executable, "-m", "fapkit.cli.main", "video2fap", str(paths["video"]),
                            "-o", str(est_path), "--camera", str(paths["camera"]),
                            "--faps", ",".join(map(str, OUTPUT_FAPS)), "--quiet"],
                           capture_output=True, text=True)
        if r.returncode != 0:
            print(f"{uid}: video2fap failed: {r.stderr.strip()[-200:]}", file=sys.stderr)
            return None
        est = fapkit.read(est_path)
    held = est.held()
    if len(held) != len(tg["fap"]):
        return None
    tg["fap"] = np.stack([held[:, n - 1] / scale[n - 1] for n in OUTPUT_FAPS], axis=1).astype(np.float32)
    np.savez_compressed(out / f"{uid}.video.npz", **tg)
    return uid


def make_video_targets(out: Path, n: int, jobs: int) -> None:
    """``--video-targets N``: the paper's route for N training utterances of the Festival voices."""
    from concurrent.futures import ProcessPoolExecutor

    index = json.loads((out / "corpus.json").read_text())
    pool = [e for e in index if e["split"] == "train" and not e["voice"].startswith("espeak:")]
    pick = pool[:: max(1, len(pool) // n)][:n]
    with ProcessPoolExecutor(jobs) as ex:
        done = set(u for u in ex.map(video_target_one, [(out, e["id"]) for e in pick]) if u)
    for e in index:
        if e["id"] in done:
            e["video_targets"] = True
    (out / "corpus.json").write_text(json.dumps(index, indent=1))
    frames = sum(e["frames"] for e in index if e.get("video_targets"))
    print(f"video targets: {len(done)} of {len(pick)} utterances, {frames} frames")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--sentences", type=int, default=360)
    ap.add_argument("--voices", default="kal,slt,ked")
    ap.add_argument("--heldout-voice", default="ked")
    ap.add_argument("--stretches", default="1.0,1.25",
                    help="Festival Duration_Stretch values for the training voices")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sample", action="store_true",
                    help="write only the bundled demo sample (sample.wav + sample_phones.txt) to OUT")
    ap.add_argument("--espeak", default="", help="espeak-ng training voices, comma separated")
    ap.add_argument("--espeak-heldout", default="", help="espeak-ng voices for evaluation only")
    ap.add_argument("--espeak-only", action="store_true",
                    help="add the espeak-ng voices to an existing corpus.json, no Festival")
    ap.add_argument("--video-targets", type=int, default=0, metavar="N",
                    help="for an existing corpus: the paper's route (marker video of the targets "
                         "-> fapkit video2fap -> <id>.video.npz) for N training utterances")
    ap.add_argument("--retarget", action="store_true",
                    help="for an existing corpus: rewrite the targets from the .segs files")
    ap.add_argument("--pause-closure", type=float, default=None, metavar="S",
                    help="pause ramp of the targets in seconds (default: "
                         "fapkit.speech.visemes.PAUSE_CLOSURE_S; 0 = none)")
    args = ap.parse_args(argv)
    import soundfile as sf

    global PAUSE_CLOSURE
    PAUSE_CLOSURE = args.pause_closure
    if args.retarget:
        retarget(args.out)
        return 0

    if args.video_targets:
        make_video_targets(args.out, args.video_targets, args.jobs)
        return 0

    if args.sample:
        make_sample(args.out)
        return 0

    args.out.mkdir(parents=True, exist_ok=True)
    sentences = make_sentences(args.sentences, args.seed)
    split = ["test" if i % 7 == 0 else "train" for i in range(len(sentences))]
    if args.espeak_only:
        index = json.loads((args.out / "corpus.json").read_text())
        remake = {"espeak:" + v for v in (args.espeak + "," + args.espeak_heldout).split(",") if v}
        index = [e for e in index if e["voice"] not in remake]     # other voices are kept
        index += make_espeak(args.out, sentences, split, [v for v in args.espeak.split(",") if v],
                             [v for v in args.espeak_heldout.split(",") if v], args.jobs)
        (args.out / "corpus.json").write_text(json.dumps(index, indent=1))
        summarise(index)
        return 0
    jobs = []
    for voice in args.voices.split(","):
        stretches = [1.0] if voice == args.heldout_voice else [float(s) for s in args.stretches.split(",")]
        for st in stretches:
            items = []
            for i, text in enumerate(sentences):
                if voice == args.heldout_voice or split[i] == "test":
                    if st != stretches[0]:
                        continue
                items.append((f"{voice}_s{int(st * 100)}_{i:04d}", text))
            # chunks so both cores stay busy
            for c in range(0, len(items), 60):
                jobs.append((voice, items[c:c + 60], st))
    with ThreadPoolExecutor(args.jobs) as ex:
        list(ex.map(lambda j: synth_voice(j[0], j[1], args.out, j[2]), jobs))
    index = []
    for voice, items, st in jobs:
        for uid, text in items:
            i = int(uid.rsplit("_", 1)[1])
            wav = args.out / f"{uid}.wav"
            info = sf.info(str(wav))
            phones = read_segs(args.out / f"{uid}.segs")
            tg = targets_for(phones, info.frames, info.samplerate)
            write_targets(args.out / uid, tg)
            index.append({"id": uid, "voice": voice, "stretch": st, "sentence": i, "text": text,
                          "split": "heldout_voice" if voice == args.heldout_voice else split[i],
                          "frames": int(len(tg["fap"])), "rate": info.samplerate})
    if args.espeak or args.espeak_heldout:
        index += make_espeak(args.out, sentences, split, [v for v in args.espeak.split(",") if v],
                             [v for v in args.espeak_heldout.split(",") if v], args.jobs)
    (args.out / "corpus.json").write_text(json.dumps(index, indent=1))
    summarise(index)
    return 0


def summarise(index) -> None:
    by = {}
    for e in index:
        by.setdefault((e["voice"], e["split"]), 0)
        by[(e["voice"], e["split"])] += e["frames"]
    for k, v in sorted(by.items()):
        print(f"{k[0]:24s} {k[1]:14s} {v:7d} frames")


if __name__ == "__main__":
    sys.exit(main())
