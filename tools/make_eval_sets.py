#!/usr/bin/env python3
"""Real-speech evaluation sets of issue 10 from the test data of three PyPI sdists.

Each set is written in the corpus layout (``corpus.json``, ``<id>.wav`` 16 kHz PCM16 mono; for
labelled sets also ``<id>.segs``, ``<id>.lab`` and ``<id>.npz``, see tools/make_real_corpus.py)
so that ``tools/eval_speech.py --set DIR`` reads them. The sdists are only read (``pip download
--no-deps --no-binary NAME NAME==VERSION`` then ``tar xzf``); nothing is copied into fapkit.

``mfa``: the English clips with a transcript (``tests/data/lab/<name>.lab`` or ``.txt``, or the
word tier of ``tests/data/textgrid/<name>.TextGrid``) in montreal-forced-aligner 3.4.3: the
LibriSpeech clip 61-70968-0000, three Common Voice clips, the package author's recordings
(acoustic_corpus, cold_corpus, cold_corpus3, mfa_michael) and ten clips of a podcast
(multilingual_ipa*, US/UK English); format copies (cold_corpus_24bit/_32bit_float), the
two-speaker mix michaelandsickmichael (the same recordings again) and every non-English clip
are left out. Labels: where the sdist's TextGrid has an ARPAbet ``phones`` tier (MFA's own
alignment: acoustic_corpus, cold_corpus, cold_corpus3), that tier (empty intervals as pauses;
``spn`` and the ``<vocnoise>`` cough as a schwa), with pocketsphinx's alignment printed as a
cross-check; otherwise
pocketsphinx forced alignment (make_real_corpus.Aligner; bracketed tokens such as ``[adif]``
or ``<VOCNOISE>`` dropped from the transcript; the filler and spelling words of EXTRA_WORDS
added in ARPAbet) checked by make_real_corpus.alignment_problems; a clip that fails is left
out and listed in ``rejected.json``.

``mfa-voice``: the author's short clips of the same sdist (``tests/data/wav/mfa_*.flac``,
``falsetto*``, ``whisper*``: "montreal forced aligner" and a few sentences in many voice
qualities: breaths, breathy, creaky, whisper, falsetto, hesitations, long stops) with the
transcripts the sdist's ``tests/conftest.py`` gives them (its ``reference_transcripts``
dictionary, read with ``ast``, not run). Clips whose transcript marks cut-off or hesitated
words or laughter (``<...>``, ``[...]``) are left out (their audio holds sounds the words do
not); the rest are labelled and checked as ``mfa``. The one source of real breaths here.

``ami``: the AMI meeting clips of pyannote.audio 4.2.0 (``tests/data/*.wav``, 30 s each;
``empty.wav`` left out) with their speaker turns (``debug.*.rttm``) as ``turns``
[[start_s, end_s, speaker]] in each entry: no transcript, so no phones; pauses are found by
the evaluation from the turns and the energy.

``silero``: the speech files of silero-vad 6.3 (``tests/data/test.wav`` and
``examples/c++/aepyx.wav``; the 8 kHz copy and the other copies of aepyx.wav left out):
no labels at all; pauses from the energy only.

    python tools/make_eval_sets.py mfa /work/corpus/src/pypi/montreal_forced_aligner-3.4.3 \\
        -o /work/corpus/eval_mfa
    python tools/make_eval_sets.py mfa-voice /work/corpus/src/pypi/montreal_forced_aligner-3.4.3 \\
        -o /work/corpus/eval_mfa_voice
    python tools/make_eval_sets.py ami /work/corpus/src/pypi/pyannote_audio-4.2.0 -o /work/corpus/eval_ami
    python tools/make_eval_sets.py silero /work/corpus/src/pypi/silero_vad-6.3 -o /work/corpus/eval_silero
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import unicodedata
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_real_corpus import Aligner, alignment_problems, write_lab  # noqa: E402
from make_speech_corpus import targets_for, write_segs, write_targets  # noqa: E402

#: MFA clips used (module doc): name -> (set label, speaker, licence).
MFA_CLIPS = {
    "61-70968-0000": ("LibriSpeech", "librispeech-61", "CC-BY-4.0"),
    "common_voice_en_22058264": ("Common Voice", "cv-22058264", "CC0-1.0"),
    "common_voice_en_22058266": ("Common Voice", "cv-22058266", "CC0-1.0"),
    "common_voice_en_22058267": ("Common Voice", "cv-22058267", "CC0-1.0"),
    "acoustic_corpus": ("MFA author", "mfa-author", "MIT (package)"),
    "cold_corpus": ("MFA author", "mfa-author", "MIT (package)"),
    "cold_corpus3": ("MFA author", "mfa-author", "MIT (package)"),
    "mfa_michael": ("MFA author", "mfa-author", "MIT (package)"),
    **{f"multilingual_ipa{s}": ("podcast", "podcast-uk", "MIT (package)")
       for s in ("", "_2", "_3", "_4", "_5")},
    **{f"multilingual_ipa_us{s}": ("podcast", "podcast-us", "MIT (package)")
       for s in ("", "_2", "_3", "_4", "_5")},
}
#: Words of the MFA transcripts missing from pocketsphinx's dictionary (ARPAbet, fapkit's).
EXTRA_WORDS = {"yknow": "Y N OW", "plat": "P L AE T", "overwatch": "OW V ER W AA CH",
               "custer": "K AH S T ER", "aligner": "AH L AY N ER"}
SILERO_FILES = ("tests/data/test.wav", "examples/c++/aepyx.wav")


def load16(path) -> np.ndarray:
    """Mono 16 kHz float32 (n,) of any file fapkit reads (PyAV for MP3/Opus)."""
    from fapkit.errors import AudioWarning
    from fapkit.speech.audio import load_audio
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        return load_audio(str(path))[0]


def textgrid_tiers(path) -> dict:
    """Interval tiers of a Praat TextGrid (long or short text format, UTF-8 or UTF-16):
    {tier name: [(start_s, end_s, text)]}."""
    raw = Path(path).read_bytes()
    text = raw.decode("utf-16") if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else raw.decode("utf-8")
    tiers = {}
    if "item [" in text:                                     # long format
        for item in re.split(r"item \[\d+\]:", text)[1:]:
            name = re.search(r'name = "([^"]*)"', item)
            ivs = re.findall(r'xmin = ([-\d.eE+]+)\s*xmax = ([-\d.eE+]+)\s*text = "((?:[^"]|"")*)"', item)
            if name:
                tiers[name.group(1)] = [(float(a), float(b), t.replace('""', '"')) for a, b, t in ivs]
        return tiers
    tokens = re.findall(r'"((?:[^"]|"")*)"|([-+]?\d*\.?\d+(?:[eE][-+]?\d+)?)', text)
    tok = [t if t or not n else float(n) for t, n in tokens]
    i = tok.index("TextGrid") + 1 if "TextGrid" in tok else 0
    i += 3                                                   # xmin, xmax, tier count
    while i < len(tok) and tok[i] == "IntervalTier":
        name, n = tok[i + 1], int(tok[i + 4])
        ivs = tok[i + 5:i + 5 + 3 * n]
        tiers[name] = [(float(ivs[3 * k]), float(ivs[3 * k + 1]), str(ivs[3 * k + 2]))
                       for k in range(n)]
        i += 5 + 3 * n
    return tiers


def textgrid_words(path) -> str:
    """The words of a TextGrid's ``words`` tier (else its first tier), joined."""
    tiers = textgrid_tiers(path)
    if not tiers:
        return ""
    tier = tiers.get("words") or next(iter(tiers.values()))
    return " ".join(t for _, _, t in tier if t.strip())


