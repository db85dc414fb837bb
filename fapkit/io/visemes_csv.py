"""Viseme curves as CSV: per frame the weights of the 15 MPEG-4 visemes (OVRLipSync's sil, PP,
... ou; spec/visemes.csv) that FAP 1 blends (``fapkit.io._mouth``: select1 blend/63, select2
(63 - blend)/63). Header ``frame,time,sil,...,ou``; ``time`` in seconds (frame / fps, from
which reading finds the frame rate); a frame that does not send FAP 1 has empty weights.
"""
from __future__ import annotations

import numpy as np

from ..errors import DecodeError, EncodeError
from ..stream import FapSequence
from .. import spec
from . import _mouth
from ._tabular import first_line, format_time, fps_from_times, parse_number, text_lines
from .registry import Format, register_format

HEADER = ",".join(("frame", "time") + _mouth.VISEME_NAMES)
#: frame rate of a file whose frames are all 0 (no time to find it from)
DEFAULT_FPS = 25.0


def format_weight(w: float) -> str:
    # 6 significant digits give back every blend (1/63 steps) exactly
    return "" if w != w else f"{w:.6g}"


def decode_visemes_csv(data: bytes, source: str = "<bytes>", *, fps: float | None = None) -> FapSequence:
    """A FAP 1 stream of viseme-weight CSV (bytes); ``fps`` overrides the rate of the times."""
    rows = text_lines(data, source, "viseme curves CSV")
    if not rows or rows[0][1].replace(" ", "") != HEADER:
        line, text = rows[0] if rows else (None, "")
        raise DecodeError(f"expected the header {HEADER!r}, got {text[:60]!r}", source=source,
                          line=line)
    n = len(rows) - 1
    frames = np.zeros(n, np.int64)
    times, texts, lines = [], [], []
    weights = np.zeros((n, spec.NUM_VISEMES))
    sent = np.zeros(n, bool)
    for i, (lineno, text) in enumerate(rows[1:]):
        cells = [c.strip() for c in text.split(",")]
        if len(cells) != 2 + spec.NUM_VISEMES:
            raise DecodeError(f"expected {2 + spec.NUM_VISEMES} comma-separated cells, got "
                              f"{len(cells)}", source=source, line=lineno)
        frames[i] = parse_number(cells[0], source, lineno, "a frame number", int)
        times.append(parse_number(cells[1], source, lineno, "a time in seconds"))
        texts.append(cells[1])
        lines.append(lineno)
        empty = [c == "" for c in cells[2:]]
        if all(empty):
            continue
        if any(empty):
            raise DecodeError("expected all 15 weights or none (FAP 1 not sent)", source=source,
                              line=lineno)
        sent[i] = True
        weights[i] = [parse_number(c, source, lineno, "a viseme weight") for c in cells[2:]]
    if n > 1 and np.any(np.diff(frames) <= 0):
        i = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
        raise DecodeError(f"expected increasing frame numbers, got {frames[i]} after "
                          f"{frames[i - 1]}", source=source, line=lines[i])
    rate = float(fps) if fps else fps_from_times(frames, times, texts, source, lines, DEFAULT_FPS)
    fields = np.zeros((n, 4), np.int32)
    fields[sent] = _mouth.weights_to_fields(weights[sent], source, np.asarray(lines)[sent])
    mask = np.zeros((n, spec.NUM_FAPS), bool)
    mask[:, 0] = sent
    return FapSequence(rate, frames, mask, np.zeros((n, spec.NUM_FAPS), np.int32), fields)


def encode_visemes_csv(seq: FapSequence) -> bytes:
    """Viseme-weight CSV (bytes) of a stream's FAP 1."""
    return (HEADER + "\n").encode("ascii") + _rows(seq)


def _rows(seq: FapSequence) -> bytes:
    w = _mouth.viseme_weights(seq)
    return "".join(",".join([str(fn), format_time(fn, seq.fps)] + [format_weight(x) for x in row])
                   + "\n" for fn, row in zip(seq.frame_numbers.tolist(), w.tolist())).encode("ascii")


class VisemesCsvWriter(_mouth.LineWriter):
    """Streaming writer (``open_writer``): the output is ``encode_visemes_csv`` of all the chunks."""

    format_name = "visemes-csv"

    def head(self) -> bytes:
        return (HEADER + "\n").encode("ascii")

    def lines(self, chunk) -> bytes:
        return _rows(chunk)

    def tail(self) -> bytes:
        return b""


def sniff(head: bytes) -> bool:
    return first_line(head).replace(b" ", b"") == HEADER.encode()


def _reader(f, source="<stream>", **kw):
    return decode_visemes_csv(f.read(), source=source, **kw)


def _writer(seq, f, **kw):
    if kw:
        raise EncodeError(f"the visemes-csv writer takes no options, got {', '.join(kw)}")
    f.write(encode_visemes_csv(seq))


register_format(Format("visemes-csv", (".csv",), sniff, _reader, _writer,
                       "viseme curves, CSV: per frame the weights of the 15 MPEG-4 visemes",
                       open_writer=VisemesCsvWriter))
