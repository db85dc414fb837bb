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


def _open_audio(path):
    """Open ``path`` with soundfile and check it; returns (SoundFile, rate). Warns about what
    the stream will do (8-bit audio, channels mixed down, resampling)."""
    import warnings

    from ..errors import AudioWarning
    from ..speech import audio

    f = audio.open_audio(path)
    try:
        rate = audio.check_rate(f.samplerate, source=str(path))
        if f.channels > 1:
            warnings.warn(f"{path}: {f.channels} channels mixed down to mono by averaging",
                          AudioWarning, stacklevel=3)
        if rate != audio.TARGET_RATE:
            warnings.warn(f"{path}: resampled from {rate} Hz to {audio.TARGET_RATE} Hz",
                          AudioWarning, stacklevel=3)
    except BaseException:
        f.close()
        raise
    return f, rate


def iter_estimates(path, *, weights=None, fps=30.0, visemes=True, progress=False):
    """Stream a file through ``SpeechToFap``, yielding the frames as they become final.

    The audio is read ``READ_SECONDS`` at a time (mixed to mono, resampled in the stream), so
    memory does not grow with the length of the file.

    Yields
    ------
    numbers : ndarray, int64 (k,)
        Frame numbers (consecutive from 0 over the whole file).
    values : ndarray, int32 (k, 5)
        FAPs 3, 6, 7, 12, 13 in FAPU.
    vis_fields : ndarray, int32 (k, 4)
        FAP 1 fields (zeros when ``visemes`` is false).

    Raises
    ------
    DecodeError
        Not audio, or no samples.
    FapkitError
        Audio shorter than one block (raised at the end, nothing having been yielded).
    """
    from tqdm import tqdm

    from ..errors import FapkitError
    from ..speech.estimator import SpeechToFap

    f, rate = _open_audio(path)
    n = 0
    with f:
        est = SpeechToFap(weights, fps, visemes, rate)
        step = int(READ_SECONDS * rate)
        bar = tqdm(total=f.frames / rate, unit="s", unit_scale=False, disable=not progress,
                   desc="speech2fap", bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s audio")
        try:
            while True:
                block = f.read(step, dtype="float32", always_2d=True)
                if len(block) == 0:
                    break
                mono = block.mean(axis=1, dtype=np.float32) if block.shape[1] > 1 else block[:, 0]
                part = est.feed_arrays(mono)
                bar.update(len(block) / rate)
                if len(part[0]):
                    n += len(part[0])
                    yield part
        finally:
            bar.close()
        part = est.flush_arrays()
    n += len(part[0])
    if n == 0:
        raise FapkitError(f"{path}: audio shorter than one block of 1/{fps:g} s; nothing to estimate")
    if len(part[0]):
        yield part


def _name(path) -> str:
    return str(path).replace("\\", "/").rsplit("/", 1)[-1]


def estimate_file(path, *, weights=None, fps=30.0, visemes=True, progress=False):
    """Stream a file through ``SpeechToFap``; returns the whole FapSequence (see
    ``iter_estimates``; ``run`` writes the frames as they come instead)."""
    from ..speech.estimator import sequence_from_arrays

    parts = list(iter_estimates(path, weights=weights, fps=fps, visemes=visemes,
                                progress=progress))
    return sequence_from_arrays(np.concatenate([p[0] for p in parts]),
                                np.concatenate([p[1] for p in parts]),
                                np.concatenate([p[2] for p in parts]), fps, visemes, _name(path))


class _FbaSink:
    """Frames to ``FbaEncoder`` in blocks of ``BLOCK`` frames (the encoder plans a block at
    a time, starting each with an I-plane), written atomically to ``path``."""

    BLOCK = 9000            # 5 minutes at 30 fps: a few MB of arrays, a few I-planes per hour

    def __init__(self, path, fps):
        import contextlib
        import io

        from ..io.fba import FbaEncoder
        from .._files import atomic_output

        from ..errors import EncodeError

        try:                                    # a bad frame rate: refused before any file exists
            FbaEncoder(io.BytesIO(), fps)
        except EncodeError as exc:
            raise type(exc)(f"{path}: {exc}") from None
        self._stack = contextlib.ExitStack()
        self._file = self._stack.enter_context(atomic_output(path))
        self.enc = FbaEncoder(self._file, fps, buffer_frames=self.BLOCK)
        self._parts, self._n = [], 0

    def write_sequence(self, seq):
        self._parts.append(seq)
        self._n += len(seq)
        if self._n >= self.BLOCK:
            self._drain()

    def _drain(self):
        from ..stream import FapSequence
        if self._parts:
            self.enc.write_sequence(FapSequence.concatenate(self._parts))
            self._parts, self._n = [], 0

    def close(self):
        self._drain()
        self.enc.close()
        self._stack.close()                     # renames the temporary file into place

    def abort(self):
        """Remove the temporary file; the target is left as it was."""
        try:
            self._stack.__exit__(RuntimeError, RuntimeError("aborted"), None)
        except RuntimeError:
            pass


def stream_file(path, output, *, weights=None, fps=30.0, visemes=True, progress=False) -> dict:
    """Estimate FAPs from an audio file and write them to ``output`` as they are computed.

    ``.fap`` goes through ``io.fap_text.FapTextWriter`` (bytes identical to writing the whole
    sequence), ``.fba`` through ``io.fba.FbaEncoder`` in blocks of ``_FbaSink.BLOCK`` frames
    (each block starts with an I-plane, so the bitstream of a file longer than a block differs
    from ``encode_fba`` of the whole sequence; the decoded frames are the same). Memory stays
    flat however long the audio is; the output appears only when everything succeeded.

    Returns
    -------
    dict
        ``frames`` (int), ``fps`` (float), ``duration`` (s), ``faps`` (list of FAP numbers).
    """
    from ..io.fap_text import FapTextWriter
    from ..io.registry import format_for_output
    from ..speech.estimator import sequence_from_arrays
    from ..speech.network import OUTPUT_FAPS

    fmt = format_for_output(str(output))
    gen = iter_estimates(path, weights=weights, fps=fps, visemes=visemes, progress=progress)
    first = next(gen, None)        # input errors (not audio, too short) before any output
    if fmt.name == "fap":
        sink = FapTextWriter(output, fps, _name(path))
    elif fmt.name == "fba":
        sink = _FbaSink(output, fps)
    else:                          # another registered format: whole sequence at the end
        sink = None
    n, last, parts = 0, -1, []
    try:
        part = first
        while part is not None:
            seq = sequence_from_arrays(*part, fps, visemes, _name(path))
            n += len(seq)
            last = int(part[0][-1])
            if sink is None:
                parts.append(seq)
            else:
                sink.write_sequence(seq)
            part = next(gen, None)
        if sink is None:
            from .. import io as fio
            from ..stream import FapSequence
            fio.write(FapSequence.concatenate(parts), output)
        else:
            sink.close()
    except BaseException:
        if sink is not None:
            sink.abort()
        raise
    faps = sorted(([1] if visemes else []) + list(OUTPUT_FAPS))
    return {"frames": n, "fps": float(fps), "duration": (last + 1) / float(fps), "faps": faps}


def run(args) -> int:
    import os

    from ..io.registry import format_for_output
    from ._common import check_outputs

    format_for_output(args.output)      # a known output format and a writable place, before work
    check_outputs(args.output)
    long_file = os.path.getsize(args.input) > 5_000_000 if os.path.exists(args.input) else False
    info = stream_file(args.input, args.output, weights=args.weights, fps=args.fps,
                       visemes=not args.no_visemes,
                       progress=(not args.quiet) and long_file and sys.stderr.isatty())
    if not args.quiet:
        print(f"{args.output}: {info['frames']} frames at {info['fps']:g} fps "
              f"({info['duration']:.2f} s), FAPs {', '.join(str(k) for k in info['faps'])}")
    return 0
