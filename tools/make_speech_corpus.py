#!/usr/bin/env python3
"""Build the synthetic speech-to-FAP training corpus (issue 4).

No offline recording pairs real speech with measured mouth motion
(shared/reference/offline-resources.md), so the corpus is synthetic: Festival speaks
fapkit's own sentences (generated combinatorially below; no copyrighted text) with several
free voices and gives the phone timings; phones map to MPEG-4 visemes and visemes to
coarticulated trajectories of FAPs 3, 6, 7, 12, 13 (fapkit.speech.visemes, dominance
functions). Each utterance gives ``<id>.wav`` (Festival's output as is), ``<id>.segs`` (phone end
times), ``<id>.npz`` (targets, see ``write_targets``) and ``<id>.fap`` when the text codec exists.

Splits (``split_of``): sentence i is ``test`` when i % 7 == 0 (held-out sentences, reported
only), ``val`` when i % 7 == 3 (held-out sentences for model selection: ``fapkit train`` picks
its epoch there, and training options are chosen there) and ``train`` otherwise; ``test`` and
``val`` sentences are spoken at the first ``--stretches`` value only. The voice named by
``--heldout-voice`` is spoken only for evaluation (all sentences), an ``--espeak-heldout``
voice speaks the ``test`` sentences, an ``--espeak-val-voice`` voice the ``val`` sentences (an
unheard voice that options may be chosen on). ``corpus.json`` lists utterances with voice, split,
sentence and frame count.

Needs Debian packages ``festival festvox-kallpc16k festvox-kdlpc16k festvox-us-slt-hts``.

espeak-ng voices (``--espeak``, ``--espeak-heldout``; Debian ``espeak-ng`` / ``libespeak-ng1``
1.51) add speakers with other acoustics. espeak-ng is GPL-3: it is a development-time tool
here, nothing of it ships with fapkit, and the ``fapkit`` package never imports or loads it
(only this script does). The offline-resources notes advise using espeak-ng as an external
program only; loading its shared library from this development script still puts no GPL code
into fapkit (nothing of espeak-ng is in the repository, the package or its data, and nothing is
distributed combined with it). ``--align pocketsphinx`` keeps to the external program. ``--align espeak`` (the default) loads ``libespeak-ng.so.1`` with
ctypes (``espeak_synth``; constants and the ``espeak_EVENT`` layout from speak_lib.h, API
revision 12) and takes the phone timings from the synthesiser itself: its phoneme events give
the output sample at which each phoneme starts, so the labels are exact (``espeak_phones``;
espeak-ng's phoneme mnemonics map to the ARPAbet set of fapkit.speech.visemes by
``ESPEAK_PHONES``). Each utterance is spoken in a fresh forked process: the library keeps state
from one utterance to the next, and a fresh one gives exactly the samples that
``espeak-ng -v VOICE -w`` writes. ``--align pocketsphinx`` is the older route: the
``espeak-ng`` program speaks and pocketsphinx 5.1.1 (``pip install pocketsphinx==5.1.1``, BSD)
force-aligns the transcript (10 ms resolution; the acoustic-model mismatch on formant speech
put 7-13 % of the silence labels on speech; utterances it rejects are skipped). Either way the
audio is resampled to 16 kHz, padded with 0.3 s of silence at both ends, peak-normalised and
written as ``<id>.wav`` with ``<id>.segs`` like Festival's.

    python tools/make_speech_corpus.py /work/corpus/synth2 --sentences 360
    python tools/make_speech_corpus.py /work/corpus/synth2 --sentences 360 --espeak-only \\
        --espeak en-us+m3,en-gb+f2,en-us+f4 --espeak-heldout en-gb-scotland+m1
    python tools/make_speech_corpus.py /work/corpus/synth2 --sentences 360 \\
        --reuse-festival /work/corpus/synth --espeak en-us+m3,en-gb+f2,en-us+f4 \\
        --espeak-heldout en-gb-scotland+m1
    python tools/make_speech_corpus.py /work/corpus/synth2 --video-targets 120
    python tools/make_speech_corpus.py /work/corpus/synth2 --retarget
    python tools/make_speech_corpus.py /work/corpus/synth2 --check-labels

``--reuse-festival SRC`` takes the Festival utterances of an existing corpus instead of speaking
them again: ``.wav`` and ``.segs`` are hard-linked (copied across file systems), the split is
set by the current rule (``split_of``; a ``val`` sentence keeps its first stretch only) and
the targets are written afresh; SRC is not changed.

``--retarget`` rewrites every ``<id>.npz`` / ``<id>.fap`` of an existing corpus from its
``<id>.segs`` and audio length with the current coarticulation model
(fapkit.speech.visemes; ``--pause-closure S`` sets the pause ramp, 0 = the model of the first
shipped weights): the same targets a fresh run would write, without speaking anything again.

``--check-labels`` prints, per voice, the share of frames labelled silence whose block energy
is within 20 dB of the running speech peak (the audio says speech where the labels say
silence; as the "silence with speech energy" column of tools/eval_speech.py).

``--video-targets`` is the paper's own route (section 5): the targets are rendered as a marker
video of the generic head (tools/make_marker_video.py) and estimated back with the video
estimator (``fapkit video2fap``); ``fapkit train --targets video`` then trains on those.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import shutil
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


def split_of(i: int) -> str:
    """Split of sentence ``i`` (module doc): "test" (i % 7 == 0, reported only), "val"
    (i % 7 == 3, model selection) or "train"."""
    return "test" if i % 7 == 0 else "val" if i % 7 == 3 else "train"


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
    plus ``base.fap`` through fapkit.write when the text codec is available. Existing files are
    replaced, not written into (a hard link to another corpus stays as it was)."""
    for suffix in (".npz", ".fap"):
        base.with_suffix(suffix).unlink(missing_ok=True)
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


