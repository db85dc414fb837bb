#!/usr/bin/env python3
"""Real-speech corpus from the Debian packages ``drascula`` + ``scummvm-data`` (issue 10).

Drascula: The Vampire Strikes Back (Alcachofa Soft, freeware, Debian main) ships its English
speech as ``/usr/share/scummvm/drascula/en/<prefix><n>.ALS`` clips and its game texts in
``drascula.dat`` (both packages carry a copy; the tool reads the first it finds). Clip ``<n>``
of a character is spoken where the game shows text ``n`` of that character's text table. The
tool unpacks the two ``.deb`` files (``dpkg-deb -x``), pairs clips with texts, resamples to
16 kHz, force-aligns each transcript with pocketsphinx 5.1.1 (its bundled US English model,
10 ms), drops the clips whose alignment fails or looks wrong (rule below), and writes the
corpus layout that ``fapkit train`` and ``fapkit.speech.corpus.read_index`` read:
``<id>.wav`` (16 kHz PCM16), ``<id>.segs`` (phone end times, Festival xlabel), ``<id>.lab``
(the same phones as HTK labels, for ``tools/eval_speech.py --real``), ``<id>.npz`` (targets)
and ``corpus.json``. Nothing of the game is copied into fapkit; the corpus lives outside git.

``.ALS`` (measured on the 783 English clips): a 32-byte header, then unsigned 8-bit PCM,
11,025 Hz, mono (0x80 = zero).

``drascula.dat`` (worked out from its bytes; big-endian): after the non-text tables come text
tables one after another. A table is ``u16 count``, then per language (six: en, es, de, fr,
it, ru in that order) ``u16 size`` (bytes from the size field to the end of the entries),
``count`` entries, and ``u16 0``. An entry is ``u32 length`` (bytes of the entry including
the length field, a multiple of 4) followed by the text, NUL-terminated and NUL-padded
(code page 850-like for the accents; English is ASCII). Entry 0 of the hero's table is empty,
so clip ``n`` is entry ``n``. The first table is found by scanning for the first offset where
a table of at least 100 entries parses exactly in all six languages.

Which table belongs to which clip prefix is not assumed: for every prefix the table whose
text lengths correlate best with the clip durations is taken, if r >= MIN_MATCH_R (measured:
hero 0.85 over 446 clips, the nine other characters 0.89-0.99; prefixes S and F match no
table, r < 0.4, and are dropped; prefix F, 3 clips, is too small to match and dropped).

Transcripts: the English text, upper case -> lower case words (``[a-z']+``); a clip whose
text has digits is dropped (no number expansion), and so is one with a word missing from
pocketsphinx's dictionary, except the few words of EXTRA_WORDS (the game's name and the
drunk's hiccup, spelled in ARPAbet for fapkit).

Alignment check (``alignment_problems``), on 10 ms frames of the 16 kHz audio with energy in
dB re the clip's loudest frame; a clip is dropped when any of these holds:

* the aligner fails (no alignment);
* speech under a pause label: more than 0.25 s of frames labelled ``pau`` whose energy is
  within 20 dB of the peak, at least 50 ms away from any phone (the transcript misses
  words, or the clip holds more than the text);
* silence under phones: more than 25 % of the phone-labelled frames are below -45 dB re the
  peak (words aligned over silence: the clip holds less than the text);
* squeezed alignment: more than 40 % of the phones last the minimum 30 ms of the 3-state
  HMM (the aligner ran out of audio for the text).

Splits (``corpus.json`` ``split``): the characters in HELDOUT_SPEAKERS are never trained on
(split ``heldout_voice``; also written to ``--heldout-out`` as their own corpus); of the other
characters, clip n with n % 10 == 0 is ``test``, n % 10 == 5 is ``val`` (``fapkit train``
selects its epoch there), the rest ``train``. Each entry records ``voice``
(``drascula:<character>``), ``speaker``, ``text``, ``source`` (the clip inside the package),
``seconds`` and ``peak_dbfs``. Rejected clips go to ``rejected.json`` with the reason.

    python tools/make_real_corpus.py --debs /work/corpus/src/debs \\
        --src /work/corpus/src/unpacked -o /work/corpus/real_train \\
        --heldout-out /work/corpus/eval_drascula
"""
from __future__ import annotations