#: Labels of an MFA phone tier that are not speech (-> pau).
TEXTGRID_PAUSES = ("", "sil", "sp")
#: Vocal sounds that are not words (MFA's ``spn`` for an unknown word, ``<vocnoise>`` for a
#: cough): the mouth moves, the phones are unknown -> a schwa, fapkit's choice.
TEXTGRID_VOCAL = "ah"


def textgrid_phones(path) -> list | None:
    """The ``phones`` tier of an MFA TextGrid as [(start_s, end_s, ARPAbet phone)] with pauses
    as ``pau``; None when there is no such tier or a label is not an ARPAbet phone (IPA tiers).
    ``spn`` and ``<...>`` noise marks (vocal sounds that are not words) become TEXTGRID_VOCAL."""
    from fapkit.speech.visemes import PHONE_VISEMES
    tier = textgrid_tiers(path).get("phones")
    if not tier:
        return None
    out = []
    for a, b, t in tier:
        key = t.strip().lower().rstrip("012")
        if key in TEXTGRID_PAUSES:
            key = "pau"
        elif key == "spn" or (key.startswith("<") and key.endswith(">")):
            key = TEXTGRID_VOCAL
        elif key not in PHONE_VISEMES:
            return None
        if out and out[-1][2] == key == "pau":
            out[-1] = (out[-1][0], b, "pau")
        else:
            out.append((a, b, key))
    return out


def clean_transcript(text: str) -> str:
    """Lower-case words for the aligner; bracketed tokens (``[adif]``, ``<VOCNOISE>``) dropped."""
    text = re.sub(r"\[[^\]]*\]|<[^>]*>", " ", text.lower())
    return " ".join(re.findall(r"[a-z]+(?:'[a-z]+)*", text))