# ---------------------------------------------------------------------------------------------
# espeak-ng through its C library (ctypes), for exact phone timings (module doc). GPL-3 code is
# only loaded here, at corpus-making time; fapkit itself never touches it.

#: libespeak-ng of Debian's libespeak-ng1 1.51 (``--espeak-lib``).
ESPEAK_LIB = "/usr/lib/x86_64-linux-gnu/libespeak-ng.so.1"
# speak_lib.h (ESPEAK_API_REVISION 12): espeak_AUDIO_OUTPUT, espeak_EVENT_TYPE, option and
# flag bits.
_AUDIO_OUTPUT_SYNCHRONOUS = 2            # as RETRIEVAL (callback gets the audio), returns when done
_INITIALIZE_PHONEME_EVENTS = 0x0001      # espeakEVENT_PHONEME events, eSpeak mnemonics (not IPA)
_EVENT_LIST_TERMINATED = 0
_EVENT_PHONEME = 7
_POS_CHARACTER = 1
_CHARS_AUTO = 0
_ENDPAUSE = 0x1000                       # the sentence pause at the end, as the espeak-ng program
_espeak_used = False


def _espeak_types():
    import ctypes

    class EventId(ctypes.Union):
        _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p),
                    ("string", ctypes.c_char * 8)]        # phoneme name, NUL-terminated if < 8

    class Event(ctypes.Structure):        # espeak_EVENT
        _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                    ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                    ("audio_position", ctypes.c_int),   # ms
                    ("sample", ctypes.c_int),           # output samples before the event
                    ("user_data", ctypes.c_void_p), ("id", EventId)]

    class Voice(ctypes.Structure):        # espeak_VOICE
        _fields_ = [("name", ctypes.c_char_p), ("languages", ctypes.c_char_p),
                    ("identifier", ctypes.c_char_p), ("gender", ctypes.c_ubyte),
                    ("age", ctypes.c_ubyte), ("variant", ctypes.c_ubyte), ("xx1", ctypes.c_ubyte),
                    ("score", ctypes.c_int), ("spare", ctypes.c_void_p)]

    return Event, Voice