import argparse
import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_speech_corpus import link_or_copy, targets_for, write_segs, write_targets  # noqa: E402

ALS_HEADER = 32
ALS_RATE = 11025
LANGUAGES = ("en", "es", "de", "fr", "it", "ru")
MIN_MATCH_R = 0.8
#: Characters held out of training (evaluation set (b) of issue 10): Von Braun and the barman.
HELDOUT_SPEAKERS = ("VB", "T")
#: Clip prefix -> character name (from the first text of each matched table; used in ids).
CHARACTERS = {"": "hero", "D": "drascula", "B": "drunk", "BJ": "bj", "E": "e", "I": "igor",
              "L": "l", "P": "pianist", "T": "barman", "VB": "vonbraun"}
DEBS = ("drascula", "scummvm-data")
#: Words the CMU dictionary lacks that the texts use often, spelled for fapkit (ARPAbet).
EXTRA_WORDS = {"drascula": "D R AE S K Y UW L AH", "hic": "HH IH K"}


# --- drascula.dat ---------------------------------------------------------------------------

def _entries(data: bytes, p: int, count: int, end: int) -> list | None:
    """``count`` length-prefixed entries from ``p`` that end exactly at ``end``, or None."""
    out = []
    for _ in range(count):
        if p + 4 > end:
            return None
        (length,) = struct.unpack_from(">I", data, p)
        if length < 4 or length % 4 or p + length > end:
            return None
        out.append(data[p + 4:p + length].split(b"\0", 1)[0].decode("latin-1"))
        p += length
    return out if p == end else None


def parse_table(data: bytes, offset: int, n_languages: int = len(LANGUAGES)) -> tuple | None:
    """One text table at ``offset`` (module doc): ([[text] per language], end offset) or None
    when the bytes there are not a table."""
    if offset + 4 > len(data):
        return None
    (count,) = struct.unpack_from(">H", data, offset)
    if count == 0:
        return None
    p, langs = offset + 2, []
    for _ in range(n_languages):
        if p + 2 > len(data):
            return None
        (size,) = struct.unpack_from(">H", data, p)
        texts = _entries(data, p + 2, count, p + size)
        if texts is None or data[p + size:p + size + 2] != b"\0\0":
            return None
        langs.append(texts)
        p += size + 2
    return langs, p


def read_text_tables(data: bytes, min_first: int = 100) -> list:
    """All text tables of a ``drascula.dat``: [[[text] per entry] per language] per table."""
    offset = next((o for o in range(len(data) - 4)
                   if struct.unpack_from(">H", data, o)[0] >= min_first
                   and parse_table(data, o) is not None), None)
    if offset is None:
        raise SystemExit("make_real_corpus: no text table found in drascula.dat")
    tables = []
    while (t := parse_table(data, offset)) is not None:
        tables.append(t[0])
        offset = t[1]
    return tables


# --- clips ----------------------------------------------------------------------------------

def read_als(path) -> np.ndarray:
    """Samples of an ``.ALS`` clip, float64 (n,) in [-1, 1) at ALS_RATE."""
    raw = np.frombuffer(Path(path).read_bytes()[ALS_HEADER:], np.uint8)
    return (raw.astype(np.float64) - 128.0) / 128.0


def clip_table(speech_dir) -> dict:
    """{prefix: {n: path}} of the ``<prefix><n>.ALS`` clips in a directory."""
    out: dict = {}
    for p in sorted(Path(speech_dir).iterdir()):
        m = re.fullmatch(r"([A-Z]*)(\d+)\.ALS", p.name, re.IGNORECASE)
        if m:
            out.setdefault(m.group(1).upper(), {})[int(m.group(2))] = p
    return out


