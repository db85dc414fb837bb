"""``fapkit speech2fap``: estimate mouth FAPs from speech (paper sections 4-5)."""
from __future__ import annotations

import sys

import numpy as np

#: Audio is read and fed in blocks of this many seconds (memory stays flat).
READ_SECONDS = 10.0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "speech2fap", help="estimate mouth FAPs (3, 6, 7, 12, 13 and visemes) from speech",
        description="Estimate FAPs 3, 6, 7, 12, 13 (and FAP 1 visemes) from a speech recording "
                    "with the method of Eisert, Chaudhuri and Girod: energy + 10 LPC "
                    "coefficients per 1/fps s block, a small trained network, pause decay, the "
                    "[1/4, 1/2, 1/4] filter. The default weights add two past and one future "
                    "block of context (2 frames of latency); --weights paper is the paper's "
                    "exact 11-20-15-5 network. The audio (WAV/FLAC/OGG, any rate, mono or "
                    "stereo) is streamed, so long files need little memory.")
    p.add_argument("input", help="speech audio file")
    p.add_argument("-o", "--output", required=True, help="output stream, .fap (text) or .fba (binary)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30, the rate the shipped weights were trained at; "
                        "another rate changes the block length the network sees)")
    p.add_argument("--weights", default=None,
                   help="'context' (default: the paper's network plus 2 past and 1 future block of context), 'paper' (the paper's 11 inputs), or a .npz from 'fapkit train'")
    p.add_argument("--no-visemes", action="store_true", help="do not emit FAP 1 (visemes)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def estimate_file(path, *, weights=None, fps=30.0, visemes=True, progress=False):
    """Stream a file through ``SpeechToFap``; returns the FapSequence.

    The audio is read ``READ_SECONDS`` at a time (mixed to mono, resampled in the stream);
    only the compact per-frame results (5 values + 4 viseme fields) are kept until the end.
    """
    import soundfile as sf
    from tqdm import tqdm

    from ..errors import DecodeError, FapkitError
    from ..speech import audio
    from ..speech.estimator import SpeechToFap, sequence_from_arrays

    try:
        f = sf.SoundFile(path)
    except (sf.LibsndfileError, RuntimeError, TypeError) as exc:
        raise DecodeError(f"not an audio file libsndfile can read ({exc}); expected WAV, FLAC, "
                          "OGG or another libsndfile format", source=str(path)) from None
    parts = []
    with f:
        if f.frames == 0:
            raise DecodeError("audio holds no samples", source=str(path))
        if f.subtype in ("PCM_S8", "PCM_U8", "ULAW", "ALAW"):
            import warnings
            from ..errors import AudioWarning
            warnings.warn(f"{path}: {f.subtype} audio has 8-bit resolution; LPC features of "
                          "quiet passages will be noisy", AudioWarning)
        rate = audio.check_rate(f.samplerate, source=str(path))
        if f.channels > 1:
            import warnings
            from ..errors import AudioWarning
            warnings.warn(f"{path}: {f.channels} channels mixed down to mono by averaging",
                          AudioWarning)
        if rate != audio.TARGET_RATE:
            import warnings
            from ..errors import AudioWarning
            warnings.warn(f"{path}: resampled from {rate} Hz to {audio.TARGET_RATE} Hz", AudioWarning)
        est = SpeechToFap(weights, fps, visemes, rate)
        step = int(READ_SECONDS * rate)
        bar = tqdm(total=f.frames / rate, unit="s", unit_scale=False, disable=not progress,
                   desc="speech2fap", bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s audio")
        while True:
            block = f.read(step, dtype="float32", always_2d=True)
            if len(block) == 0:
                break
            mono = block.mean(axis=1, dtype=np.float32) if block.shape[1] > 1 else block[:, 0]
            parts.append(est.feed_arrays(mono))
            bar.update(len(block) / rate)
        bar.close()
        parts.append(est.flush_arrays())
    n = sum(len(p[0]) for p in parts)
    if n == 0:
        raise FapkitError(f"{path}: audio shorter than one block of 1/{fps:g} s; nothing to estimate")
    name = str(path).replace("\\", "/").rsplit("/", 1)[-1]
    return sequence_from_arrays(np.concatenate([p[0] for p in parts]),
                                np.concatenate([p[1] for p in parts]),
                                np.concatenate([p[2] for p in parts]), fps, visemes, name)


def run(args) -> int:
    import os

    from .. import io as fio

    long_file = os.path.getsize(args.input) > 5_000_000 if os.path.exists(args.input) else False
    seq = estimate_file(args.input, weights=args.weights, fps=args.fps,
                        visemes=not args.no_visemes,
                        progress=(not args.quiet) and long_file and sys.stderr.isatty())
    fio.write(seq, args.output)
    if not args.quiet:
        print(f"{args.output}: {len(seq)} frames at {seq.fps:g} fps ({seq.duration:.2f} s), "
              f"FAPs {', '.join(str(k) for k in seq.faps_used())}")
    return 0