def espeak_synth(voice: str, text: str, lib_path: str = ESPEAK_LIB) -> tuple:
    """Speak ``text`` with libespeak-ng in this process.

    Once per process: the library keeps state (intonation, wave generator) from one utterance to
    the next, so every utterance is spoken in a fresh process (``make_espeak`` forks one per
    utterance); then the samples are those of ``espeak-ng -v voice -w``.

    Returns
    -------
    samples : ndarray, int16 (n,)
        The synthesiser's output at ``rate``.
    rate : int
        Sample rate, Hz (22050 for espeak-ng 1.51).
    phonemes : list of (int, str)
        (start sample, eSpeak phoneme mnemonic) of every phoneme event, in output order.
    """
    import ctypes

    global _espeak_used
    if _espeak_used:
        raise RuntimeError("espeak_synth: once per process (libespeak-ng keeps state between "
                           "utterances; speak each in a fresh process)")
    _espeak_used = True
    Event, Voice = _espeak_types()
    lib = ctypes.CDLL(lib_path)
    lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
    lib.espeak_SetVoiceByProperties.argtypes = [ctypes.POINTER(Voice)]
    lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int,
                                 ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
    callback_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                                     ctypes.POINTER(Event))
    chunks, phonemes = [], []

    def on_synth(wav, n, events):
        if wav and n > 0:
            chunks.append(np.ctypeslib.as_array(wav, (n,)).copy())
        k = 0
        while events[k].type != _EVENT_LIST_TERMINATED:
            if events[k].type == _EVENT_PHONEME:
                phonemes.append((int(events[k].sample),
                                 bytes(events[k].id.string).split(b"\0", 1)[0].decode()))
            k += 1
        return 0                                  # continue

    keep = callback_type(on_synth)                # referenced until synthesis is done
    rate = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None, _INITIALIZE_PHONEME_EVENTS)
    if rate <= 0:
        raise RuntimeError(f"{lib_path}: espeak_Initialize failed ({rate})")
    lib.espeak_SetSynthCallback(keep)
    # As the espeak-ng program: a voice file name first, else the language (e.g. "en-gb+f2").
    if lib.espeak_SetVoiceByName(voice.encode()) != 0:
        sel = Voice()
        sel.languages = voice.encode()
        if lib.espeak_SetVoiceByProperties(ctypes.byref(sel)) != 0:
            raise RuntimeError(f"espeak-ng has no voice {voice!r}")
    data = text.encode() + b"\0"
    err = lib.espeak_Synth(data, len(data), 0, _POS_CHARACTER, 0, _CHARS_AUTO | _ENDPAUSE,
                           None, None)
    if err != 0:
        raise RuntimeError(f"espeak_Synth failed ({err}) on {text!r}")
    x = np.concatenate(chunks) if chunks else np.zeros(0, np.int16)
    return x.astype(np.int16), int(rate), phonemes


# eSpeak phoneme mnemonic -> ARPAbet phone(s) of fapkit.speech.visemes.PHONE_VISEMES; a tuple
# splits the phoneme's time evenly (like the diphthongs there). Mnemonics starting with "_" are
# pauses (-> pau). Chosen from the IPA that espeak-ng 1.51 gives for the same phonemes
# (espeakINITIALIZE_PHONEME_IPA) over the corpus sentences: the British reading is the base,
# with per-language overrides below where the IPA differs (rhotic en-us, Scottish monophthongs).
ESPEAK_PHONES = {
    "p": "p", "b": "b", "t": "t", "d": "d", "k": "k", "g": "g", "t#": "dx",      # t# = [ɾ]
    "t[": "t", "d[": "d",                                             # dental (en-029: [t̪] [d̪])
    "f": "f", "v": "v", "T": "th", "D": "dh", "s": "s", "z": "z", "S": "sh", "Z": "zh",
    "h": "hh", "tS": "ch", "dZ": "jh", "m": "m", "n": "n", "N": "ng", "l": "l", "@L": "el",
    "r": "r", "r-": "r", "w": "w", "w#": "w", "j": "y",                          # w# = [ʍ]
    ";": "y",      # no IPA ([ʲ] in en-gb-scotland): a short voiced link, "the" before a vowel
    "@": "ax", "@2": "ax", "a#": "ax", "3": "ax", "3:": "er",                    # a# = [ɐ]
    "a": "ae", "aa": "ae", "E": "eh", "I": "ih", "I2": "ih", "I#": "ix",          # I# = [ᵻ]
    "i": "iy", "i:": "iy", "V": "ah", "U": "uh", "u:": "uw",
    "0": "aa", "A:": "aa", "A@": "aa", "O:": "ao", "O2": "ao", "O@": "ao", "o@": "ao",
    "aI": "ay", "aI2": "ay", "aU": "aw", "eI": "ey", "oU": "ow", "OI": "oy",
    "aI@": ("ay", "ax"), "aI3": ("ay", "ax"), "e@": ("eh", "ax"), "i@": ("iy", "ax"),
    "i@3": ("ih", "ax"), "U@": ("uh", "ax"), "IR": ("ax", "r"), "VR": ("ah", "r"),
}
ESPEAK_PHONES_LANGUAGE = {
    # [ɚ], [aɪɚ], [ɑːɹ], [ɔːɹ], [oːɹ], [ɛɹ], [ɪɹ]
    "en-us": {"3": "axr", "aI3": ("ay", "axr"), "A@": ("aa", "r"), "O@": ("ao", "r"),
              "o@": ("ao", "r"), "e@": ("eh", "r"), "i@3": ("ih", "r")},
    # [ɜ], [e], [eː], [oː], [o], [ɪ], [e]
    "en-gb-scotland": {"3": "ax", "3:": "eh", "eI": "eh", "oU": "ao", "o@": "ao",
                       "i@3": "ih", "i": "eh", "e@": "eh"},
}