def match_prefixes(durations: dict, tables: list, min_r: float = MIN_MATCH_R,
                   min_clips: int = 8) -> dict:
    """The text table of each clip prefix by duration vs text-length correlation.

    ``durations``: {prefix: {n: seconds}}; ``tables``: English texts per table. Returns
    {prefix: (table index, r, pairs)} for the prefixes of at least ``min_clips`` clips whose
    best r >= ``min_r``; a table only counts when at least 80 % of the prefix's clips have a
    non-empty text in it."""
    out = {}
    for prefix, clips in durations.items():
        best = None
        if len(clips) < min_clips:          # too few clips for the correlation to say anything
            continue
        for ti, texts in enumerate(tables):
            pairs = [(d, len(texts[n])) for n, d in clips.items() if n < len(texts) and texts[n]]
            if len(pairs) < 3 or len(pairs) < 0.8 * len(clips):
                continue
            a = np.asarray(pairs, float)
            if a[:, 0].std() == 0 or a[:, 1].std() == 0:
                continue
            r = float(np.corrcoef(a[:, 0], a[:, 1])[0, 1])
            if best is None or r > best[1]:
                best = (ti, r, len(pairs))
        if best is not None and best[1] >= min_r:
            out[prefix] = best
    return out


def transcript_words(text: str) -> str | None:
    """Lower-case words for the aligner, or None when the text has digits (not expanded)."""
    if re.search(r"\d", text):
        return None
    words = re.findall(r"[a-z]+(?:'[a-z]+)*", text.lower())
    return " ".join(words) or None


def split_of(prefix: str, n: int) -> str:
    """Split of clip ``n`` of a character (module doc)."""
    if prefix in HELDOUT_SPEAKERS:
        return "heldout_voice"
    return "test" if n % 10 == 0 else "val" if n % 10 == 5 else "train"


# --- alignment ------------------------------------------------------------------------------

class Aligner:
    """pocketsphinx 5.1.1 forced alignment with one decoder reused for every clip (the same
    settings and, checked on six clips, the same phones as make_speech_corpus.pocketsphinx_align,
    4-10x faster because the model is loaded once)."""

    def __init__(self):
        from pocketsphinx import Decoder
        self.d = Decoder(samprate=16000, bestpath=False, loglevel="FATAL", beam=1e-80,
                         wbeam=1e-60, pbeam=1e-80)
        for word, phones in EXTRA_WORDS.items():
            if self.d.lookup_word(word) is None:
                self.d.add_word(word, phones, True)

    def missing(self, words: str) -> list:
        """Words of ``words`` that the dictionary lacks."""
        return [w for w in words.split() if self.d.lookup_word(w) is None]

    def align(self, pcm: np.ndarray, words: str) -> list:
        """[(start_s, end_s, phone)], pauses as ``pau``; [] when the aligner fails."""
        try:
            self.d.set_align_text(words)
            for second in (False, True):
                if second:
                    self.d.set_alignment()
                self.d.start_utt()
                self.d.process_raw(np.ascontiguousarray(pcm, "<i2").tobytes(), full_utt=True)
                self.d.end_utt()
            phones = [(ph.start / 100, (ph.start + ph.duration) / 100, ph.name.lower())
                      for w in self.d.get_alignment() for ph in w]
        except Exception:  # noqa: BLE001 - a clip the aligner rejects is dropped
            return []
        return [(a, b, "pau" if p == "sil" else p) for a, b, p in phones]


def frame_energy_db(x16: np.ndarray, hop: int = 160) -> np.ndarray:
    """Energy of 10 ms frames in dB re the loudest frame, float64 (n,)."""
    n = len(x16) // hop
    e = np.mean(np.asarray(x16[:n * hop], np.float64).reshape(n, hop) ** 2, axis=1)
    return 10 * np.log10(np.maximum(e, 1e-12) / max(e.max(), 1e-12))


