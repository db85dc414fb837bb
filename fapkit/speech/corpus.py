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


#: File name endings taken for recordings by ``label_folder`` (what fapkit.audio opens).
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".oga", ".opus", ".mp3", ".m4a", ".aif", ".aiff")


def _teacher():
    """The phonetic estimator (labels for recordings), imported when first needed."""
    try:
        from . import phonetic
    except ImportError as exc:
        raise FapkitError("labelling recordings for training needs the phonetic estimator "
                          f"(fapkit.speech.phonetic, with pocketsphinx): {exc}") from None
    return phonetic.phonetic_to_fap


def frame_targets(seq, n: int, fps: float = 30.0) -> dict:
    """Training targets (as ``targets_for``) from a labelling FapSequence of ``n`` blocks.

    The FAPs the network estimates (network.OUTPUT_FAPS) are normalised by
    stream.normalization_scale; held values fill frames the sequence leaves unsent; the viseme
    is viseme_select1 (``sil`` where FAP 1 is never sent) and silence is the ``sil`` viseme.
    """
    from .. import spec
    from ..stream import normalization_scale
    from .network import OUTPUT_FAPS

    cols = [spec.fap(k).index for k in OUTPUT_FAPS]
    held = np.asarray(seq.held(), np.float64)
    rows = np.clip(np.arange(n), 0, max(len(held) - 1, 0))
    fap = (held[rows][:, cols] / normalization_scale()[cols]) if len(held) else np.zeros((n, 5))
    sil = visemes.viseme_number("sil")
    if len(held) and np.asarray(seq.mask)[:, spec.fap(1).index].any():
        vis = np.asarray(seq.viseme)[rows, 0].astype(np.int8)
    else:
        vis = np.full(n, sil, np.int8)
    b = features.block_boundaries(0, n, fps, 16000)
    return {"fap": fap.astype(np.float32), "viseme": vis, "silent": vis == sil,
            "times": 0.5 * (b[:-1] + b[1:]) / 16000.0, "fps": np.float64(fps)}


def label_folder(folder, out_dir, fps: float = 30.0, log=print, labeller=None) -> Path:
    """Make a training corpus (this module's layout) from a folder of a user's recordings.

    Every audio file of ``folder`` (``AUDIO_SUFFIXES``) is one utterance. Its labels come from
    the phonetic estimator (``fapkit.speech.phonetic.phonetic_to_fap``): with the transcript in
    ``<name>.txt`` (UTF-8) next to it, forced alignment of those words; without one, phone
    recognition (teacher -> student: the network learns to imitate the slower estimator). The
    corpus goes to ``out_dir``: ``<id>.wav`` (16 kHz, 16-bit), ``<id>.npz`` targets
    (``frame_targets``) and ``corpus.json``; split ``val`` (picks the epoch) is every tenth
    recording (the sixth, sixteenth, ...; the last one when there are fewer than ten), the rest
    ``train``. A folder that already has a ``corpus.json`` is a corpus and is returned as is;
    an ``out_dir`` made before from the same files (names, sizes, times) is reused.

    Parameters
    ----------
    folder, out_dir : str or Path
    fps : float
        Frame rate of the targets (the network's blocks).
    labeller : callable, optional
        ``(samples16 float32 (n,), 16000, fps=, text=) -> FapSequence``; default the phonetic
        estimator.

    Returns
    -------
    Path
        The corpus directory.
    """
    import soundfile as sf

    from .._files import atomic_output

    folder, out_dir = Path(folder), Path(out_dir)
    if (folder / "corpus.json").exists():
        return folder
    if not folder.is_dir():
        raise FapkitError(f"{folder}: not a folder of recordings or a corpus")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES)
    if len(files) < 2:
        raise FapkitError(f"{folder}: no corpus.json and {len(files)} recording(s) "
                          f"({', '.join(AUDIO_SUFFIXES)}); training needs a corpus or at least "
                          "2 recordings (one to choose the epoch on)")
    stamp = [[p.name, p.stat().st_size, int(p.stat().st_mtime)] for p in files]
    for p in files:
        t = p.with_suffix(".txt")
        if t.exists():
            stamp.append([t.name, t.stat().st_size, int(t.stat().st_mtime)])
    index_path = out_dir / "corpus.json"
    if index_path.exists():
        try:
            old = json.loads(index_path.read_text())
            if old and old[0].get("folder_stamp") == stamp:
                log(f"labels: reusing {out_dir} ({len(old)} recordings)")
                return out_dir
        except (ValueError, KeyError, IndexError):
            pass
    label = labeller or _teacher()
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = []
    val = {5 + 10 * k for k in range(len(files) // 10)} if len(files) >= 10 else {len(files) - 1}
    for i, p in enumerate(files):
        text = None
        t = p.with_suffix(".txt")
        if t.exists():
            try:
                text = " ".join(t.read_text(encoding="utf-8").split()) or None
            except UnicodeDecodeError as exc:
                raise FapkitError(f"{t}: transcript is not UTF-8 text (byte {exc.start})") from None
        x = load_wav16(p)
        n = n_blocks(len(x), fps)
        if n < 3:
            log(f"labels: {p.name} skipped (shorter than 3 frames)")
            continue
        seq = label(x, 16000, fps=fps, text=text)
        tg = frame_targets(seq, n, fps)
        uid = f"{i:05d}_{''.join(c if c.isalnum() else '_' for c in p.stem)[:40]}"
        with atomic_output(out_dir / f"{uid}.wav") as f:
            sf.write(f, x, 16000, subtype="PCM_16", format="WAV")
        with atomic_output(out_dir / f"{uid}.npz") as f:
            np.savez(f, **tg)
        entries.append({"id": uid, "voice": "user", "split": "val" if i in val else "train",
                        "source": p.name, "labels": "alignment" if text else "recognition",
                        "frames": n, "text": text})
        log(f"labels: {p.name}: {n} frames, {'forced alignment' if text else 'phone recognition'}")
    if not any(e["split"] == "val" for e in entries) and len(entries) >= 2:
        entries[-1]["split"] = "val"
    if entries:
        entries[0]["folder_stamp"] = stamp
    with atomic_output(index_path, "w") as f:
        f.write(json.dumps(entries, indent=1))
    return out_dir