def espeak_phone(name: str, voice: str) -> tuple:
    """ARPAbet phone(s) of an eSpeak phoneme mnemonic for a voice ("en-us+m3": language en-us)."""
    if name.startswith("_"):
        return ("pau",)
    lang = voice.split("+", 1)[0].lower()
    out = ESPEAK_PHONES_LANGUAGE.get(lang, {}).get(name, ESPEAK_PHONES.get(name))
    if out is None:
        raise KeyError(f"espeak-ng phoneme {name!r} (voice {voice}) has no ARPAbet mapping "
                       "(tools/make_speech_corpus.py ESPEAK_PHONES)")
    return (out,) if isinstance(out, str) else out


def espeak_phones(phonemes, n_samples: int, rate: int, voice: str, offset_s: float = 0.0,
                  total_s: float | None = None) -> list:
    """Phone segments [(start_s, end_s, ARPAbet)] from espeak-ng phoneme events.

    A phoneme lasts from its event's sample to the next event's (the last one to the end of the
    audio); audio before the first event and every pause phoneme is ``pau``; zero-length
    phonemes (the pause marker at the very end) vanish; neighbouring pauses merge. The segments
    tile [0, total_s] without gaps.

    Parameters
    ----------
    phonemes : list of (int, str)
        (start sample, mnemonic), as ``espeak_synth`` returns.
    n_samples, rate : int
        Length (samples) and rate (Hz) of the synthesiser's output.
    voice : str
        The espeak-ng voice (its language picks ``ESPEAK_PHONES_LANGUAGE``).
    offset_s : float
        Time of output sample 0 in the written audio (the leading pad), s.
    total_s : float or None
        Length of the written audio, s (default ``offset_s + n_samples / rate``); the time after
        the synthesiser's output is pause.
    """
    starts = [min(max(int(s), 0), n_samples) for s, _ in phonemes]
    if any(b < a for a, b in zip(starts, starts[1:])):
        raise ValueError("espeak-ng phoneme events out of order")
    total = offset_s + n_samples / rate if total_s is None else float(total_s)
    segs = [(0.0, offset_s + (starts[0] if starts else n_samples) / rate, "pau")]
    for k, (_, name) in enumerate(phonemes):
        a = offset_s + starts[k] / rate
        b = offset_s + (starts[k + 1] if k + 1 < len(starts) else n_samples) / rate
        parts = espeak_phone(name, voice)
        for j, ph in enumerate(parts):
            segs.append((a + (b - a) * j / len(parts), a + (b - a) * (j + 1) / len(parts), ph))
    segs.append((segs[-1][1], total, "pau"))
    out = []
    for a, b, ph in segs:
        if b <= a:
            continue
        if out and ph == "pau" and out[-1][2] == "pau":
            out[-1] = (out[-1][0], b, "pau")
        else:
            out.append((a, b, ph))
    return out