def alignment_problems(x16: np.ndarray, phones: list) -> list:
    """Reasons (module doc) why an alignment looks wrong; [] when it looks right."""
    if not phones:
        return ["alignment failed"]
    db = frame_energy_db(x16)
    n = len(db)
    label = np.zeros(n, bool)                # frame covered by a phone (not a pause)
    for a, b, p in phones:
        if p != "pau":
            label[int(round(a * 100)):int(round(b * 100))] = True
    label = label[:n]
    near = np.convolve(label, np.ones(11), "same") > 0     # within 50 ms of a phone
    problems = []
    loud_pause = float(np.sum(~near & (db > -20))) / 100
    if loud_pause > 0.25:
        problems.append(f"speech under pause labels ({loud_pause:.2f} s within 20 dB of the peak)")
    if label.any():
        quiet = float(np.mean(db[label] < -45))
        if quiet > 0.25:
            problems.append(f"silence under phones ({100 * quiet:.0f} % of phone frames below -45 dB)")
    durs = [b - a for a, b, p in phones if p != "pau"]
    if durs:
        squeezed = float(np.mean(np.asarray(durs) <= 0.0301))
        if squeezed > 0.4:
            problems.append(f"squeezed alignment ({100 * squeezed:.0f} % of phones at 30 ms)")
    return problems


def write_lab(path: Path, phones) -> None:
    """Phones as HTK labels (100 ns units), the layout of tools/align_real_speech.py."""
    path.write_text("".join(f"{round(a * 1e7)} {round(b * 1e7)} {p}\n" for a, b, p in phones))


# --- main -----------------------------------------------------------------------------------

def unpack(debs: Path, src: Path) -> None:
    """``dpkg-deb -x`` every ``.deb`` of DEBS found in ``debs`` into ``src``."""
    for name in DEBS:
        found = sorted(debs.glob(f"{name}_*.deb"))
        if not found:
            raise SystemExit(f"make_real_corpus: no {name}_*.deb in {debs} "
                             f"(get it with: apt-get download {' '.join(DEBS)})")
        subprocess.run(["dpkg-deb", "-x", str(found[-1]), str(src)], check=True)


