"""Rhubarb Lip Sync's TSV mouth cues: one line per change of mouth shape, ``start<TAB>shape``
(start in seconds, shapes A-H and X of spec/mouth_cues.csv), the last line the rest shape X
at the end of the speech.

Reading gives a FAP 1 (viseme) stream at ``fps`` (default 30): each frame shows the cue that
started at or before it, and the last cue one frame. Writing takes the dominant viseme of each
frame (``fapkit.io._mouth``) and, when the stream does not end at rest, adds the X line at the
end of its last frame.
"""
from __future__ import annotations

import re

from ..errors import DecodeError, EncodeError
from ..stream import FapSequence
from . import _mouth
from ._tabular import cue_time, first_line, parse_number, text_lines
from .registry import Format, register_format

DEFAULT_FPS = 30.0
_LINE = re.compile(rb"[0-9]+(\.[0-9]*)?\t[A-Z]")


def decode_rhubarb_tsv(data: bytes, source: str = "<bytes>", *, fps: float = DEFAULT_FPS) -> FapSequence:
    """A FAP 1 stream (n frames at ``fps``) of Rhubarb TSV cues (bytes)."""
    fps = _check_fps(fps, source)
    cues, lines = [], []
    for lineno, text in text_lines(data, source, "Rhubarb TSV cues"):
        parts = text.split("\t")
        if len(parts) != 2:
            raise DecodeError(f"expected 'start<TAB>shape', got {text[:40]!r}", source=source,
                              line=lineno)
        t = parse_number(parts[0].strip(), source, lineno, "a start time in seconds")
        if t < 0:
            raise DecodeError(f"expected a start time >= 0 s, got {parts[0]!r}", source=source,
                              line=lineno)
        cues.append((round(t * fps), parts[1].strip()))
        lines.append(lineno)
    if not cues:
        raise DecodeError("no cues (expected lines 'start<TAB>shape')", source=source)
    return _mouth.cues_to_stream(cues, cues[-1][0] + 1, fps, source=source, lines=lines)


def encode_rhubarb_tsv(seq: FapSequence) -> bytes:
    """Rhubarb TSV cues (bytes) of a stream's FAP 1 at its frame rate."""
    cues, end = _mouth.stream_to_cues(seq)
    if cues[-1][1] != _mouth.REST_SHAPE:
        cues.append((end, _mouth.REST_SHAPE))
    return _cue_lines(cues, seq.fps)


def _cue_lines(cues, fps) -> bytes:
    return "".join(f"{cue_time(f, fps)}\t{s}\n" for f, s in cues).encode("ascii")


class RhubarbTsvWriter(_mouth.LineWriter):
    """Streaming writer (``open_writer``): each cue is written when its shape starts; the output
    is ``encode_rhubarb_tsv`` of all the chunks."""

    format_name = "rhubarb-tsv"

    def __init__(self, path_or_file, fps, name=None, **opts):
        self._cues = _mouth.CueTracker()
        super().__init__(path_or_file, fps, name, **opts)

    def lines(self, chunk) -> bytes:
        return _cue_lines(self._cues.add(chunk), self.fps)

    def tail(self) -> bytes:
        if self._cues.shape is None:                 # no frames: one rest cue
            return _cue_lines([(0, _mouth.REST_SHAPE)], self.fps)
        if self._cues.shape != _mouth.REST_SHAPE:
            return _cue_lines([(self._cues.end, _mouth.REST_SHAPE)], self.fps)
        return b""


def _check_fps(fps, source) -> float:
    fps = float(fps)
    if not fps > 0:
        raise DecodeError(f"the frame rate must be > 0, got {fps:g}", source=source)
    return fps


def sniff(head: bytes) -> bool:
    return _LINE.fullmatch(first_line(head)) is not None


def _reader(f, source="<stream>", **kw):
    return decode_rhubarb_tsv(f.read(), source=source, **kw)


def _writer(seq, f, **kw):
    if kw:
        raise EncodeError(f"the rhubarb-tsv writer takes no options, got {', '.join(kw)}")
    f.write(encode_rhubarb_tsv(seq))


register_format(Format("rhubarb-tsv", (".tsv",), sniff, _reader, _writer,
                       "Rhubarb Lip Sync mouth cues, TSV (start seconds TAB shape A-H/X)",
                       open_writer=RhubarbTsvWriter))