def espeak_audio16(x: np.ndarray, rate: int) -> np.ndarray:
    """espeak-ng output (n,) at ``rate`` -> int16 at 16 kHz, 0.3 s of silence padded at both
    ends, peak at half full scale (as written to the corpus)."""
    from fractions import Fraction

    from scipy.signal import resample_poly

    x = np.asarray(x)
    if x.dtype == np.int16:
        x = x.astype(np.float32) / 32768.0
    fr = Fraction(16000, rate)
    y = resample_poly(np.asarray(x, np.float64), fr.numerator, fr.denominator)
    pad = np.zeros(int(ESPEAK_PAD_S * 16000))
    y = np.concatenate([pad, y, pad])
    y *= 0.5 / max(1e-9, float(np.abs(y).max()))
    return (np.clip(y, -1, 1) * 32767).astype("<i2")


#: Silence padded at both ends of the espeak-ng utterances (s).
ESPEAK_PAD_S = 0.3


def write_segs(path: Path, phones) -> None:
    """Phone segments [(start_s, end_s, phone)] as a Festival xlabel file (end times)."""
    Path(path).write_text("#\n" + "".join(f"{b:.5f} 100 {p}\n" for a, b, p in phones))


def espeak_one(args) -> dict | None:
    """Speak one sentence with espeak-ng and label its phones (``--align``, module doc); returns
    the index entry, or None when the aligner rejects it (pocketsphinx only)."""
    voice, uid, text, out, split, align = args
    import soundfile as sf

    if align == "espeak":
        x, rate, phonemes = espeak_synth(voice, text)
        pcm = espeak_audio16(x, rate)
        phones = espeak_phones(phonemes, len(x), rate, voice, ESPEAK_PAD_S, len(pcm) / 16000)
    else:
        pcm, phones = _espeak_pocketsphinx(voice, text)
        if not phones:
            return None
    sf.write(out / f"{uid}.wav", pcm, 16000, subtype="PCM_16")
    write_segs(out / f"{uid}.segs", phones)
    tg = targets_for(read_segs(out / f"{uid}.segs"), len(pcm), 16000)
    write_targets(out / uid, tg)
    return {"id": uid, "voice": "espeak:" + voice, "stretch": 1.0, "text": text,
            "split": split, "frames": int(len(tg["fap"])), "rate": 16000, "align": align}


