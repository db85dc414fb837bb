"""Output writers for rendered frames: PNG (files or a folder), animated GIF, MP4 (H.264 + audio).

Every writer takes frames one at a time (uint8 (H, W, 3) RGB or (H, W, 4) RGBA) and writes them
as they come, so memory stays flat however long the stream is. Files are written to a temporary
name and renamed into place when the writer closes without an error
(``fapkit._files.atomic_output``), so a failed render leaves no half-written file.

* PNG needs nothing beyond zlib (fapkit's own small encoder, RGBA or RGB, 8 bits).
* GIF uses Pillow (which comes with matplotlib), one local palette per frame.
* MP4 uses PyAV (the ``video`` extra): H.264 (libx264, yuv420p) plus the speech audio as AAC,
  muxed in sync (``fapkit._mp4.Mp4Writer``, the one H.264 writer, which the video producer's
  debug videos use too); the audio is an ``fapkit.audio.AudioSource``.
"""
from __future__ import annotations

import os
import struct
import warnings
import zlib
from pathlib import Path

import numpy as np

from .._files import OutputWriter, atomic_output, open_output
from .._mp4 import Mp4Writer, check_frame, flatten
from ..audio import AudioSource
from ..errors import AudioWarning, EncodeError, FapkitError, MissingDependencyError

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
        img = check_frame(image, self.size)
        path = self.folder / self.pattern.format(self.n_frames)
        write_png(img, path)
        self.paths.append(path)
        self.n_frames += 1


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
        self._out = open_output(path)
        self.n_frames = 0
        self._closed = False

    def write(self, image) -> None:
        img = flatten(check_frame(image, self.size), self.background)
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
