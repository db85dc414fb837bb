"""FAPU from neutral feature points, as the standard defines them (spec/fapu.csv)."""
import pytest

from fapkit import FapuValues
from fapkit.errors import FaceModelError

# A made-up neutral face in millimetres (x to the face's left, y up).
POINTS = {"3.1": (32, 46, 0), "3.3": (32, 34, 0), "3.2": (-32, 46, 0), "3.4": (-32, 34, 0),
          "3.5": (32, 40, 5), "3.6": (-32, 40, 5), "9.15": (0, 0, 20), "2.2": (0, -20, 15),
          "8.3": (25, -22, 10), "8.4": (-25, -22, 10)}


def test_fapu_from_feature_points():
    f = FapuValues.from_feature_points(POINTS)
    assert f.IRISD == pytest.approx(12 / 1024)
    assert f.ES == pytest.approx(64 / 1024)
    assert f.ENS == pytest.approx(40 / 1024)
    assert f.MNS == pytest.approx(20 / 1024)
    assert f.MW == pytest.approx(50 / 1024)
    assert f.AU == 1e-5
    assert f.distances()["MW0"] == pytest.approx(50)
    assert f.problems() == []
    assert f.of("open_jaw") == f.MNS and f.of("head_pitch") == 1e-5
    v = f.scale_vector()
    assert v[0] == v[1] == 0 and v[2] == f.MNS and v[18] == f.IRISD


def test_missing_point_is_named():
    pts = dict(POINTS)
    del pts["9.15"]
    with pytest.raises(FaceModelError, match="feature point 9.15 is needed"):
        FapuValues.from_feature_points(pts)


def test_problems_for_mirrored_or_odd_faces():
    mirrored = {k: (-x, y, z) for k, (x, y, z) in POINTS.items()}
    probs = FapuValues.from_feature_points(mirrored).problems()
    assert any("ES = " in p and "not positive" in p for p in probs)
    odd = FapuValues.from_distances(IRISD0=12, ES0=64, ENS0=40, MNS0=20, MW0=500)
    assert any("MW0/ES0" in p for p in odd.problems())
