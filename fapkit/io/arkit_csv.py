"""ARKit blendshapes as the CSV Live Link Face writes (``arkit-csv``): iPhone face captures in,
ARKit rigs (Unreal Live Link, Blender and Maya importers of that CSV) out.

Layout: a header ``Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,
HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll`` (the 61
channels of spec/arkit.csv in its order), then a row per frame: the timecode, the channel
count, the 52 weights (0..1) and the 9 angles (radians).

Timecode ``HH:MM:SS:FF.fff``: FF frames at the timecode rate, ``.fff`` the fraction of a frame
(Live Link Face stamps time of day; fapkit writes the stream's frame numbers from 00:00:00:00
at the smallest usual timecode rate not below the frame rate, e.g. 30 for 29.97 fps). Reading: the timecode
rate is the smallest of the usual rates above every FF seen (the file must span a second of
timecode for that; else the ``fps`` given, else 60, Live Link Face's rate, with a warning),
the frame rate that of the median row spacing (snapped to a usual rate within 1 %) unless
``fps`` names it, frame numbers counted from the first row. A row with BlendShapeCount 0 (no
face tracked) is skipped with a warning.

FAPs: weights -> FAPs by spec/arkit.csv (``fapkit.arkit``), and the eye angles give the
eyeball FAPs 23-26 directly; FAPs -> weights by the bounded least-squares fit of the values a
player shows, FAP 1's visemes and FAP 2's expressions included as the FAPs of their targets
(spec/viseme_faps.csv, spec/expression_faps.csv) where the stream sends no low-level value
for a FAP, as a fapkit head shows them.
"""
from __future__ import annotations

import math
import re
import warnings

import numpy as np

from .. import arkit, spec
from ..errors import DecodeError, EncodeError, FormatWarning
from ..stream import FapSequence
from . import _mouth
from ._tabular import first_line, parse_number, text_lines
from .registry import Format, register_format

CHANNELS = spec.arkit_channels()
COLUMNS = ("Timecode", "BlendShapeCount") + tuple(c.live_link for c in CHANNELS)
HEADER = ",".join(COLUMNS)
#: Timecode rates a reader considers (frames per second of the FF field)
TIMECODE_RATES = (24, 25, 30, 48, 50, 60, 100, 120)
#: Live Link Face records at 60 frames per second
DEFAULT_FPS = 60.0
_TIMECODE = re.compile(r"\A(\d+):(\d{1,2}):(\d{1,2})[:;](\d+(?:\.\d*)?)\Z")
_BY_LOWER = {c.lower(): c for c in COLUMNS}
_KIND = {c.live_link: c.kind for c in CHANNELS}
_FIT = [c.live_link for c in CHANNELS if c.kind in arkit.KINDS]
_EYES = [c.live_link for c in CHANNELS if c.kind == "eye"]


def timecode_rate(fps: float) -> int:
    """The timecode rate fapkit writes a stream at: the smallest of ``TIMECODE_RATES`` that is
    not below ``fps`` (30 for 29.97), which a reader finds again from the largest FF."""
    for r in TIMECODE_RATES:
        if r >= fps - 1e-9:
            return r
    raise EncodeError(f"a frame rate of {fps:g} fps is above the timecode rates of Live Link Face CSV "
                      f"(up to {TIMECODE_RATES[-1]})")


def format_timecode(frame: int, fps: float) -> str:
    """``HH:MM:SS:FF.fff`` of a frame: FF at ``timecode_rate(fps)``, .fff its fraction."""
    rate = timecode_rate(fps)
    t = frame / fps
    whole = math.floor(t + 1e-9)
    ff = round((t - whole) * rate * 1000) / 1000
    if ff >= rate:
        whole, ff = whole + 1, 0.0
    h, rem = divmod(whole, 3600)
    m, s = divmod(rem, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:06.3f}"


def _weight(x: float) -> str:
    return f"{x:.8f}"


def held_values(seq: FapSequence) -> np.ndarray:
    """The low-level values a player shows, float64 (n, 68): ``seq.held()`` where the stream has
    sent the FAP, elsewhere the FAPs of the viseme FAP 1 holds and of the expressions FAP 2
    holds (spec/viseme_faps.csv, spec/expression_faps.csv, blended as their fields say): the
    low-level FAPs take priority over FAP 1 and 2, as a fapkit head shows them
    (``HeadModel.fap_values``)."""
    fields, shown = _mouth.held_visemes(seq)
    held = seq.held().astype(np.float64)
    high = _mouth.viseme_fap_values(fields, shown) + expression_fap_values(seq)
    sent = seq.last_sent_rows() >= 0
    sent[:, :spec.FIRST_LOW_LEVEL - 1] = True      # FAP 1/2's own columns: as held
    return np.where(sent, held, high)


