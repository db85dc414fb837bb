"""Checks of a FAP stream against the standard's tables, and against a face's FAPUs.

``validate(seq, face=None)`` returns a list of ``Finding`` (severity, frame, FAP, message).
Severities: ``error`` (no bitstream or player can take it as it is), ``warning`` (legal but
unusual: outside the default or typical range, negative values of a unidirectional FAP),
``info`` (facts about the face and how far the stream moves it).
Everything is driven by spec/faps.csv: no range is repeated here.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import spec
from .fapu import FapuValues
from .stream import FapSequence

ERROR, WARNING, INFO = "error", "warning", "info"


@dataclass(frozen=True)
class Finding:
    """One result of a check.

    severity : "error" | "warning" | "info"
    frame : int or None, frame number (not row) of the first frame concerned
    fap : int or None, 1-based FAP number
    message : str
    count : int, how many frames the finding covers
    """

    severity: str
    frame: int | None
    fap: int | None
    message: str
    count: int = 1

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.fap is not None:
            d["fap_name"] = spec.fap(self.fap).name
        return d

    def __str__(self) -> str:
        where = []
        if self.frame is not None:
            where.append(f"frame {self.frame}")
        if self.fap is not None:
            where.append(f"FAP {self.fap} {spec.fap(self.fap).name}")
        more = f" ({self.count} frames)" if self.count > 1 else ""
        return f"{self.severity}: {', '.join(where)}{': ' if where else ''}{self.message}{more}"


def validate(seq: FapSequence, face=None) -> list:
    """Check ``seq``; with ``face`` also check the face's FAPUs and the motion in model units.

    Parameters
    ----------
    seq : FapSequence
    face : None, FapuValues, a mapping of feature points {"3.1": (x, y, z), ...}, an object
        with a ``fapu`` attribute (a head model or FDP file read by fapkit.io.fdp), or a path
        to a feature-point / FDP file.

    Returns
    -------
    list of Finding, errors first.
    """
    findings = []
    findings += _check_timing(seq)
    findings += _check_low_level(seq)
    findings += _check_high_level(seq)
    findings += _check_unnormalised(seq)
    if face is not None:
        findings += _check_face(seq, _fapu_of(face))
    order = {ERROR: 0, WARNING: 1, INFO: 2}
    return sorted(findings, key=lambda f: (order[f.severity], f.frame if f.frame is not None else -1,
                                           f.fap or 0))


def has_errors(findings) -> bool:
    return any(f.severity == ERROR for f in findings)


def _fapu_of(face) -> FapuValues:
    if isinstance(face, FapuValues):
        return face
    fapu = getattr(face, "fapu", None)
    if isinstance(fapu, FapuValues):
        return fapu
    if isinstance(face, dict):
        return FapuValues.from_feature_points(face)
    from .io.fdp import read_fdp  # a path to a feature-point or Xface FDP file
    fdp = read_fdp(face)
    if fdp.fapu is None:
        from .errors import FaceModelError
        raise FaceModelError(f"{face}: gives no FAPU (no coordinates for the FAPU feature points)")
    return fdp.fapu


def _first_rows(bad: np.ndarray):
    """For a (n, 68) bool array: per FAP column with any True, (column, first row, count)."""
    cols = np.flatnonzero(bad.any(axis=0))
    for k in cols:
        rows = np.flatnonzero(bad[:, k])
        yield int(k), int(rows[0]), len(rows)


#: A skip of frame numbers longer than this (at the stream's rate) is warned about.
LONG_GAP_SECONDS = 60.0


def _check_timing(seq):
    out = []
    if not np.isfinite(seq.fps) or seq.fps <= 0:
        out.append(Finding(ERROR, None, None, f"frame rate {seq.fps:g} is not a positive number"))
    elif seq.fps > 1000:
        out.append(Finding(WARNING, None, None, f"frame rate {seq.fps:g} fps is implausibly high"))
    fn = seq.frame_numbers
    if len(fn):
        if fn[0] < 0:
            out.append(Finding(ERROR, int(fn[0]), None, "frame numbers must not be negative"))
        steps = np.diff(fn)
        bad = np.flatnonzero(steps <= 0)
        if len(bad):
            i = int(bad[0]) + 1
            out.append(Finding(ERROR, int(fn[i]), None,
                               f"frame numbers must increase: {fn[i - 1]} is followed by {fn[i]}",
                               count=len(bad)))
        gaps = np.flatnonzero(steps > 1)
        if len(gaps):
            i = int(gaps[0]) + 1
            out.append(Finding(INFO, int(fn[i]), None,
                               f"frame numbers skip from {fn[i - 1]} to {fn[i]}", count=len(gaps)))
        # Skipped frames are held, which is ordinary; a skip of minutes is more likely a broken
        # frame number (a player or renderer would hold one frame that long).
        if np.isfinite(seq.fps) and seq.fps > 0:
            long = np.flatnonzero(steps - 1 > LONG_GAP_SECONDS * seq.fps)
            if len(long):
                i = int(long[0]) + 1
                gap = int(steps[i - 1]) - 1
                out.append(Finding(WARNING, int(fn[i]), None,
                                   f"frame numbers jump from {fn[i - 1]} to {fn[i]}: {gap} frames "
                                   f"({gap / seq.fps:.4g} s) are held; is the frame number right?",
                                   count=len(long)))
    else:
        out.append(Finding(WARNING, None, None, "the stream has no frames"))
    return out


def _check_low_level(seq):
    out = []
    v = seq.values.astype(np.int64)
    m = seq.mask
    fn = seq.frame_numbers
    steps = spec.quant_steps()
    carriable = spec.MAX_BOUND_STEPS * steps
    i_lo, i_hi = spec.bound_column("i_min") * steps, spec.bound_column("i_max") * steps
    t_lo, t_hi = spec.bound_column("typical_min"), spec.bound_column("typical_max")
    low = np.zeros(spec.NUM_FAPS, bool)
    low[spec.FIRST_LOW_LEVEL - 1:] = True
    checks = (
        (ERROR, (np.abs(v) > carriable) & m & low,
         lambda k, x: f"value {x} exceeds what any FBA bitstream can carry "
                      f"(|value| <= 31*60*{steps[k]} = {carriable[k]})"),
        (WARNING, ((v < i_lo) | (v > i_hi)) & m & low & ~(np.abs(v) > carriable),
         lambda k, x: f"value {x} is outside the default I-frame range {i_lo[k]}..{i_hi[k]} "
                      "(a bitstream must send new bounds)"),
        (WARNING, ((v < t_lo) | (v > t_hi)) & m & low,
         lambda k, x: f"value {x} is outside the typical range {t_lo[k]}..{t_hi[k]}"),
    )
    for severity, bad, msg in checks:
        for k, r, count in _first_rows(bad):
            out.append(Finding(severity, int(fn[r]), k + 1, msg(k, int(v[r, k])), count))
    uni = np.array([f.is_unidirectional for f in spec.faps()])
    for k, r, count in _first_rows((v < 0) & m & uni):
        out.append(Finding(WARNING, int(fn[r]), k + 1,
                           f"negative value {int(v[r, k])} for a unidirectional FAP "
                           f"(positive means {spec.fap(k + 1).direction} only)", count))
    return out


def _check_high_level(seq):
    out = []
    for fap_no, arr in ((1, seq.viseme), (2, seq.expression)):
        present = seq.mask[:, fap_no - 1]
        for field in spec.high_level_fields(fap_no):
            col = arr[:, field.index]
            bad = present & ((col < field.min) | (col > field.max))
            rows = np.flatnonzero(bad)
            if len(rows):
                r = int(rows[0])
                out.append(Finding(ERROR, int(seq.frame_numbers[r]), fap_no,
                                   f"{field.name} = {int(col[r])} is outside {field.min}..{field.max}",
                                   len(rows)))
    return out


def _check_unnormalised(seq):
    """Streams written in model units instead of FAPU: tiny values everywhere."""
    m = seq.mask.copy()
    m[:, :2] = False
    if not m.any() or len(seq) < 5:
        return []
    mags = np.abs(seq.values[m])
    if mags.max() <= 3 and (mags > 0).mean() > 0.05:
        return [Finding(WARNING, None, None,
                        f"all low-level values are within +-{int(mags.max())}: the stream looks "
                        "unnormalised (model units such as millimetres or metres, or floats "
                        "rounded to FAPU integers); FAP values are integers in FAPU = distance/1024")]
    return []


def _check_face(seq, fapu: FapuValues):
    out = []
    for p in fapu.problems():
        out.append(Finding(ERROR if "not positive" in p else WARNING, None, None, f"face: {p}"))
    d = fapu.distances()
    out.append(Finding(INFO, None, None, "face FAPU distances: " +
                       ", ".join(f"{k} = {v:.4g}" for k, v in d.items())))
    if any("not positive" in p for p in fapu.problems()):
        return out
    scale = fapu.scale_vector()
    ref = d["ES0"]  # relate every displacement to the face's size (eye separation)
    for f in spec.low_level_faps():
        col = seq.mask[:, f.index]
        if not col.any():
            continue
        peak = int(np.abs(seq.values[col, f.index]).max())
        if peak == 0:
            continue
        if f.is_rotation:
            deg = np.degrees(peak * scale[f.index])
            text = f"moves up to {deg:.3g} degrees"
            big = deg > 90
        else:
            dist = peak * scale[f.index]
            text = f"moves its feature point up to {dist:.4g} model units ({100 * dist / ref:.3g}% of ES0)"
            big = dist > ref
        out.append(Finding(WARNING if big else INFO, None, f.number,
                           text + (" — more than a face can plausibly move" if big else "")))
    return out
