"""The data model every part of fapkit meets in: ``FapSequence`` (and ``FapFrame``).

A FAP stream is a frame rate plus, per frame, a frame number, a mask saying which of the 68 FAPs
are sent, the low-level FAP values (integers in FAPU or AU) and the sub-fields of the two
high-level FAPs (viseme, expression). Producers make sequences, codecs move them to and from
bytes, consumers use them. Column ``k`` of every (n, 68) array is FAP ``k + 1``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Iterator, Mapping

import numpy as np

from . import spec
from .errors import FapkitError

#: viseme_select1, viseme_select2, viseme_blend, viseme_def (spec/high_level_fields.csv)
NUM_VISEME_FIELDS = len(spec.high_level_fields(spec.fap("viseme").number))
#: expression_select1, intensity1, select2, intensity2, init_face, expression_def
NUM_EXPRESSION_FIELDS = len(spec.high_level_fields(spec.fap("expression").number))


@dataclass
class FapFrame:
    """One frame of a stream (what streaming codecs yield and take).

    Attributes
    ----------
    frame_number : int
    mask : ndarray, bool (68,)
    values : ndarray, int32 (68,), FAPU/AU; entries 0 and 1 unused
    viseme : ndarray, int (4,)
    expression : ndarray, int (6,)
    """

    frame_number: int
    mask: np.ndarray
    values: np.ndarray
    viseme: np.ndarray = field(default_factory=lambda: np.zeros(NUM_VISEME_FIELDS, np.int32))
    expression: np.ndarray = field(default_factory=lambda: np.zeros(NUM_EXPRESSION_FIELDS, np.int32))


class FapSequence:
    """A FAP stream: frame rate, frame numbers, masks, values, viseme and expression fields.

    Parameters
    ----------
    fps : float
        Frames per second (> 0).
    frame_numbers : array_like of int, shape (n,)
        Frame index of each row; strictly increasing in a valid stream (``validate`` checks),
        and may start anywhere and have gaps.
    mask : array_like of bool, shape (n, 68)
        ``mask[i, k]`` says FAP ``k + 1`` is sent in row ``i``.
    values : array_like of int, shape (n, 68), FAPU (AU for rotations)
        Low-level FAP values; columns 0 and 1 are unused and kept at 0. Entries whose mask is
        False are stored as 0, so two sequences with the same content compare equal.
    viseme : array_like of int, shape (n, 4), optional
        viseme_select1, viseme_select2, viseme_blend, viseme_def (meaningful where mask[:, 0]).
    expression : array_like of int, shape (n, 6), optional
        expression_select1, expression_intensity1, expression_select2, expression_intensity2,
        init_face, expression_def (meaningful where mask[:, 1]).
    name : str
        Free-text name (the text header's name field).
    """

    __slots__ = ("fps", "frame_numbers", "mask", "values", "viseme", "expression", "name")

    def __init__(self, fps, frame_numbers, mask, values, viseme=None, expression=None, name="fapkit"):
        frame_numbers = np.asarray(frame_numbers, dtype=np.int64).reshape(-1)
        n = len(frame_numbers)
        mask = np.asarray(mask, dtype=bool)
        values = np.asarray(values)
        if mask.shape != (n, spec.NUM_FAPS):
            raise FapkitError(f"mask must have shape ({n}, {spec.NUM_FAPS}), got {mask.shape}")
        if values.shape != (n, spec.NUM_FAPS):
            raise FapkitError(f"values must have shape ({n}, {spec.NUM_FAPS}), got {values.shape}")
        if values.dtype.kind == "f":
            if not np.all(np.isfinite(values[mask])):
                raise FapkitError("values must be finite")
            values = np.rint(values)
        values = np.where(mask, values, 0).astype(np.int32)
        values[:, :2] = 0
        self.fps = float(fps)
        self.frame_numbers = frame_numbers
        self.mask = mask
        self.values = values
        self.viseme = self._sub_fields(viseme, n, NUM_VISEME_FIELDS, mask[:, 0], "viseme")
        self.expression = self._sub_fields(expression, n, NUM_EXPRESSION_FIELDS, mask[:, 1], "expression")
        self.name = str(name)

    @staticmethod
    def _sub_fields(arr, n, width, present, what):
        if arr is None:
            return np.zeros((n, width), np.int32)
        arr = np.asarray(arr)
        if arr.shape != (n, width):
            raise FapkitError(f"{what} must have shape ({n}, {width}), got {arr.shape}")
        return np.where(present[:, None], arr, 0).astype(np.int32)

    # ------------------------------------------------------------------ construction
    @classmethod
    def empty(cls, fps=25.0, name="fapkit") -> "FapSequence":
        """A sequence of no frames."""
        return cls(fps, np.zeros(0, np.int64), np.zeros((0, spec.NUM_FAPS), bool),
                   np.zeros((0, spec.NUM_FAPS), np.int32), name=name)

    @classmethod
    def from_arrays(cls, values, fps, mask=None, frame_numbers=None, start=0, **kw) -> "FapSequence":
        """From a (n, 68) value array; the mask defaults to every low-level FAP, frames to
        ``start, start + 1, ...``."""
        values = np.asarray(values)
        n = len(values)
        if mask is None:
            mask = np.zeros((n, spec.NUM_FAPS), bool)
            mask[:, 2:] = True
        if frame_numbers is None:
            frame_numbers = np.arange(start, start + n, dtype=np.int64)
        return cls(fps, frame_numbers, mask, values, **kw)

    @classmethod
    def from_tracks(cls, tracks: Mapping, fps, frame_numbers=None, start=0, viseme=None,
                    expression=None, name="fapkit") -> "FapSequence":
        """From named tracks: ``{"open_jaw": array (n,), 6: array (n,), ...}``, FAPU.

        Keys are FAP names or numbers (low-level only; pass viseme/expression arrays of shape
        (n, 4)/(n, 6) for FAP 1/2). Every track must have the same length. Float tracks are
        rounded to the nearest integer FAPU.
        """
        lengths = {len(np.asarray(v)) for v in tracks.values()}
        if viseme is not None:
            lengths.add(len(viseme))
        if expression is not None:
            lengths.add(len(expression))
        if len(lengths) > 1:
            raise FapkitError(f"all tracks must have the same length, got {sorted(lengths)}")
        n = lengths.pop() if lengths else 0
        values = np.zeros((n, spec.NUM_FAPS), np.float64)
        mask = np.zeros((n, spec.NUM_FAPS), bool)
        for key, track in tracks.items():
            f = spec.fap(key)
            if f.is_high_level:
                raise FapkitError(f"FAP {f.number} ({f.name}) is given as the viseme/expression argument")
            values[:, f.index] = np.asarray(track, dtype=np.float64)
            mask[:, f.index] = True
        if viseme is not None:
            mask[:, 0] = True
        if expression is not None:
            mask[:, 1] = True
        if frame_numbers is None:
            frame_numbers = np.arange(start, start + n, dtype=np.int64)
        return cls(fps, frame_numbers, mask, values, viseme, expression, name)

    @classmethod
    def from_frames(cls, frames: Iterable[FapFrame], fps, name="fapkit") -> "FapSequence":
        """Collect frames (as yielded by the streaming decoders) into a sequence."""
        frames = list(frames)
        if not frames:
            return cls.empty(fps, name)
        return cls(fps, [f.frame_number for f in frames], np.stack([f.mask for f in frames]),
                   np.stack([f.values for f in frames]), np.stack([f.viseme for f in frames]),
                   np.stack([f.expression for f in frames]), name)

    @classmethod
    def concatenate(cls, parts: Iterable["FapSequence"]) -> "FapSequence":
        """Join sequences of the same frame rate end to end (frame numbers kept as they are)."""
        parts = list(parts)
        if not parts:
            raise FapkitError("nothing to concatenate")
        fps = parts[0].fps
        if any(p.fps != fps for p in parts):
            raise FapkitError("cannot concatenate sequences of different frame rates")
        return cls(fps, np.concatenate([p.frame_numbers for p in parts]),
                   np.concatenate([p.mask for p in parts]), np.concatenate([p.values for p in parts]),
                   np.concatenate([p.viseme for p in parts]),
                   np.concatenate([p.expression for p in parts]), parts[0].name)

    # ------------------------------------------------------------------ container protocol
    def __len__(self) -> int:
        return len(self.frame_numbers)

    @property
    def n_frames(self) -> int:
        return len(self.frame_numbers)

    def frame(self, i: int) -> FapFrame:
        """Row ``i`` (0-based row, not frame number) as a FapFrame (copies)."""
        return FapFrame(int(self.frame_numbers[i]), self.mask[i].copy(), self.values[i].copy(),
                        self.viseme[i].copy(), self.expression[i].copy())

    def __iter__(self) -> Iterator[FapFrame]:
        for i in range(len(self)):
            yield self.frame(i)

    def __getitem__(self, key) -> "FapSequence":
        """Rows by slice, index array or boolean array; an int gives a one-frame sequence."""
        if isinstance(key, (int, np.integer)):
            key = slice(key, key + 1 if key != -1 else None)
        return FapSequence(self.fps, self.frame_numbers[key], self.mask[key], self.values[key],
                           self.viseme[key], self.expression[key], self.name)

    def time_slice(self, start_s=None, stop_s=None) -> "FapSequence":
        """Frames whose time lies in ``[start_s, stop_s)`` seconds."""
        t = self.times
        keep = np.ones(len(self), bool)
        if start_s is not None:
            keep &= t >= start_s
        if stop_s is not None:
            keep &= t < stop_s
        return self[keep]

    def __eq__(self, other) -> bool:
        if not isinstance(other, FapSequence):
            return NotImplemented
        return (self.fps == other.fps and np.array_equal(self.frame_numbers, other.frame_numbers)
                and np.array_equal(self.mask, other.mask) and np.array_equal(self.values, other.values)
                and np.array_equal(self.viseme, other.viseme)
                and np.array_equal(self.expression, other.expression))

    __hash__ = None

    def copy(self) -> "FapSequence":
        return FapSequence(self.fps, self.frame_numbers.copy(), self.mask.copy(), self.values.copy(),
                           self.viseme.copy(), self.expression.copy(), self.name)

    def __repr__(self) -> str:
        used = self.faps_used()
        return (f"FapSequence({len(self)} frames at {self.fps:g} fps, {self.duration:.2f} s, "
                f"{len(used)} FAPs used)")

    # ------------------------------------------------------------------ time and content
    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds, float64 (n,): frame_number / fps."""
        return self.frame_numbers / self.fps

    @property
    def duration(self) -> float:
        """Seconds from frame 0 to the end of the last frame (0 for an empty sequence)."""
        return float((self.frame_numbers[-1] + 1) / self.fps) if len(self) else 0.0

    def faps_used(self) -> list:
        """1-based numbers of the FAPs masked in at least one frame."""
        return [int(k) + 1 for k in np.flatnonzero(self.mask.any(axis=0))]

    def track(self, key) -> np.ma.MaskedArray:
        """One low-level FAP over time, int32 (n,) FAPU, masked where not sent."""
        f = spec.fap(key)
        return np.ma.MaskedArray(self.values[:, f.index], mask=~self.mask[:, f.index])

    def tracks(self) -> dict:
        """``{name: masked track}`` for every low-level FAP used."""
        return {spec.fap(k).name: self.track(k) for k in self.faps_used() if k >= spec.FIRST_LOW_LEVEL}

    def last_sent_rows(self) -> np.ndarray:
        """For each row and FAP, the row of the last frame up to it that sent the FAP (-1
        before it is first sent): what a player holds. int64 (n, 68)."""
        idx = np.where(self.mask, np.arange(len(self))[:, None], -1)
        if len(idx):
            np.maximum.accumulate(idx, axis=0, out=idx)
        return idx

    def held(self) -> np.ndarray:
        """Values as a player sees them: a FAP not sent in a frame keeps its last sent value
        (0, the neutral face, before it is first sent). int32 (n, 68), FAPU."""
        if len(self) == 0:
            return self.values.copy()
        idx = self.last_sent_rows()
        out = np.take_along_axis(self.values, np.maximum(idx, 0), axis=0)
        out[idx < 0] = 0
        return out

    # ------------------------------------------------------------------ units
    def to_model_units(self, fapu) -> np.ndarray:
        """Displacements in model units (radians for AU FAPs), float64 (n, 68).

        ``fapu`` is a ``fapkit.fapu.FapuValues`` (model units per FAPU) for a given face.
        """
        return self.values * fapu.scale_vector()[None, :]

    @classmethod
    def from_model_units(cls, displacement, fapu, fps, mask=None, **kw) -> "FapSequence":
        """Inverse of ``to_model_units``: model units (radians for AU) -> rounded FAPU."""
        scale = fapu.scale_vector()
        displacement = np.asarray(displacement, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            values = np.where(scale > 0, displacement / np.where(scale > 0, scale, 1), 0)
        return cls.from_arrays(values, fps, mask=mask, **kw)

    def to_normalized(self, scale=None) -> np.ndarray:
        """The paper's normalised values in [-1, 1] (section 4), float64 (n, 68).

        Each FAP is divided by ``scale`` (68,), by default the larger magnitude of its
        typical range (spec/faps.csv); values beyond the typical range fall outside [-1, 1].
        """
        scale = normalization_scale() if scale is None else np.asarray(scale, np.float64)
        return np.where(self.mask, self.values / scale, 0.0)

    @classmethod
    def from_normalized(cls, normalized, fps, mask=None, scale=None, **kw) -> "FapSequence":
        """Inverse of ``to_normalized``: [-1, 1] values (n, 68) -> FAPU integers."""
        scale = normalization_scale() if scale is None else np.asarray(scale, np.float64)
        return cls.from_arrays(np.asarray(normalized, np.float64) * scale, fps, mask=mask, **kw)


def normalization_scale() -> np.ndarray:
    """Per-FAP divisor for the paper's [-1, 1] normalisation, float64 (68,), FAPU.

    The larger magnitude of the typical range (spec/faps.csv typical_min/typical_max);
    1 for FAP 1/2, which are not normalised.
    """
    lo = np.abs(spec.bound_column("typical_min")).astype(np.float64)
    hi = np.abs(spec.bound_column("typical_max")).astype(np.float64)
    s = np.maximum(lo, hi)
    s[s == 0] = 1.0
    return s