def find_data(src: Path) -> tuple:
    """(the English speech directory, drascula.dat) inside the unpacked packages."""
    speech = src / "usr/share/scummvm/drascula/en"
    dats = [p for p in (src / "usr/share/scummvm/drascula.dat", speech / "drascula.dat")
            if p.exists()]
    if not speech.is_dir() or not dats:
        raise SystemExit(f"make_real_corpus: {src} holds no drascula/en clips or drascula.dat")
    return speech, dats[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--debs", type=Path, help="directory with drascula_*.deb and "
                                              "scummvm-data_*.deb (unpacked into --src)")
    ap.add_argument("--src", type=Path, required=True, help="unpacked package tree")
    ap.add_argument("-o", "--out", type=Path, required=True, help="corpus directory")
    ap.add_argument("--heldout-out", type=Path,
                    help="also write the held-out characters as a corpus of their own here")
    ap.add_argument("--limit", type=int, default=0, help="clips per character (0 = all; tests)")
    args = ap.parse_args(argv)
    if args.debs:
        unpack(args.debs, args.src)
    speech, dat = find_data(args.src)
    tables = [t[0] for t in read_text_tables(dat.read_bytes())]       # English texts
    clips = clip_table(speech)
    durations = {pre: {n: (p.stat().st_size - ALS_HEADER) / ALS_RATE for n, p in c.items()}
                 for pre, c in clips.items()}
    match = match_prefixes(durations, tables)
    for pre in sorted(clips):
        m = match.get(pre)
        print(f"prefix {pre or '(none)':>6}: {len(clips[pre]):3d} clips, "
              f"{sum(durations[pre].values()) / 60:5.1f} min -> "
              + (f"table {m[0]} (r {m[1]:.2f} over {m[2]} clips)" if m else "no table, dropped"))

    from scipy.signal import resample_poly
    import soundfile as sf

    args.out.mkdir(parents=True, exist_ok=True)
    aligner = Aligner()
    index, rejected = [], []
    for pre, (ti, _, _) in sorted(match.items()):
        texts = tables[ti]
        items = sorted(clips[pre].items())[: args.limit or None]
        for n, path in items:
            source = f"drascula/en/{path.name}"
            text = texts[n] if n < len(texts) else ""
            words = transcript_words(text) if text else None
            reason = ("no text" if not text else "digits in the text" if words is None else None)
            if reason is None and (miss := aligner.missing(words)):
                reason = f"not in the dictionary: {' '.join(miss)}"
            if reason is None:
                x = read_als(path)
                y = resample_poly(x, 640, 441)             # 11,025 -> 16,000 Hz
                pcm = (np.clip(y, -1, 32767 / 32768) * 32768).astype("<i2")
                phones = aligner.align(pcm, words)
                probs = alignment_problems(pcm / 32768.0, phones)
                reason = "; ".join(probs) or None
            if reason:
                rejected.append({"source": source, "speaker": pre or "hero", "text": text,
                                 "reason": reason})
                continue
            uid = f"dr_{CHARACTERS.get(pre, pre.lower())}_{n:04d}"
            sf.write(args.out / f"{uid}.wav", pcm, 16000, subtype="PCM_16")
            write_segs(args.out / f"{uid}.segs", phones)
            write_lab(args.out / f"{uid}.lab", phones)
            tg = targets_for(phones, len(pcm), 16000)
            write_targets(args.out / uid, tg)
            peak = float(np.abs(pcm).max()) / 32768
            index.append({"id": uid, "voice": f"drascula:{CHARACTERS.get(pre, pre)}",
                          "speaker": pre or "hero", "split": split_of(pre, n), "text": text,
                          "source": source, "frames": int(len(tg["fap"])), "rate": 16000,
                          "seconds": round(len(pcm) / 16000, 3),
                          "peak_dbfs": round(20 * np.log10(max(peak, 1e-9)), 1),
                          "align": "pocketsphinx", "stretch": 1.0})
    tmp = args.out / "corpus.json.tmp"
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, args.out / "corpus.json")
    (args.out / "rejected.json").write_text(json.dumps(rejected, indent=1))
    if args.heldout_out:
        write_subset(args.out, args.heldout_out, [e for e in index if e["split"] == "heldout_voice"])
    summarise(index, rejected)
    return 0


def write_subset(src: Path, dst: Path, entries: list) -> None:
    """A corpus of ``entries`` of ``src`` in ``dst`` (files hard-linked, copied across devices)."""
    dst.mkdir(parents=True, exist_ok=True)
    for e in entries:
        for suffix in (".wav", ".segs", ".lab", ".npz", ".fap"):
            a = src / f"{e['id']}{suffix}"
            if a.exists():
                link_or_copy(a, dst / f"{e['id']}{suffix}")
    (dst / "corpus.json").write_text(json.dumps(entries, indent=1))


def summarise(index: list, rejected: list) -> None:
    by: dict = {}
    for e in index:
        s = by.setdefault((e["speaker"], e["split"]), [0, 0.0])
        s[0] += 1
        s[1] += e["seconds"]
    for (spk, split), (n, sec) in sorted(by.items()):
        print(f"{spk:>5} {split:>13}: {n:4d} clips {sec / 60:6.2f} min")
    reasons: dict = {}
    for r in rejected:
        key = r["reason"].split(" (")[0].split(":")[0]
        reasons[key] = reasons.get(key, 0) + 1
    print(f"kept {len(index)} clips ({sum(e['seconds'] for e in index) / 60:.1f} min), "
          f"dropped {len(rejected)}: " + ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())))


if __name__ == "__main__":
    sys.exit(main())