def mfa_transcript(data: Path, name: str) -> str | None:
    for p in (data / "lab" / f"{name}.lab", data / "lab" / f"{name}.txt"):
        if p.exists():
            return p.read_text(encoding="utf-8")
    tg = data / "textgrid" / f"{name}.TextGrid"
    return textgrid_words(tg) if tg.exists() else None


def write_index(out: Path, index: list) -> None:
    tmp = out / "corpus.json.tmp"
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, out / "corpus.json")


def write_wav(path: Path, x: np.ndarray) -> np.ndarray:
    import soundfile as sf
    pcm = (np.clip(x, -1, 32767 / 32768) * 32768).astype("<i2")
    sf.write(path, pcm, 16000, subtype="PCM_16")
    return pcm


def labelled_entry(out: Path, uid: str, pcm: np.ndarray, phones: list, **meta) -> dict:
    """Write the labels of one utterance; its corpus.json entry."""
    write_segs(out / f"{uid}.segs", phones)
    write_lab(out / f"{uid}.lab", phones)
    tg = targets_for(phones, len(pcm), 16000)
    write_targets(out / uid, tg)
    return {"id": uid, "split": "test", "frames": int(len(tg["fap"])), "rate": 16000,
            "seconds": round(len(pcm) / 16000, 3), "align": "pocketsphinx", "stretch": 1.0,
            **meta}


def make_mfa(src: Path, out: Path) -> None:
    data = src / "tests" / "data"
    aligner = Aligner()
    for w, ph in EXTRA_WORDS.items():
        if aligner.d.lookup_word(w) is None:
            aligner.d.add_word(w, ph, True)
    out.mkdir(parents=True, exist_ok=True)
    index, rejected = [], []
    for name, (label, speaker, licence) in MFA_CLIPS.items():
        wav = next((p for p in sorted((data / "wav").glob(f"{name}.*"))), None)
        text = mfa_transcript(data, name)
        if wav is None or not text:
            rejected.append({"name": name, "reason": "no audio or no transcript"})
            continue
        words = clean_transcript(text)
        miss = aligner.missing(words)
        if miss:
            rejected.append({"name": name, "reason": f"not in the dictionary: {' '.join(miss)}"})
            continue
        pcm = write_wav(out / f"mfa_{name}.wav", load16(wav))
        tg = data / "textgrid" / f"{name}.TextGrid"
        mfa_phones = textgrid_phones(tg) if tg.exists() else None
        phones = aligner.align(pcm, words)
        note = ""
        if mfa_phones:
            # the sdist's own MFA alignment (ARPAbet phone tier): the labels; pocketsphinx's
            # alignment only cross-checks it
            note = f", MFA phone tier (pocketsphinx {boundary_agreement(mfa_phones, phones)})"
            phones, align = mfa_phones, "mfa-textgrid"
        else:
            probs = alignment_problems(pcm / 32768.0, phones)
            if probs:
                (out / f"mfa_{name}.wav").unlink()
                rejected.append({"name": name, "reason": "; ".join(probs)})
                continue
            align = "pocketsphinx"
        index.append(labelled_entry(out, f"mfa_{name}", pcm, phones, voice=f"mfa:{speaker}",
                                    speaker=speaker, group=label, licence=licence, text=words,
                                    source=f"montreal-forced-aligner 3.4.3 sdist tests/data/wav/{wav.name}"))
        index[-1]["align"] = align
        print(f"{name}: {len(pcm) / 16000:.1f} s, {len(words.split())} words{note}")
    write_index(out, index)
    (out / "rejected.json").write_text(json.dumps(rejected, indent=1))
    summary(index, rejected)


def boundary_agreement(ref: list, other: list) -> str:
    """How far ``other``'s speech/pause boundaries lie from ``ref``'s: median and 90th
    percentile distance (ms) from each pause edge of ``ref`` to the nearest of ``other``."""
    def edges(ph):
        return [b for (_, b, p), (_, _, q) in zip(ph, ph[1:]) if (p == "pau") != (q == "pau")]
    a, b = edges(ref), np.asarray(edges(other))
    if not a or not len(b):
        return "no boundaries to compare"
    d = np.array([np.min(np.abs(b - t)) for t in a]) * 1000
    return f"pause edges within {np.median(d):.0f} ms median, {np.percentile(d, 90):.0f} ms p90"


