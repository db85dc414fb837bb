"""Text plumbing shared by the CSV, cue and curve formats: lines with their numbers, times
written so that they read back to the same frame, and the frame rate found from a time column."""
from __future__ import annotations

from fractions import Fraction

from ..errors import DecodeError


def text_lines(raw: bytes, source: str, what: str) -> list:
    """``[(line_number, text), ...]`` of the non-blank lines (1-based numbers, line ends and
    surrounding spaces removed); UTF-8 (a BOM is allowed)."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise DecodeError(f"not UTF-8 text (expected {what})", source=source, line=line) from None
    return [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), 1) if ln.strip()]


def first_line(head: bytes) -> bytes:
    """The first non-blank line of some leading bytes (a BOM dropped)."""
    if head.startswith(b"\xef\xbb\xbf"):
        head = head[3:]
    for ln in head.splitlines():
        if ln.strip():
            return ln.strip()
    return b""


def format_fps(fps: float) -> str:
    """A frame rate as it is written: ``30``, ``29.97002997002997``."""
    fps = float(fps)
    return str(int(fps)) if fps.is_integer() else repr(fps)


def format_time(frame: int, fps: float) -> str:
    """The time of a frame in seconds, shortest text that reads back to the same float."""
    return repr(float(frame / fps))


def cue_time(frame: int, fps: float) -> str:
    """A cue's start in seconds as Rhubarb writes it (2 decimals), with more decimals when the
    frame rate needs them to read back to the same frame."""
    decimals = 2
    while 0.5 * 10.0 ** -decimals * fps >= 0.5 and decimals < 9:
        decimals += 1
    return f"{frame / fps:.{decimals}f}"


def parse_number(text: str, source: str, line, what: str, kind=float):
    try:
        value = kind(text)
    except ValueError:
        raise DecodeError(f"expected {what}, got {text!r}", source=source, line=line) from None
    if kind is float and not (value == value and abs(value) != float("inf")):
        raise DecodeError(f"expected {what}, got {text!r}", source=source, line=line)
    return value


def fps_from_times(frames, times, texts, source: str, lines, default: float) -> float:
    """The frame rate of a time column (seconds) next to frame numbers.

    The simplest rate (smallest denominator) whose ``format_time`` gives back every time text
    exactly, so that fapkit's own files read back to the rate they were written at; otherwise
    the rate of the last frame, which every time must agree with to half a frame. No frame
    after 0: ``default``.
    """
    pairs = [(f, t, s, ln) for f, t, s, ln in zip(frames, times, texts, lines) if f != 0]
    if not pairs:
        return float(default)
    f, t = pairs[-1][0], pairs[-1][1]
    if t <= 0 or f < 0:
        raise DecodeError(f"expected a positive time for frame {f}, got {pairs[-1][2]!r}",
                          source=source, line=pairs[-1][3])
    raw = f / t
    for digits in range(0, 7):
        fps = float(Fraction(raw).limit_denominator(10 ** digits))
        if fps > 0 and all(format_time(f, fps) == s for f, _, s, _ in pairs):
            return fps
    for f, t, s, ln in pairs:
        if abs(t * raw - f) > 0.5:
            raise DecodeError(f"time {s} s is not the time of frame {f} at {raw:g} fps (the rate "
                              "of the last frame)", source=source, line=ln)
    return raw
