"""FAPU (facial animation parameter units) of a face, from its neutral feature points.

A FAPU is a distance on the neutral face divided by 1024 (spec/fapu.csv, data-model.md section 2):
IRISD0 = 3.1.y - 3.3.y, ES0 = 3.5.x - 3.6.x, ENS0 = 3.5.y - 9.15.y, MNS0 = 9.15.y - 2.2.y,
MW0 = 8.3.x - 8.4.x; AU = 1e-5 rad. A FAP value times its FAPU is a displacement in model units.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from . import spec
from .errors import FaceModelError

DISTANCE_FAPUS = ("IRISD", "ES", "ENS", "MNS", "MW")
_AXIS = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class FapuValues:
    """The FAPUs of one face, in model units per unit (AU in radians per unit).

    ``IRISD0`` etc. (the neutral distances, 1024 units each) are properties.
    """

    IRISD: float
    ES: float
    ENS: float
    MNS: float
    MW: float
    AU: float = spec.AU_RADIANS

    @classmethod
    def from_distances(cls, IRISD0, ES0, ENS0, MNS0, MW0) -> "FapuValues":
        """From the neutral distances (the 0-suffixed values, as Xface .fdp files carry them)."""
        d = {fapu: spec.fapu(fapu).divisor for fapu in DISTANCE_FAPUS}
        return cls(IRISD0 / d["IRISD"], ES0 / d["ES"], ENS0 / d["ENS"], MNS0 / d["MNS"], MW0 / d["MW"])

    @classmethod
    def from_feature_points(cls, points: Mapping) -> "FapuValues":
        """From neutral feature-point positions ``{"3.1": (x, y, z), ...}`` in model units.

        Needs 3.1, 3.3, 3.5, 3.6, 9.15, 2.2, 8.3, 8.4 (IRISD is averaged over both eyes when
        3.2 and 3.4 are there too). Raises FaceModelError when a point is missing.
        """
        def coord(name, axis):
            if name not in points:
                raise FaceModelError(f"feature point {name} is needed for the FAPU but is missing")
            return float(np.asarray(points[name], dtype=np.float64)[_AXIS[axis]])

        zero = {}
        for name in DISTANCE_FAPUS:
            u = spec.fapu(name)
            zero[name] = coord(u.point_a, u.axis) - coord(u.point_b, u.axis)
        if "3.2" in points and "3.4" in points:
            # IRISD0 is defined on either eye (3.1-3.3 = 3.2-3.4); average the two.
            zero["IRISD"] = 0.5 * (zero["IRISD"] + coord("3.2", "y") - coord("3.4", "y"))
        return cls.from_distances(zero["IRISD"], zero["ES"], zero["ENS"], zero["MNS"], zero["MW"])

    def distances(self) -> dict:
        """The neutral distances IRISD0 .. MW0 in model units."""
        return {f"{n}0": getattr(self, n) * spec.fapu(n).divisor for n in DISTANCE_FAPUS}

    def problems(self) -> list:
        """Plain-language reasons these FAPUs cannot be right (empty when they look plausible).

        Checks: every distance positive; proportions within generous bounds of a human face
        (mouth width vs eye separation, mouth-nose vs eye-nose, iris vs eye separation).
        """
        out = []
        for n in DISTANCE_FAPUS:
            if not getattr(self, n) > 0:
                out.append(f"{n} = {getattr(self, n):.6g} is not positive (check the feature points "
                           f"{spec.fapu(n).point_a} and {spec.fapu(n).point_b} and the axis convention: "
                           "x to the face's left, y up)")
        if out:
            return out
        # Human proportions (anthropometric averages: MW0/ES0 ~ 0.8, MNS0/ENS0 ~ 0.5-0.7,
        # IRISD0/ES0 ~ 0.15-0.2); bounds are deliberately wide, 3x either way.
        for a, b, typical in (("MW", "ES", 0.8), ("MNS", "ENS", 0.6), ("IRISD", "ES", 0.17)):
            ratio = getattr(self, a) / getattr(self, b)
            if not typical / 3 <= ratio <= typical * 3:
                out.append(f"{a}0/{b}0 = {ratio:.3g} is far from a human face's ~{typical:g}")
        return out

    def scale_vector(self) -> np.ndarray:
        """Model units per FAP value for each FAP, float64 (68,); 0 for FAP 1/2."""
        out = np.zeros(spec.NUM_FAPS, np.float64)
        for f in spec.low_level_faps():
            out[f.index] = getattr(self, f.unit)
        return out

    def of(self, key) -> float:
        """Model units (or radians) per unit of one FAP."""
        return getattr(self, spec.fap(key).unit)
