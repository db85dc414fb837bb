"""Speech corpora for training and evaluation: phone label readers, frame targets, loading.

A corpus directory holds, per utterance, ``<id>.wav`` and its targets ``<id>.npz`` (written by
``tools/make_speech_corpus.py``) and a ``corpus.json`` index (id, voice, split, ...). Targets
are the normalised FAPs 3, 6, 7, 12, 13 per block (see visemes.viseme_trajectories), so
they line up one to one with the feature blocks (features.block_boundaries).
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from ..errors import AudioWarning, FapkitError
from . import audio, features, visemes


def read_festival_segs(path) -> list:
    """Festival xlabel segments (``END 100 PHONE`` lines after ``#``) -> [(start_s, end_s, phone)]."""
    text = Path(path).read_text()
    if "#" not in text:
        raise FapkitError(f"{path}: not a Festival segment file (no '#' header line)")
    phones, prev = [], 0.0
    for line in text.split("#", 1)[1].strip().splitlines():
        parts = line.split()
        if len(parts) >= 3:
            end = float(parts[0])
            phones.append((prev, end, parts[2]))
            prev = end
    return phones


def read_htk_lab(path) -> list:
    """HTK/HTS label file (``start end name``, 100 ns units; full-context names allowed)
    -> [(start_s, end_s, phone)]."""
    phones = []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if len(parts) < 3:
            continue
        name = parts[2]
        if "-" in name and "+" in name:        # full context: p1^p2-p3+p4=p5@...
            name = name.split("-", 1)[1].split("+", 1)[0]
        phones.append((int(parts[0]) * 1e-7, int(parts[1]) * 1e-7, name))
    return phones


def n_blocks(n_samples16: int, fps: float) -> int:
    """Complete blocks in ``n_samples16`` samples at 16 kHz."""
    per = 16000 / fps
    b = features.block_boundaries(0, int(n_samples16 / per) + 2, fps, 16000)
    return int(np.searchsorted(b, n_samples16, side="right")) - 1


def targets_for(phones, n_samples16: int, fps: float = 30.0,
                pause_closure: float = visemes.PAUSE_CLOSURE_S) -> dict:
    """Frame targets for an utterance of ``n_samples16`` samples at 16 kHz.

    ``pause_closure`` (s) as for visemes.viseme_trajectories (0: the blend alone, the targets
    of the first shipped weights).

    Returns dict: ``fap`` float32 (n, 5) normalised FAPs 3, 6, 7, 12, 13; ``viseme`` int8 (n,);
    ``silent`` bool (n,) (block centre in a silence phone); ``times`` float64 (n,) block
    centres in s; ``fps``.
    """
    n = n_blocks(n_samples16, fps)
    b = features.block_boundaries(0, n, fps, 16000)
    centre = 0.5 * (b[:-1] + b[1:]) / 16000.0
    fap, vis = visemes.viseme_trajectories(visemes.phones_to_visemes(phones), centre,
                                           pause_closure)
    return {"fap": fap.astype(np.float32), "viseme": vis.astype(np.int8),
            "silent": vis == visemes.viseme_number("sil"), "times": centre,
            "fps": np.float64(fps)}


def load_wav16(path) -> np.ndarray:
    """Mono 16 kHz float32 (n,) of a file, without the resampling notice."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        return audio.load_audio(path)[0]


def read_index(corpus_dir) -> list:
    """The ``corpus.json`` entries of a corpus directory."""
    p = Path(corpus_dir) / "corpus.json"
    if not p.exists():
        raise FapkitError(f"{corpus_dir}: no corpus.json (make one with tools/make_speech_corpus.py)")
    return json.loads(p.read_text())


def load_utterance(corpus_dir, entry, fps: float = 30.0, targets: str = "phones") -> tuple:
    """(samples16 float32 (N,), targets dict) of one corpus entry; checks the frame count.

    ``targets="video"`` reads ``<id>.video.npz`` (the paper's route: FAPs estimated from a
    marker video of the phone-derived targets, tools/make_speech_corpus.py --video-targets).
    """
    d = Path(corpus_dir)
    x = load_wav16(d / f"{entry['id']}.wav")
    suffix = ".video.npz" if targets == "video" else ".npz"
    with np.load(d / f"{entry['id']}{suffix}") as z:
        tg = {k: z[k] for k in z.files}
    if len(tg["fap"]) != n_blocks(len(x), fps):
        raise FapkitError(f"{entry['id']}: {len(tg['fap'])} target frames for "
                          f"{n_blocks(len(x), fps)} blocks of audio")
    return x, tg
