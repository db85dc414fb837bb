"""Viseme curves as JSON (``.visemes.json``): the weights of the 15 MPEG-4 visemes (OVRLipSync's
sil, PP, ... ou; spec/visemes.csv) per frame, as FAP 1 blends them (``fapkit.io._mouth``)::

    {"format": "mpeg4-visemes", "name": ..., "fps": 30, "visemes": ["sil", ..., "ou"],
     "frames": [0, 1, ...], "weights": [[15 weights] or null (FAP 1 not sent), ...]}
"""
from __future__ import annotations

import json
import re

import numpy as np

from .. import spec
from ..errors import DecodeError, EncodeError
from ..stream import FapSequence
from . import _mouth
from ._tabular import format_fps
from .registry import Format, register_format
from .visemes_csv import format_weight

FORMAT_TAG = "mpeg4-visemes"
_SNIFF = re.compile(rb'\A(\xef\xbb\xbf)?\s*\{\s*"format"\s*:\s*"' + FORMAT_TAG.encode() + rb'"')


def decode_visemes_json(data: bytes, source: str = "<bytes>") -> FapSequence:
    """A FAP 1 stream of viseme-curve JSON (bytes)."""
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise DecodeError("not UTF-8 text (expected viseme curves JSON)", source=source) from None
    except json.JSONDecodeError as exc:
        raise DecodeError(f"not JSON: {exc.msg} (column {exc.colno})", source=source,
                          line=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_TAG:
        raise DecodeError(f'expected an object with "format": "{FORMAT_TAG}"', source=source)
    fps = doc.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0:
        raise DecodeError(f'expected "fps" > 0, got {fps!r}', source=source)
    if doc.get("visemes") != list(_mouth.VISEME_NAMES):
        raise DecodeError(f'expected "visemes": {list(_mouth.VISEME_NAMES)}', source=source)
    frames, weights = doc.get("frames"), doc.get("weights")
    if not isinstance(frames, list) or not isinstance(weights, list) or len(frames) != len(weights):
        raise DecodeError('expected "frames" and "weights" lists of the same length', source=source)
    n = len(frames)
    if not all(isinstance(f, int) and not isinstance(f, bool) for f in frames) or \
            any(b <= a for a, b in zip(frames, frames[1:])):
        raise DecodeError('expected "frames": increasing integers', source=source)
    sent = np.array([w is not None for w in weights], bool)
    w = np.zeros((n, spec.NUM_VISEMES))
    for i in np.flatnonzero(sent):
        row = weights[i]
        if not isinstance(row, list) or len(row) != spec.NUM_VISEMES or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in row):
            raise DecodeError(f"weights[{i}]: expected {spec.NUM_VISEMES} numbers or null",
                              source=source)
        if not all(x >= 0 for x in row) or not sum(row) > 0:
            raise DecodeError(f"weights[{i}]: expected weights >= 0 with at least one above 0",
                              source=source)
        w[i] = row
    fields = np.zeros((n, 4), np.int32)
    fields[sent] = _mouth.weights_to_fields(w[sent], source)
    mask = np.zeros((n, spec.NUM_FAPS), bool)
    mask[:, 0] = sent
    name = doc.get("name", "fapkit")
    return FapSequence(fps, np.asarray(frames, np.int64).reshape(-1), mask,
                       np.zeros((n, spec.NUM_FAPS), np.int32), fields,
                       name=name if isinstance(name, str) else "fapkit")


def encode_visemes_json(seq: FapSequence) -> bytes:
    """Viseme-curve JSON (bytes) of a stream's FAP 1: one frame's weights per line."""
    w = _mouth.viseme_weights(seq)
    rows = ["null" if np.isnan(r[0]) else "[" + ", ".join(format_weight(x) for x in r) + "]"
            for r in w.tolist()]
    return ("{\n"
            f'  "format": "{FORMAT_TAG}",\n'
            f'  "name": {json.dumps(seq.name)},\n'
            f'  "fps": {format_fps(seq.fps)},\n'
            f'  "visemes": {json.dumps(list(_mouth.VISEME_NAMES))},\n'
            f'  "frames": {json.dumps(seq.frame_numbers.tolist())},\n'
            '  "weights": [' + ("\n    " + ",\n    ".join(rows) + "\n  " if rows else "") + "]\n"
            "}\n").encode("utf-8")


def sniff(head: bytes) -> bool:
    return _SNIFF.match(head) is not None


def _reader(f, source="<stream>", **kw):
    if kw:
        raise TypeError(f"the visemes-json reader takes no options, got {', '.join(kw)}")
    return decode_visemes_json(f.read(), source=source)


def _writer(seq, f, **kw):
    if kw:
        raise EncodeError(f"the visemes-json writer takes no options, got {', '.join(kw)}")
    f.write(encode_visemes_json(seq))


register_format(Format("visemes-json", (".visemes.json", ".json"), sniff, _reader, _writer,
                       "viseme curves, JSON: per frame the weights of the 15 MPEG-4 visemes"))
