"""Moho switch data (``.dat``), as Rhubarb Lip Sync and Papagayo write it for Moho/Anime
Studio: a ``MohoSwitch1`` line, then ``frame shape`` lines (1-based frame numbers, shapes A-H
and X of spec/mouth_cues.csv), one per change, the last one the rest shape X.

Frames are the stream's: reading gives a FAP 1 stream at ``fps`` (default 30) whose frame
``k - 1`` starts the cue of Moho frame ``k``; the last cue gets one frame.
"""
from __future__ import annotations

from ..errors import DecodeError, EncodeError
from ..stream import FapSequence
from . import _mouth
from ._tabular import first_line, parse_number, text_lines
from .registry import Format, register_format

MAGIC = "MohoSwitch1"
DEFAULT_FPS = 30.0


def decode_moho_dat(data: bytes, source: str = "<bytes>", *, fps: float = DEFAULT_FPS) -> FapSequence:
    """A FAP 1 stream (at ``fps``) of Moho switch data (bytes)."""
    fps = float(fps)
    if not fps > 0:
        raise DecodeError(f"the frame rate must be > 0, got {fps:g}", source=source)
    rows = text_lines(data, source, "Moho switch data")
    if not rows or rows[0][1] != MAGIC:
        line, text = rows[0] if rows else (None, "")
        raise DecodeError(f"expected the header {MAGIC!r}, got {text[:40]!r}", source=source,
                          line=line)
    cues, lines = [], []
    for lineno, text in rows[1:]:
        parts = text.split()
        if len(parts) != 2:
            raise DecodeError(f"expected 'frame shape', got {text[:40]!r}", source=source, line=lineno)
        frame = parse_number(parts[0], source, lineno, "a frame number (1-based)", int)
        if frame < 1:
            raise DecodeError(f"expected a frame number >= 1, got {frame}", source=source, line=lineno)
        cues.append((frame - 1, parts[1]))
        lines.append(lineno)
    if not cues:
        raise DecodeError("no cues after the header (expected lines 'frame shape')", source=source)
    return _mouth.cues_to_stream(cues, cues[-1][0] + 1, fps, source=source, lines=lines)


def encode_moho_dat(seq: FapSequence) -> bytes:
    """Moho switch data (bytes) of a stream's FAP 1, in the stream's frames."""
    cues, end = _mouth.stream_to_cues(seq)
    if cues[-1][1] != _mouth.REST_SHAPE:
        cues.append((end, _mouth.REST_SHAPE))
    return MAGIC.encode() + b"\n" + _cue_lines(cues)


def _cue_lines(cues) -> bytes:
    return "".join(f"{f + 1} {s}\n" for f, s in cues).encode("ascii")


class MohoDatWriter(_mouth.LineWriter):
    """Streaming writer (``open_writer``): the output is ``encode_moho_dat`` of all the chunks."""

    format_name = "moho-dat"

    def __init__(self, path_or_file, fps, name=None, **opts):
        self._cues = _mouth.CueTracker()
        super().__init__(path_or_file, fps, name, **opts)

    def head(self) -> bytes:
        return MAGIC.encode() + b"\n"

    def lines(self, chunk) -> bytes:
        return _cue_lines(self._cues.add(chunk))

    def tail(self) -> bytes:
        if self._cues.shape is None:
            return _cue_lines([(0, _mouth.REST_SHAPE)])
        if self._cues.shape != _mouth.REST_SHAPE:
            return _cue_lines([(self._cues.end, _mouth.REST_SHAPE)])
        return b""


def sniff(head: bytes) -> bool:
    return first_line(head) == MAGIC.encode()


def _reader(f, source="<stream>", **kw):
    return decode_moho_dat(f.read(), source=source, **kw)


def _writer(seq, f, **kw):
    if kw:
        raise EncodeError(f"the moho-dat writer takes no options, got {', '.join(kw)}")
    f.write(encode_moho_dat(seq))


register_format(Format("moho-dat", (".dat",), sniff, _reader, _writer,
                       "Moho switch data of mouth shapes A-H/X (MohoSwitch1, 1-based frames)",
                       open_writer=MohoDatWriter))