def _espeak_pocketsphinx(voice: str, text: str) -> tuple:
    """``--align pocketsphinx``: the espeak-ng program speaks, pocketsphinx force-aligns;
    (int16 (n,) at 16 kHz, phone segments, [] when rejected)."""
    import soundfile as sf

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "e.wav"
        subprocess.run(["espeak-ng", "-v", voice, "-w", str(raw), text], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        x, rate = sf.read(raw, dtype="float32")
    pcm = espeak_audio16(x, rate)
    return pcm, pocketsphinx_align(pcm, text)


def pocketsphinx_align(pcm, text: str) -> list:
    """Force-align ``text`` to 16 kHz int16 speech with pocketsphinx 5.1.1 (its bundled US
    English model): [(start_s, end_s, ARPAbet phone)] at 10 ms resolution, pauses as ``pau``;
    [] when the aligner rejects the utterance. Also used by tools/align_real_speech.py."""
    import re

    from pocketsphinx import Decoder
    words = " ".join(re.findall(r"[a-z']+", text.lower()))
    try:
        d = Decoder(samprate=16000, bestpath=False, loglevel="FATAL", beam=1e-80, wbeam=1e-60,
                    pbeam=1e-80)          # wide beams: far fewer rejected utterances
        d.set_align_text(words)
        for second in (False, True):
            if second:
                d.set_alignment()
            d.start_utt()
            d.process_raw(np.ascontiguousarray(pcm, "<i2").tobytes(), full_utt=True)
            d.end_utt()
        phones = [(ph.start / 100, (ph.start + ph.duration) / 100, ph.name.lower())
                  for w in d.get_alignment() for ph in w]
    except Exception:  # noqa: BLE001 - an utterance the aligner rejects is skipped
        return []
    return [(a, b, "pau" if p == "sil" else p) for a, b, p in phones]


def espeak_work(sentences, split, voices, heldout=(), val_voices=()) -> list:
    """What the espeak-ng voices speak: [(voice, utterance id, text, split)]. Training voices
    speak every sentence under its own split; ``heldout`` voices only the ``test`` sentences
    (split ``heldout_voice``); ``val_voices`` only the ``val`` sentences (split ``val_voice``)."""
    work = []
    for voice in list(voices) + list(heldout) + list(val_voices):
        tag = "".join(c if c.isalnum() else "_" for c in voice)
        for i, text in enumerate(sentences):
            sp = split[i]
            if voice in heldout:
                if split[i] != "test":
                    continue        # held-out voice: the reported held-out sentences only
                sp = "heldout_voice"
            elif voice in val_voices:
                if split[i] != "val":
                    continue        # selection voice: the val sentences only
                sp = "val_voice"
            work.append((voice, f"es_{tag}_{i:04d}", text, sp))
    return work


def make_espeak(out: Path, sentences, split, voices, heldout, jobs, align="espeak",
                val_voices=()) -> list:
    """Speak the espeak-ng voices (module doc), one fresh forked process per utterance.
    ``heldout`` voices speak the ``test`` sentences (split ``heldout_voice``), ``val_voices``
    the ``val`` sentences (split ``val_voice``: an unheard voice to choose options on)."""
    import multiprocessing

    import scipy.signal  # noqa: F401 - imported once here, not in every forked child
    import soundfile  # noqa: F401

    import fapkit  # noqa: F401

    work = [(voice, uid, text, out, sp, align)
            for voice, uid, text, sp in espeak_work(sentences, split, voices, heldout, val_voices)]
    # maxtasksperchild=1: every utterance in a new process (espeak_synth: once per process)
    with multiprocessing.get_context("fork").Pool(jobs, maxtasksperchild=1) as pool:
        entries = [e for e in pool.imap(espeak_one, work, chunksize=1) if e is not None]
    for e in entries:
        e["sentence"] = int(e["id"].rsplit("_", 1)[1])
    print(f"espeak-ng ({align}): {len(entries)} of {len(work)} utterances labelled")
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


def link_or_copy(src: Path, dst: Path) -> None:
    """``dst`` as a hard link to ``src`` (a copy across devices); an existing ``dst`` is
    unlinked first, so a linked file of another corpus is never written through."""
    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def reuse_festival(src: Path, out: Path, sentences, split, first_stretch: float) -> list:
    """``--reuse-festival SRC``: the Festival utterances of corpus SRC in corpus ``out`` (module
    doc); returns their index entries. SRC's files are linked, never written."""
    import os
    import shutil

    import soundfile as sf

    entries = []
    for e in json.loads((src / "corpus.json").read_text()):
        if e["voice"].startswith("espeak:"):
            continue
        i = e["sentence"]
        if i >= len(sentences) or e["text"] != sentences[i]:
            raise SystemExit(f"{src}: {e['id']} speaks {e['text']!r}, sentence {i} here is "
                             f"{sentences[i] if i < len(sentences) else None!r} "
                             "(same --sentences and --seed?)")
        sp = "heldout_voice" if e["split"] == "heldout_voice" else split[i]
        if sp in ("test", "val") and e["stretch"] != first_stretch:
            continue                  # held-out sentences: the first stretch only
        for suffix in (".wav", ".segs"):
            link_or_copy(src / f"{e['id']}{suffix}", out / f"{e['id']}{suffix}")
        info = sf.info(str(out / f"{e['id']}.wav"))
        tg = targets_for(read_segs(out / f"{e['id']}.segs"), info.frames, info.samplerate)
        write_targets(out / e["id"], tg)
        entries.append({**e, "split": sp, "frames": int(len(tg["fap"]))})
    print(f"Festival: {len(entries)} utterances reused from {src}")
    return entries


def check_labels(out: Path, within_db: float = 20.0) -> None:
    """``--check-labels``: per voice, the frames labelled silence (block centre in a pause
    phone) and the share of them whose block energy is within ``within_db`` of the running
    speech peak (fapkit.speech.features; as tools/eval_speech.py)."""
    from fapkit.speech import corpus
    from fapkit.speech.features import FeatureExtractor

    by = {}
    for e in json.loads((out / "corpus.json").read_text()):
        x = corpus.load_wav16(out / f"{e['id']}.wav")
        tg = targets_for(read_segs(out / f"{e['id']}.segs"), len(x), 16000)
        f = FeatureExtractor(FPS).feed(x)
        loud = f["energy_db"] - f["peak_db"] > -within_db
        sil, n_loud, n = by.get(e["voice"], (0, 0, 0))
        by[e["voice"]] = (sil + int(tg["silent"].sum()), n_loud + int(loud[tg["silent"]].sum()),
                          n + 1)
    print(f"| voice | utterances | silence frames | within {within_db:g} dB of the peak |")
    print("|---|---|---|---|")
    tot = [0, 0, 0]
    for v, (sil, n_loud, n) in sorted(by.items()):
        print(f"| {v} | {n} | {sil} | {100 * n_loud / max(sil, 1):.1f} % |")
        tot = [tot[0] + n, tot[1] + sil, tot[2] + n_loud]
    print(f"| all | {tot[0]} | {tot[1]} | {100 * tot[2] / max(tot[1], 1):.1f} % |")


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
    ap.add_argument("--espeak-val-voice", default="",
                    help="espeak-ng voices never trained on that speak the val sentences "
                         "(split val_voice), to choose options on an unheard voice")
    ap.add_argument("--espeak-only", action="store_true",
                    help="add the espeak-ng voices to an existing corpus.json, no Festival")
    ap.add_argument("--align", choices=("espeak", "pocketsphinx"), default="espeak",
                    help="espeak-ng phone timings: the synthesiser's own phoneme events "
                         "(default, exact) or pocketsphinx forced alignment (the older route)")
    ap.add_argument("--reuse-festival", type=Path, metavar="SRC",
                    help="take the Festival utterances of corpus SRC (hard links, splits by "
                         "the current rule, targets rewritten) instead of speaking them")
    ap.add_argument("--check-labels", action="store_true",
                    help="for an existing corpus: share of silence labels with speech energy, "
                         "per voice")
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

    if args.check_labels:
        check_labels(args.out)
        return 0

    if args.video_targets:
        make_video_targets(args.out, args.video_targets, args.jobs)
        return 0

    if args.sample:
        make_sample(args.out)
        return 0

    args.out.mkdir(parents=True, exist_ok=True)
    sentences = make_sentences(args.sentences, args.seed)
    split = [split_of(i) for i in range(len(sentences))]
    es_train, es_heldout, es_val = ([v for v in a.split(",") if v] for a in
                                    (args.espeak, args.espeak_heldout, args.espeak_val_voice))

    def speak_espeak():
        return make_espeak(args.out, sentences, split, es_train, es_heldout, args.jobs,
                           args.align, es_val)

    if args.espeak_only:
        index = json.loads((args.out / "corpus.json").read_text())
        remake = {"espeak:" + v for v in es_train + es_heldout + es_val}
        index = [e for e in index if e["voice"] not in remake]     # other voices are kept
        index += speak_espeak()
        (args.out / "corpus.json").write_text(json.dumps(index, indent=1))
        summarise(index)
        return 0
    jobs, index = [], []
    if args.reuse_festival:
        if args.reuse_festival.resolve() == args.out.resolve():
            raise SystemExit("--reuse-festival: SRC must be another corpus")
        index = reuse_festival(args.reuse_festival, args.out, sentences, split,
                               float(args.stretches.split(",")[0]))
        args.voices = ""                      # nothing to speak with Festival
    for voice in [v for v in args.voices.split(",") if v]:
        stretches = [1.0] if voice == args.heldout_voice else [float(s) for s in args.stretches.split(",")]
        for st in stretches:
            items = []
            for i, text in enumerate(sentences):
                if voice == args.heldout_voice or split[i] != "train":
                    if st != stretches[0]:
                        continue
                items.append((f"{voice}_s{int(st * 100)}_{i:04d}", text))
            # chunks so both cores stay busy
            for c in range(0, len(items), 60):
                jobs.append((voice, items[c:c + 60], st))
    with ThreadPoolExecutor(args.jobs) as ex:
        list(ex.map(lambda j: synth_voice(j[0], j[1], args.out, j[2]), jobs))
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
    if es_train or es_heldout or es_val:
        index += speak_espeak()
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