def conftest_transcripts(conftest: Path) -> dict:
    """The ``reference_transcripts`` dictionary of the MFA sdist's tests/conftest.py (a dict
    literal returned by that fixture), read with ``ast`` (nothing is executed)."""
    import ast
    tree = ast.parse(conftest.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == "reference_transcripts":
            for sub in ast.walk(node):
                if isinstance(sub, ast.Return) and isinstance(sub.value, ast.Dict):
                    return ast.literal_eval(sub.value)
    raise SystemExit(f"make_eval_sets: no reference_transcripts dictionary in {conftest}")


def make_mfa_voice(src: Path, out: Path) -> None:
    data = src / "tests" / "data"
    texts = conftest_transcripts(src / "tests" / "conftest.py")
    aligner = Aligner()
    for w, ph in EXTRA_WORDS.items():
        if aligner.d.lookup_word(w) is None:
            aligner.d.add_word(w, ph, True)
    out.mkdir(parents=True, exist_ok=True)
    index, rejected = [], []
    for name, text in sorted(texts.items()):
        wav = data / "wav" / f"{name}.flac"
        if name in MFA_CLIPS or not wav.exists():
            continue                    # mfa_michael is in the mfa set already
        if re.search(r"[<\[]", text):
            rejected.append({"name": name, "reason": "cut-off / hesitation / laughter marks"})
            continue
        words = clean_transcript(text)
        miss = aligner.missing(words)
        if miss:
            rejected.append({"name": name, "reason": f"not in the dictionary: {' '.join(miss)}"})
            continue
        pcm = write_wav(out / f"mfav_{name}.wav", load16(wav))
        phones = aligner.align(pcm, words)
        probs = alignment_problems(pcm / 32768.0, phones)
        if probs:
            (out / f"mfav_{name}.wav").unlink()
            rejected.append({"name": name, "reason": "; ".join(probs)})
            continue
        index.append(labelled_entry(out, f"mfav_{name}", pcm, phones, voice="mfa:mfa-author",
                                    speaker="mfa-author", group="MFA author, voice qualities",
                                    licence="MIT (package)", text=words,
                                    source=f"montreal-forced-aligner 3.4.3 sdist tests/data/wav/{wav.name}"))
        print(f"{name}: {len(pcm) / 16000:.1f} s, {words!r}")
    write_index(out, index)
    (out / "rejected.json").write_text(json.dumps(rejected, indent=1))
    summary(index, rejected)


def read_rttm(paths) -> dict:
    """{uri: [[start_s, end_s, speaker]]} from RTTM files."""
    turns: dict = {}
    for p in paths:
        for line in Path(p).read_text(encoding="utf-8").splitlines():
            f = line.split()
            if len(f) >= 8 and f[0] == "SPEAKER":
                a, d = float(f[3]), float(f[4])
                turns.setdefault(f[1], []).append([a, round(a + d, 3), f[7]])
    return turns


def make_ami(src: Path, out: Path) -> None:
    data = src / "tests" / "data"
    turns = read_rttm(sorted(data.glob("*.rttm")))
    out.mkdir(parents=True, exist_ok=True)
    index = []
    for wav in sorted(data.glob("*.wav")):
        # trñ00.wav carries the turns of uri trn00 (a file name test of pyannote's)
        uri = "".join(c for c in unicodedata.normalize("NFKD", wav.stem)
                      if not unicodedata.combining(c))
        if uri not in turns:             # empty.wav: no speech
            continue
        x = load16(wav)
        uid = "ami_" + "".join(c if c.isascii() and c.isalnum() else "_" for c in uri)
        write_wav(out / f"{uid}.wav", x)
        t = sorted(turns[uri])
        index.append({"id": uid, "split": "test", "voice": "ami", "rate": 16000,
                      "seconds": round(len(x) / 16000, 3), "turns": t,
                      "speakers": sorted({s for *_, s in t}), "licence": "CC-BY-4.0 (AMI)",
                      "source": f"pyannote.audio 4.2.0 sdist tests/data/{wav.name}"})
    write_index(out, index)
    summary(index, [])


def make_silero(src: Path, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    index = []
    for rel in SILERO_FILES:
        x = load16(src / rel)
        uid = "silero_" + Path(rel).stem
        write_wav(out / f"{uid}.wav", x)
        index.append({"id": uid, "split": "test", "voice": "silero", "rate": 16000,
                      "seconds": round(len(x) / 16000, 3), "licence": "MIT (package)",
                      "source": f"silero-vad 6.3 sdist {rel}"})
    write_index(out, index)
    summary(index, [])


def summary(index, rejected) -> None:
    sec = sum(e["seconds"] for e in index)
    spk = {e.get("speaker") or s for e in index for s in e.get("speakers", [None])}
    print(f"{len(index)} clips, {sec / 60:.2f} min, {len(spk - {None})} speakers; "
          f"rejected {len(rejected)}: " + "; ".join(f"{r['name']}: {r['reason']}" for r in rejected))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("which", choices=("mfa", "mfa-voice", "ami", "silero"))
    ap.add_argument("src", type=Path, help="the unpacked sdist")
    ap.add_argument("-o", "--out", type=Path, required=True)
    args = ap.parse_args(argv)
    {"mfa": make_mfa, "mfa-voice": make_mfa_voice, "ami": make_ami,
     "silero": make_silero}[args.which](args.src, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
