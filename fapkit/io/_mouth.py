"""FAP 1 (viseme) as viseme weights and as mouth cues, for the curve and cue formats.

Weights: the standard's blend (spec/high_level_fields.csv, viseme_blend): viseme_select1 has
weight blend/63, viseme_select2 (63 - blend)/63 (both add up when they are the same viseme).
Cues: the mouth shapes of spec/mouth_cues.csv; a shape sends its ``fap1_viseme`` as a pure
viseme (select1 = select2, blend 63), and a viseme shows the shape that stands for it.
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from .. import spec
from .._files import OutputWriter, check_output, open_output
from ..errors import DecodeError, EncodeError, FormatWarning
from ..stream import NUM_VISEME_FIELDS, FapSequence

#: viseme_blend's largest value: weight of viseme_select1 = blend / BLEND_MAX
BLEND_MAX = spec.high_level_field("viseme_blend").max
VISEME_NAMES = tuple(v.name for v in spec.visemes())
REST_SHAPE = next(s.shape for s in spec.mouth_shapes() if s.fap1_viseme == spec.viseme("sil").number)


def shape_names() -> tuple:
    return tuple(s.shape for s in spec.mouth_shapes())


def _shape_of_viseme() -> dict:
    return {spec.viseme(v).number: s.shape for s in spec.mouth_shapes() for v in s.visemes}


def viseme_weights(seq: FapSequence) -> np.ndarray:
    """Weights of the 15 visemes per frame, float64 (n, 15) in 0..1 (each sent row sums to 1),
    NaN in the rows that do not send FAP 1."""
    n = len(seq)
    w = np.full((n, spec.NUM_VISEMES), np.nan)
    sent = seq.mask[:, 0]
    rows = np.flatnonzero(sent)
    w[rows] = 0.0
    s1, s2, blend = (seq.viseme[rows, k] for k in range(3))
    np.add.at(w, (rows, s1), blend / BLEND_MAX)
    np.add.at(w, (rows, s2), (BLEND_MAX - blend) / BLEND_MAX)
    return w


def weights_to_fields(weights: np.ndarray, source: str = "<stream>", lines=None) -> np.ndarray:
    """FAP 1's fields (n, 4) int32 from viseme weights (n, 15): the two largest weights
    (select1 the larger, ties to the lower viseme), blend = their ratio in 1/63; a row with one
    viseme is that viseme pure. More than two visemes cannot be carried: a FormatWarning says
    how many rows lost some. ``lines`` (n,) names the line of each row in errors."""
    weights = np.asarray(weights, np.float64)
    bad = ~np.isfinite(weights) | (weights < 0)
    total = weights.sum(axis=1) if len(weights) else np.zeros(0)
    for i in np.flatnonzero(bad.any(axis=1) | (total <= 0)):
        line = None if lines is None else int(lines[i])
        raise DecodeError("expected viseme weights >= 0 with at least one above 0", source=source,
                          line=line)
    order = np.argsort(-weights, axis=1, kind="stable")
    s1, s2 = order[:, 0], order[:, 1]
    w1 = np.take_along_axis(weights, s1[:, None], 1)[:, 0]
    w2 = np.take_along_axis(weights, s2[:, None], 1)[:, 0]
    pure = w2 == 0
    s2 = np.where(pure, s1, s2)
    blend = np.rint(BLEND_MAX * w1 / (w1 + w2)).astype(np.int32)
    lost = int(((weights > 0).sum(axis=1) > 2).sum())
    if lost:
        warnings.warn(f"{source}: {lost} frame(s) have more than two visemes; FAP 1 carries the two "
                      "largest", FormatWarning, stacklevel=3)
    fields = np.zeros((len(weights), NUM_VISEME_FIELDS), np.int32)
    fields[:, 0], fields[:, 1], fields[:, 2] = s1, s2, blend
    return fields


def canonical_viseme_fields(fields: np.ndarray) -> np.ndarray:
    """FAP 1 fields (n, 4) in the form ``weights_to_fields`` gives for the same weights
    (select1 the heavier viseme, a pure viseme as select1 = select2 with blend 63, def 0): two
    streams show the same visemes when their canonical fields are equal."""
    fields = np.asarray(fields)
    w = np.zeros((len(fields), spec.NUM_VISEMES))
    rows = np.arange(len(fields))
    np.add.at(w, (rows, fields[:, 0]), fields[:, 2] / BLEND_MAX)
    np.add.at(w, (rows, fields[:, 1]), (BLEND_MAX - fields[:, 2]) / BLEND_MAX)
    return weights_to_fields(w) if len(fields) else np.zeros((0, NUM_VISEME_FIELDS), np.int32)


def target_table(items, faps_of) -> np.ndarray:
    """Low-level FAP targets per item, float64 (len(items), 68), FAPU: row ``item.number`` of
    ``faps_of(item.number)``'s (FAP number, value) pairs (spec.viseme_faps for the 15 pure
    visemes, spec.expression_faps for the expressions)."""
    items = list(items)
    t = np.zeros((len(items), spec.NUM_FAPS))
    for item in items:
        for number, value in faps_of(item.number):
            t[item.number, number - 1] = value
    return t


def _viseme_targets() -> np.ndarray:
    """Low-level FAPs of the 15 pure visemes, float64 (15, 68), FAPU (spec/viseme_faps.csv)."""
    return target_table(spec.visemes(), spec.viseme_faps)


def held_visemes(seq: FapSequence, before=None) -> tuple:
    """FAP 1's fields as a player holds them: ``(fields int (n, 4), shown bool (n,))``, a row
    not sending FAP 1 showing the last one sent (``before`` (4,), from an earlier chunk, until
    the stream sends one; None: nothing shown)."""
    last = seq.last_sent_rows()[:, 0]
    fields = seq.viseme[np.maximum(last, 0)].copy()
    shown = last >= 0
    if before is not None:
        fields[~shown] = before
        shown = np.ones(len(seq), bool)
    return fields, shown


def viseme_fap_values(fields, shown=None) -> np.ndarray:
    """The low-level FAPs FAP 1's fields (n, 4) show, float64 (n, 68), FAPU: the blend of the
    two visemes' targets (spec/viseme_faps.csv) as the fields weigh them; 0 where not
    ``shown`` (n,)."""
    fields = np.asarray(fields).reshape(-1, NUM_VISEME_FIELDS)
    t = _viseme_targets()
    w1 = fields[:, 2:3] / BLEND_MAX
    out = w1 * t[fields[:, 0]] + (1.0 - w1) * t[fields[:, 1]]
    if shown is not None:
        out[~np.asarray(shown, bool)] = 0.0
    return out


def dominant_visemes(seq: FapSequence, before: int = -1) -> np.ndarray:
    """The viseme a player shows most of at each frame, int (n,): FAP 1 held from the last
    frame that sent it (the standard's player semantics); ``before`` (-1: none) where no frame
    up to it sent FAP 1 (the viseme held from earlier frames, for a stream seen in chunks)."""
    last = seq.last_sent_rows()[:, 0]
    s1, s2, blend = seq.viseme[:, 0], seq.viseme[:, 1], seq.viseme[:, 2]
    # select1 wins a tie, as weights_to_fields puts the heavier (or first) viseme there
    dom = np.where(2 * blend >= BLEND_MAX, s1, s2)
    return np.where(last >= 0, dom[np.maximum(last, 0)], before)


class CueTracker:
    """Mouth cues of a stream seen in chunks (frames in order): ``add(chunk)`` returns the new
    cues ``[(start_frame, shape), ...]`` at each change of shape (the first at frame 0: rest
    until the stream begins; frames before FAP 1 is first sent are at rest, and a gap in the
    frame numbers holds the shape before it, as a player does); ``end`` is the frame after the
    last one added."""

    def __init__(self):
        self._of = _shape_of_viseme()
        self._held, self.shape, self.end = -1, None, 0

    def add(self, chunk: FapSequence) -> list:
        if not len(chunk):
            return []
        dom = dominant_visemes(chunk, self._held)
        self._held = int(dom[-1])
        cues = []
        if self.shape is None and chunk.frame_numbers[0] > 0:
            cues.append((0, REST_SHAPE))
            self.shape = REST_SHAPE
        for fn, d in zip(chunk.frame_numbers.tolist(), dom.tolist()):
            shape = REST_SHAPE if d < 0 else self._of[d]
            if shape != self.shape:
                cues.append((fn, shape))
                self.shape = shape
        self.end = int(chunk.frame_numbers[-1]) + 1
        return cues


def stream_to_cues(seq: FapSequence) -> tuple:
    """Mouth cues of a whole stream (``CueTracker``): ``([(start_frame, shape), ...], end)``
    in frames of ``seq.fps``; a stream of no frames is one rest cue at 0."""
    tracker = CueTracker()
    cues = tracker.add(seq)
    return (cues or [(0, REST_SHAPE)]), tracker.end


def cues_to_stream(cues, end_frame: int, fps: float, name: str = "fapkit", source: str = "<stream>",
                   lines=None) -> FapSequence:
    """A FAP 1 stream of cues ``[(start_frame, shape), ...]`` (start frames non-decreasing):
    frames 0 .. end_frame - 1, each showing the shape of the last cue that started at or
    before it (a cue shorter than a frame is dropped). ``lines`` names each cue's line in
    errors."""
    by_shape = {s.shape: s.fap1_viseme for s in spec.mouth_shapes()}
    n = max(int(end_frame), 0)
    vis = np.zeros(n, np.int32)
    starts = [c[0] for c in cues]
    for k, (start, shape) in enumerate(cues):
        line = None if lines is None else lines[k]
        if shape not in by_shape:
            raise DecodeError(f"unknown mouth shape {shape!r}, expected one of "
                              f"{', '.join(shape_names())}", source=source, line=line)
        if k and start < starts[k - 1]:
            raise DecodeError(f"cue starts before the one above it (frame {start} < "
                              f"{starts[k - 1]})", source=source, line=line)
        stop = starts[k + 1] if k + 1 < len(cues) else n
        vis[max(start, 0):max(min(stop, n), 0)] = by_shape[shape]
    fields = np.zeros((n, NUM_VISEME_FIELDS), np.int32)
    fields[:, 0] = fields[:, 1] = vis
    fields[:, 2] = BLEND_MAX
    mask = np.zeros((n, spec.NUM_FAPS), bool)
    mask[:, 0] = True
    return FapSequence(fps, np.arange(n), mask, np.zeros((n, spec.NUM_FAPS), np.int32), fields,
                       name=name)


class LineWriter(OutputWriter):
    """Base of the streaming writers of the line-based cue and curve formats (``open_writer``):
    ``head`` once, ``lines(chunk)`` per chunk, ``tail()`` at ``close``. The output is what the
    format's encoder gives for all the chunks at once; a path appears only at ``close``."""

    format_name = ""

    def __init__(self, path_or_file, fps, name=None, **opts):
        if opts:
            raise EncodeError(f"the {self.format_name} writer takes no options, got {', '.join(opts)}")
        f = float(fps)
        if not (np.isfinite(f) and f > 0):
            raise EncodeError(f"frame rate {fps!r} is not a positive number")
        if isinstance(path_or_file, (str, os.PathLike)):
            check_output(path_or_file)         # refuse before any frame is computed
        self.fps, self.name, self._closed = f, name, False
        self._out = open_output(path_or_file)
        self._out.file.write(self.head())

    def head(self) -> bytes:
        return b""

    def write(self, chunk: FapSequence) -> None:
        if self._closed:
            raise EncodeError(f"{self.format_name} writer: write after close")
        if chunk.fps != self.fps:
            raise EncodeError(f"{self.format_name} writer: a chunk at {chunk.fps:g} fps in a stream "
                              f"at {self.fps:g} fps")
        self._out.file.write(self.lines(chunk))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._out.file.write(self.tail())
        self._out.commit()

    def abort(self) -> None:
        if not self._closed:
            self._closed = True
            self._out.discard()