def _expression_targets() -> np.ndarray:
    return _mouth.target_table(spec.expressions(), spec.expression_faps)


def expression_fap_values(seq: FapSequence) -> np.ndarray:
    """The low-level FAPs of the expressions FAP 2 holds at each frame, float64 (n, 68), FAPU:
    intensity1/max x target(select1) + intensity2/max x target(select2) (0 before FAP 2 is
    first sent)."""
    last = seq.last_sent_rows()[:, 1]
    e = seq.expression[np.maximum(last, 0)]
    top = spec.high_level_field("expression_intensity1").max
    t = _expression_targets()
    out = (e[:, 1:2] / top) * t[e[:, 0]] + (e[:, 3:4] / top) * t[e[:, 2]]
    out[last < 0] = 0.0
    return out


def _channel_weights(held: np.ndarray) -> np.ndarray:
    """(n, 61) weights and angles of held FAP values (n, 68) in the order of ``CHANNELS``."""
    fit = arkit.fap_to_weights(held)
    eyes = arkit.values_to_eye_angles(held)
    out = np.zeros((len(held), len(CHANNELS)))
    out[:, [COLUMNS.index(c) - 2 for c in _FIT]] = fit
    out[:, [COLUMNS.index(c) - 2 for c in _EYES]] = eyes
    return out


def encode_arkit_csv(seq: FapSequence) -> bytes:
    """Live Link Face CSV (bytes) of a stream: a row per frame."""
    return (HEADER + "\n").encode("ascii") + _rows(seq, held_values(seq))


def _rows(seq: FapSequence, held: np.ndarray) -> bytes:
    w = _channel_weights(held)
    count = str(len(CHANNELS))
    return "".join(",".join([format_timecode(fn, seq.fps), count] + [_weight(x) for x in row]) + "\n"
                   for fn, row in zip(seq.frame_numbers.tolist(), w.tolist())).encode("ascii")


def _parse_timecode(text: str, source: str, line: int) -> tuple:
    m = _TIMECODE.match(text)
    if not m:
        raise DecodeError(f"expected a timecode HH:MM:SS:FF(.fff), got {text!r}", source=source, line=line)
    h, mi, s, ff = m.groups()
    return int(h) * 3600 + int(mi) * 60 + int(s), float(ff)


def _snap(rate: float) -> float:
    """The usual rate nearest ``rate`` when within 1 % of it (the timecode's .fff rounds)."""
    usual = np.array(TIMECODE_RATES + (24000 / 1001, 30000 / 1001, 60000 / 1001), np.float64)
    k = int(np.argmin(np.abs(usual - rate)))
    return float(usual[k]) if abs(usual[k] - rate) <= 0.01 * usual[k] else rate


def decode_arkit_csv(data: bytes, source: str = "<bytes>", *, fps: float | None = None,
                     timecode_rate: float | None = None) -> FapSequence:
    """A FAP stream of Live Link Face CSV (bytes).

    ``fps``: the stream's frame rate (default: from the timecodes); ``timecode_rate``: frames
    per second of the timecode's FF field (default: found from the file, see the module)."""
    rows = text_lines(data, source, "Live Link Face CSV")
    if not rows:
        raise DecodeError(f"the file is empty, expected the header {HEADER[:40]!r}...", source=source)
    header_line, header = rows[0]
    names = [c.strip() for c in header.split(",")]
    if names[0].lower() != "timecode":
        raise DecodeError(f"expected the header to start with 'Timecode,BlendShapeCount', got "
                          f"{header[:40]!r}", source=source, line=header_line)
    cols = []
    for c in names[1:]:
        known = _BY_LOWER.get(c.lower())
        if known is None or known == "Timecode":
            raise DecodeError(f"unknown column {c!r}, expected Live Link Face's columns (BlendShapeCount, "
                              "EyeBlinkLeft, ..., RightEyeRoll; spec/arkit.csv)", source=source, line=header_line)
        cols.append(known)
    if len(set(cols)) != len(cols):
        raise DecodeError("a column appears twice", source=source, line=header_line)
    where = {c: k for k, c in enumerate(cols)}
    secs, ffs, lines, weights = [], [], [], []
    skipped = 0
    for lineno, text in rows[1:]:
        cells = [c.strip() for c in text.split(",")]
        if len(cells) != len(names):
            raise DecodeError(f"expected {len(names)} comma-separated cells, got {len(cells)}",
                              source=source, line=lineno)
        sec, ff = _parse_timecode(cells[0], source, lineno)
        vals = [parse_number(v, source, lineno, f"a number for {c}") for c, v in zip(cols, cells[1:])]
        if "BlendShapeCount" in where and vals[where["BlendShapeCount"]] == 0:
            skipped += 1          # Live Link Face writes such rows while no face is tracked
            continue
        secs.append(sec)
        ffs.append(ff)
        lines.append(lineno)
        weights.append(vals)
    if skipped:
        warnings.warn(f"{source}: {skipped} row(s) with BlendShapeCount 0 (no face) skipped", FormatWarning,
                      stacklevel=3)
    n = len(weights)
    table = np.asarray(weights, np.float64).reshape(n, len(cols))
    frames = _frame_numbers(np.asarray(secs, np.float64), np.asarray(ffs), lines, source, fps, timecode_rate)
    rate = frames[1]
    frames = frames[0]
    fit = np.zeros((n, len(_FIT)))
    for k, c in enumerate(_FIT):
        if c in where:
            fit[:, k] = table[:, where[c]]
    blend = np.array([_KIND[c] == "blendshape" for c in _FIT])
    outside = (fit[:, blend] < 0) | (fit[:, blend] > 1)
    if outside.any():
        warnings.warn(f"{source}: {int(outside.sum())} blendshape weight(s) outside 0..1 clipped (first on "
                      f"line {lines[int(np.flatnonzero(outside.any(axis=1))[0])]})", FormatWarning, stacklevel=3)
        fit[:, blend] = np.clip(fit[:, blend], 0.0, 1.0)
    eyes = None
    if any(c in where for c in _EYES):
        eyes = np.zeros((n, len(_EYES)))
        for k, c in enumerate(_EYES):
            if c in where:
                eyes[:, k] = table[:, where[c]]
    return arkit.weights_to_stream(fit, rate, frame_numbers=frames, eye_angles=eyes)


