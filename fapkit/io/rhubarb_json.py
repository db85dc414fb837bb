"""Rhubarb Lip Sync's JSON mouth cues: ``{"metadata": {"soundFile", "duration"}, "mouthCues":
[{"start", "end", "value"}, ...]}`` (seconds; values the shapes A-H and X of
spec/mouth_cues.csv), cues end to end from 0 to the duration.

Reading gives a FAP 1 stream at ``fps`` (default 30), frames 0 up to the last cue's end; writing
gives one cue per change of the dominant viseme, the last ending with the stream's last frame.
"""
from __future__ import annotations

import json
import re

from ..errors import DecodeError, EncodeError
from ..stream import FapSequence
from . import _mouth
from ._tabular import cue_time
from .registry import Format, register_format

DEFAULT_FPS = 30.0
_SNIFF = re.compile(rb'\A(\xef\xbb\xbf)?\s*\{\s*"(metadata|mouthCues)"\s*:')


def decode_rhubarb_json(data: bytes, source: str = "<bytes>", *, fps: float = DEFAULT_FPS) -> FapSequence:
    """A FAP 1 stream (at ``fps``) of Rhubarb JSON cues (bytes)."""
    fps = float(fps)
    if not fps > 0:
        raise DecodeError(f"the frame rate must be > 0, got {fps:g}", source=source)
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise DecodeError("not UTF-8 text (expected Rhubarb JSON)", source=source) from None
    except json.JSONDecodeError as exc:
        raise DecodeError(f"not JSON: {exc.msg} (column {exc.colno})", source=source,
                          line=exc.lineno) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("mouthCues"), list):
        raise DecodeError('expected an object with a "mouthCues" list', source=source)
    cues, end = [], 0
    for k, cue in enumerate(doc["mouthCues"]):
        where = f"mouthCues[{k}]"
        if not isinstance(cue, dict) or not {"start", "end", "value"} <= set(cue):
            raise DecodeError(f'{where}: expected {{"start", "end", "value"}}', source=source)
        start, stop, value = cue["start"], cue["end"], cue["value"]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (start, stop)) \
                or not 0 <= start <= stop:
            raise DecodeError(f"{where}: expected 0 <= start <= end (seconds), got {start!r}, "
                              f"{stop!r}", source=source)
        if value not in _mouth.shape_names():
            raise DecodeError(f"{where}: unknown mouth shape {value!r}, expected one of "
                              f"{', '.join(_mouth.shape_names())}", source=source)
        if cues and round(start * fps) < cues[-1][0]:
            raise DecodeError(f"{where}: the cue starts before the one above it", source=source)
        cues.append((round(start * fps), value))
        end = max(end, round(stop * fps))
    name = doc.get("metadata", {}).get("soundFile", "") if isinstance(doc.get("metadata"), dict) else ""
    return _mouth.cues_to_stream(cues, end, fps, name=name or "fapkit", source=source)


def encode_rhubarb_json(seq: FapSequence, sound_file: str | None = None) -> bytes:
    """Rhubarb JSON cues (bytes) of a stream's FAP 1; ``sound_file`` goes to metadata (None:
    the stream's name, which reading sets from it; empty for fapkit's default name)."""
    if sound_file is None:
        sound_file = "" if seq.name == "fapkit" else seq.name
    cues, end = _mouth.stream_to_cues(seq)
    rows = []
    for k, (f, shape) in enumerate(cues):
        stop = cues[k + 1][0] if k + 1 < len(cues) else end
        rows.append(f'    {{ "start": {cue_time(f, seq.fps)}, "end": {cue_time(stop, seq.fps)}, '
                    f'"value": "{shape}" }}')
    return ("{\n"
            '  "metadata": {\n'
            f'    "soundFile": {json.dumps(str(sound_file))},\n'
            f'    "duration": {cue_time(end, seq.fps)}\n'
            "  },\n"
            '  "mouthCues": [\n' + ",\n".join(rows) + "\n  ]\n}\n").encode("utf-8")


def sniff(head: bytes) -> bool:
    return _SNIFF.match(head) is not None


def _reader(f, source="<stream>", **kw):
    return decode_rhubarb_json(f.read(), source=source, **kw)


def _writer(seq, f, sound_file: str | None = None, **kw):
    if kw:
        raise EncodeError(f"the rhubarb-json writer takes only sound_file, got {', '.join(kw)}")
    f.write(encode_rhubarb_json(seq, sound_file))


register_format(Format("rhubarb-json", (".json",), sniff, _reader, _writer,
                       "Rhubarb Lip Sync mouth cues, JSON (metadata + mouthCues start/end/value)"))
