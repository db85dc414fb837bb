"""Output writers for rendered frames: PNG (files or a folder), animated GIF, MP4 (H.264 + audio).

Every writer takes frames one at a time (uint8 (H, W, 3) RGB or (H, W, 4) RGBA) and writes them
as they come, so memory stays flat however long the stream is. Files are written to a temporary
name and renamed into place when the writer closes without an error
(``fapkit._files.atomic_output``), so a failed render leaves no half-written file.

* PNG needs nothing beyond zlib (fapkit's own small encoder, RGBA or RGB, 8 bits).
* GIF uses Pillow (which comes with matplotlib), one local palette per frame.
* MP4 uses PyAV (the ``video`` extra): H.264 (libx264, yuv420p) plus the speech audio as AAC,
  muxed in sync: video frame ``k`` starts at ``k / fps`` seconds, audio sample ``n`` at
  ``n / sample_rate`` seconds after the audio start given by the caller.
"""
from __future__ import annotations

import contextlib
import os
import struct
import warnings
import zlib
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..errors import AudioWarning, EncodeError, FapkitError, MissingDependencyError
from .._optional import import_optional
from .._files import OutputWriter, atomic_output

# ---------------------------------------------------------------------------------------- PNG


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_png(image, compress_level: int = 6) -> bytes:
    """An 8-bit PNG of an image.

    Parameters
    ----------
    image : uint8 (H, W, 3) RGB, (H, W, 4) RGBA or (H, W) grey
    compress_level : int, zlib level 0..9

    Returns
    -------
    bytes, the PNG file
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise EncodeError(f"PNG frames must be uint8, got {img.dtype}")
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4) or img.shape[0] < 1 or img.shape[1] < 1:
        raise EncodeError(f"PNG frames must be (H, W), (H, W, 3) or (H, W, 4), got {img.shape}")
    h, w, ch = img.shape
    color_type = {1: 0, 3: 2, 4: 6}[ch]
    # Filter type 1 ("Sub", PNG spec 9.2) on every row: rendered images are smooth, so byte
    # differences compress far better than raw bytes, at numpy speed.
    rows = img.reshape(h, w * ch)
    sub = rows.copy()
    sub[:, ch:] = rows[:, ch:] - rows[:, :-ch]
    raw = np.empty((h, w * ch + 1), np.uint8)
    raw[:, 0] = 1
    raw[:, 1:] = sub
    ihdr = struct.pack(">IIBBBBB", w, h, 8, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr)
            + _png_chunk(b"IDAT", zlib.compress(raw.tobytes(), compress_level))
            + _png_chunk(b"IEND", b""))


def write_png(image, path_or_file) -> None:
    """Write an image as PNG to a path (atomically) or a binary file object (see ``encode_png``)."""
    data = encode_png(image)
    with atomic_output(path_or_file) as f:
        f.write(data)


def _check_frame(image, size) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise EncodeError(f"frames must be uint8 (H, W, 3) or (H, W, 4), got {img.dtype} {img.shape}")
    if size is not None and img.shape[:2] != (size[1], size[0]):
        raise EncodeError(f"frame is {img.shape[1]}x{img.shape[0]} but the output is "
                          f"{size[0]}x{size[1]}")
    return img


def _flatten(img, background) -> np.ndarray:
    """RGBA -> RGB over a background (formats without alpha); RGB passes through. uint8."""
    if img.shape[2] == 3:
        return img
    a = img[:, :, 3:4].astype(np.float32) / 255.0
    bg = np.asarray(background, np.float32).reshape(1, 1, 3) * 255.0
    return np.clip(img[:, :, :3] * a + bg * (1.0 - a) + 0.5, 0, 255).astype(np.uint8)


class FrameWriter(OutputWriter):
    """Base class: ``write(frame)`` per frame, ``close()`` at the end (or use ``with``)."""

    #: Number of frames written so far.
    n_frames = 0

    def write(self, image) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def abort(self) -> None:
        """Give up: remove what was written (a failed render leaves nothing behind)."""
        self.close()


class PngFolderWriter(FrameWriter):
    """One PNG per frame in a folder: ``frame_000000.png``, ``frame_000001.png``, ...

    Parameters
    ----------
    folder : path, created if missing
    pattern : str, file name with one ``{:d}``-style field for the frame index
    """

    def __init__(self, folder, pattern="frame_{:06d}.png", size=None):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise FapkitError(f"{self.folder}: exists and is not a folder")
        self.folder.mkdir(parents=True, exist_ok=True)
        # Frames of an earlier, longer render would silently remain beside the new ones; refuse
        # rather than delete files the user may want.
        stale = sorted(self.folder.glob(pattern.split("{")[0] + "*" + Path(pattern).suffix))
        if stale:
            raise FapkitError(f"{self.folder}: already holds {len(stale)} frame file(s) such as "
                              f"{stale[0].name}; render into an empty or new folder")
        self.pattern, self.size = pattern, size
        self.n_frames = 0
        self.paths = []

    def write(self, image) -> None:
        img = _check_frame(image, self.size)
        path = self.folder / self.pattern.format(self.n_frames)
        write_png(img, path)
        self.paths.append(path)
        self.n_frames += 1


class _AtomicFile:
    """A temporary output file held open across many writes, renamed into place on close."""

    def __init__(self, path):
        self._path = path
        self._ctx = atomic_output(path)
        self.file = self._ctx.__enter__()

    def commit(self):
        self._ctx.__exit__(None, None, None)

    def discard(self):
        with contextlib.suppress(Exception):
            self._ctx.__exit__(FapkitError, FapkitError("aborted"), None)


class GifWriter(FrameWriter):
    """Animated GIF, written frame by frame (Pillow), each frame with its own 256-colour palette.

    GIF delays are whole centiseconds; each frame's delay is rounded so that the running total
    stays within 5 ms of ``k / fps`` (no drift at 30 fps).

    Parameters
    ----------
    path : path or binary file object
    fps : float, frames per second
    background : (r, g, b) in [0, 1], colour under transparent pixels (GIF has 1-bit alpha only)
    loop : int, 0 = loop forever
    """

    def __init__(self, path, fps, background=(1.0, 1.0, 1.0), loop=0, size=None):
        try:
            from PIL import GifImagePlugin, Image
        except ImportError:  # pragma: no cover - Pillow comes with matplotlib
            raise MissingDependencyError("Pillow", "all", "GIF output") from None
        self._Image, self._gif = Image, GifImagePlugin
        if not fps > 0:
            raise EncodeError(f"fps must be positive, got {fps}")
        self.fps, self.background, self.loop, self.size = float(fps), background, int(loop), size
        self._out = _AtomicFile(path)
        self.n_frames = 0
        self._closed = False

    def write(self, image) -> None:
        img = _flatten(_check_frame(image, self.size), self.background)
        if self.size is None:
            self.size = (img.shape[1], img.shape[0])
        k = self.n_frames
        delay_cs = round(100 * (k + 1) / self.fps) - round(100 * k / self.fps)
        pim = self._Image.fromarray(img, "RGB").quantize(256, method=self._Image.Quantize.MEDIANCUT)
        f = self._out.file
        if k == 0:
            header, _ = self._gif.getheader(pim, info={"loop": self.loop})
            for part in header:
                f.write(part)
        for part in self._gif.getdata(pim, duration=max(delay_cs, 1) * 10, include_color_table=True):
            f.write(part)
        self.n_frames += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.n_frames == 0:
            self._out.discard()
            raise EncodeError("no frames to write to the GIF")
        self._out.file.write(b";")  # GIF trailer
        self._out.commit()

    def abort(self) -> None:
        if not self._closed:
            self._closed = True
            self._out.discard()


# ---------------------------------------------------------------------------------------- audio


class AudioSource:
    """Speech audio read block by block: a WAV/FLAC path (soundfile) or an array.

    Parameters
    ----------
    audio : path, or float array (n,) / (n, channels) in [-1, 1]
    sample_rate : int, required with an array
    start_s : float, seconds of the audio to skip (the time of the first video frame)

    Attributes
    ----------
    sample_rate : int, Hz
    channels : int, 1 or 2 (more are mixed down to mono, with an AudioWarning)
    frames : int, samples per channel from ``start_s`` on
    """

    def __init__(self, audio, sample_rate=None, start_s=0.0):
        self._file = None
        if isinstance(audio, (str, os.PathLike)):
            import soundfile
            if not Path(audio).is_file():
                raise FapkitError(f"{audio}: " + ("is a folder, not an audio file" if Path(audio).is_dir()
                                                  else "no such audio file"))
            try:
                self._file = soundfile.SoundFile(str(audio))
            except Exception as exc:  # soundfile raises its own LibsndfileError/RuntimeError
                raise FapkitError(f"{audio}: cannot read audio: {exc}") from None
            self.sample_rate = int(self._file.samplerate)
            ch, total = self._file.channels, self._file.frames
            self.name = str(audio)
        else:
            if sample_rate is None:
                raise FapkitError("audio given as an array needs sample_rate")
            arr = np.asarray(audio, dtype=np.float32)
            if arr.ndim == 1:
                arr = arr[:, None]
            if arr.ndim != 2:
                raise FapkitError(f"audio must be (n,) or (n, channels), got {arr.shape}")
            self._array = arr
            self.sample_rate = int(sample_rate)
            ch, total = arr.shape[1], arr.shape[0]
            self.name = "<audio array>"
        if self.sample_rate <= 0:
            raise FapkitError(f"{self.name}: sample rate must be positive, got {self.sample_rate}")
        self._in_channels = ch
        self.channels = ch if ch <= 2 else 1
        if ch > 2:
            warnings.warn(f"{self.name}: {ch} audio channels mixed down to mono", AudioWarning,
                          stacklevel=3)
        start = int(round(max(0.0, float(start_s)) * self.sample_rate))
        self._pos = min(start, total)
        self.frames = total - self._pos
        if self._file is not None:
            self._file.seek(self._pos)

    def read(self, n) -> np.ndarray:
        """The next ``n`` samples (fewer at the end), float32 (m, channels)."""
        n = max(0, int(n))
        if self._file is not None:
            block = self._file.read(n, dtype="float32", always_2d=True)
        else:
            block = self._array[self._pos:self._pos + n]
        self._pos += len(block)
        if self._in_channels > 2:
            block = block.mean(axis=1, keepdims=True)
        return np.ascontiguousarray(block, dtype=np.float32)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


# ---------------------------------------------------------------------------------------- MP4


def _import_av():
    return import_optional("av", "video", "MP4 output")


class Mp4Writer(FrameWriter):
    """MP4 with H.264 video (libx264, yuv420p) and, optionally, AAC audio in sync.

    Audio is encoded as the video goes: after video frame ``k`` the audio up to ``(k + 1) / fps``
    seconds is written, so neither stream is buffered whole. Audio beyond the end of the video
    is cut (with an AudioWarning saying how much).

    Parameters
    ----------
    path : path or seekable binary file object
    width, height : int, pixels (even: yuv420p halves the chroma resolution)
    fps : float, frames per second
    audio : AudioSource, path, or None
    crf : int, x264 constant rate factor (lower is better; 18 is visually lossless)
    background : (r, g, b) in [0, 1], colour under transparent pixels
    """

    def __init__(self, path, width, height, fps, audio=None, crf=18, preset="veryfast",
                 background=(1.0, 1.0, 1.0)):
        av = _import_av()
        self._av = av
        width, height = int(width), int(height)
        if width % 2 or height % 2:
            raise EncodeError(f"H.264 (yuv420p) needs an even width and height, got {width}x{height}")
        if not fps > 0:
            raise EncodeError(f"fps must be positive, got {fps}")
        self.size, self.fps, self.background = (width, height), float(fps), background
        self.audio = AudioSource(audio) if isinstance(audio, (str, os.PathLike)) else audio
        self._out = _AtomicFile(path) if isinstance(path, (str, os.PathLike)) else None
        target = self._out.file if self._out else path
        self._closed = False
        try:
            self._container = av.open(target, mode="w", format="mp4")
            rate = Fraction(self.fps).limit_denominator(1001)
            self._rate = rate
            self._video = self._container.add_stream("libx264", rate=rate)
            self._video.width, self._video.height = width, height
            self._video.pix_fmt = "yuv420p"
            self._video.options = {"crf": str(int(crf)), "preset": preset}
            self._video.codec_context.time_base = Fraction(1) / rate
            self._astream = None
            if self.audio is not None:
                layout = "mono" if self.audio.channels == 1 else "stereo"
                self._astream = self._container.add_stream("aac", rate=self.audio.sample_rate,
                                                           layout=layout)
                self._astream.codec_context.time_base = Fraction(1, self.audio.sample_rate)
        except Exception:
            self.abort()
            raise
        self._audio_written = 0
        self.n_frames = 0

    def _write_audio_until(self, seconds) -> None:
        a = self.audio
        target = int(round(seconds * a.sample_rate))
        # Blocks of at most one second keep memory flat when a frame spans a long gap.
        while self._audio_written < target:
            block = a.read(min(target - self._audio_written, a.sample_rate))
            if len(block) == 0:
                return
            frame = self._av.AudioFrame.from_ndarray(block.reshape(1, -1), format="flt",
                                                     layout="mono" if a.channels == 1 else "stereo")
            frame.sample_rate = a.sample_rate
            frame.pts = self._audio_written
            frame.time_base = Fraction(1, a.sample_rate)
            for packet in self._astream.encode(frame):
                self._container.mux(packet)
            self._audio_written += len(block)

    def write(self, image) -> None:
        img = _flatten(_check_frame(image, self.size), self.background)
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
        frame.pts = self.n_frames
        frame.time_base = self._video.codec_context.time_base
        for packet in self._video.encode(frame):
            self._container.mux(packet)
        self.n_frames += 1
        if self._astream is not None:
            self._write_audio_until(self.n_frames / self.fps)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.n_frames == 0:
                raise EncodeError("no frames to write to the MP4")
            for packet in self._video.encode(None):
                self._container.mux(packet)
            if self._astream is not None:
                rest = self.audio.frames - self._audio_written
                # Less than one video frame of audio left over is the last, partial block of a
                # speech analysis (1/fps blocks): not worth a warning.
                if rest >= self.audio.sample_rate / self.fps:
                    warnings.warn(f"{self.audio.name}: audio runs {rest / self.audio.sample_rate:.2f} s "
                                  "past the last video frame; cut", AudioWarning, stacklevel=2)
                for packet in self._astream.encode(None):
                    self._container.mux(packet)
            self._container.close()
        except BaseException:
            with contextlib.suppress(Exception):
                self._container.close()
            if self._out:
                self._out.discard()
            raise
        finally:
            if self.audio is not None:
                self.audio.close()
        if self._out:
            self._out.commit()

    def abort(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self._container.close()
        if self.audio is not None:
            self.audio.close()
        if self._out:
            self._out.discard()


# ---------------------------------------------------------------------------------------- choice


def output_kind(path) -> str:
    """``"mp4"``, ``"gif"`` or ``"png"`` (a folder of PNGs) for an output path.

    A path ending in ``.mp4``/``.gif`` names a file; a path ending in a separator, an existing
    folder, or a name without an extension is a folder of PNG frames.
    """
    text = str(path)
    p = Path(text)
    if text.endswith(("/", os.sep)) or p.is_dir():
        return "png"
    ext = p.suffix.lower()
    if ext in (".mp4", ".m4v", ".mov"):
        return "mp4"
    if ext == ".gif":
        return "gif"
    if ext == "":
        return "png"
    raise FapkitError(f"{path}: cannot tell the output from the extension {ext!r}; use .mp4, .gif "
                      "or a folder (ending in /) for PNG frames")


def open_writer(path, width, height, fps, audio=None, background=(1.0, 1.0, 1.0)) -> FrameWriter:
    """The writer for ``path`` (see ``output_kind``); ``audio`` (AudioSource or path) goes into
    an MP4 only (other outputs warn that it is left out)."""
    kind = output_kind(path)
    if kind == "mp4":
        return Mp4Writer(path, width, height, fps, audio=audio, background=background)
    if audio is not None:
        warnings.warn(f"{path}: {kind.upper()} output carries no audio; the audio is not used",
                      AudioWarning, stacklevel=2)
        if isinstance(audio, AudioSource):
            audio.close()
    if kind == "gif":
        return GifWriter(path, fps, background=background, size=(width, height))
    return PngFolderWriter(path, size=(width, height))