def _frame_numbers(secs, ffs, lines, source, fps, timecode_rate) -> tuple:
    """(frame numbers int64 (n,), fps) of the rows' timecodes."""
    n = len(secs)
    if n == 0:
        return np.zeros(0, np.int64), float(fps or timecode_rate or DEFAULT_FPS)
    if timecode_rate is None:
        spans = secs.max() - secs.min() >= 2   # a whole second of timecode is in the file
        if spans:
            timecode_rate = next((r for r in TIMECODE_RATES if r > ffs.max()), None)
            if timecode_rate is None:
                raise DecodeError(f"timecode frames up to {ffs.max():g}, more than any timecode rate "
                                  f"({TIMECODE_RATES[-1]} fps)", source=source, line=lines[int(np.argmax(ffs))])
        else:
            timecode_rate = float(fps) if fps else DEFAULT_FPS
            if n > 1 and not fps:
                warnings.warn(f"{source}: under two seconds of timecode, the timecode rate cannot be told; "
                              f"read at {DEFAULT_FPS:g} fps (Live Link Face's rate)", FormatWarning, stacklevel=4)
    bad = np.flatnonzero(ffs >= timecode_rate)
    if len(bad):
        raise DecodeError(f"timecode frame {ffs[bad[0]]:g} is not below the timecode rate {timecode_rate:g}",
                          source=source, line=lines[bad[0]])
    t = secs + ffs / timecode_rate
    if n > 1 and np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise DecodeError("expected increasing timecodes", source=source, line=lines[i])
    if fps:
        rate = float(fps)
    elif n > 1:
        rate = _snap(1.0 / float(np.median(np.diff(t))))
    else:
        rate = float(timecode_rate)
    frames = np.rint((t - (t[0] if n else 0.0)) * rate).astype(np.int64)
    if n > 1 and np.any(np.diff(frames) <= 0):
        i = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
        raise DecodeError(f"two rows fall on frame {frames[i]} at {rate:g} fps", source=source, line=lines[i])
    return frames, rate


def sniff(head: bytes) -> bool:
    names = [c.strip().lower() for c in first_line(head).decode("latin-1").split(",")]
    return names[:2] == ["timecode", "blendshapecount"]


def _reader(f, source="<stream>", **kw):
    return decode_arkit_csv(f.read(), source=source, **kw)


def _writer(seq, f, **kw):
    if kw:
        raise EncodeError(f"the arkit-csv writer takes no options, got {', '.join(kw)}")
    f.write(encode_arkit_csv(seq))


# No streaming writer: the weights of a frame come from a fit whose last digits depend on the
# frames solved before it (fapkit.arkit), so the registry gathers the chunks and writes once,
# and a stream written in chunks is the same file as written whole.
register_format(Format("arkit-csv", (".csv",), sniff, _reader, _writer,
                       "ARKit blendshape weights, Live Link Face CSV (Timecode, BlendShapeCount, EyeBlinkLeft, ...)"))
