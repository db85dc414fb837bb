"""FapSequence: construction, slicing, equality, held values, units, normalisation."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fapkit import FapSequence, FapuValues
from fapkit.errors import FapkitError
from fapkit.stream import normalization_scale


def _seq(n=5, fps=25):
    rng = np.random.default_rng(1)
    values = rng.integers(-500, 500, size=(n, 68))
    mask = rng.random((n, 68)) < 0.5
    return FapSequence(fps, np.arange(n) * 2, mask, values)


def test_contract_dtypes_and_shapes():
    s = _seq()
    assert isinstance(s.fps, float)
    assert s.frame_numbers.dtype == np.int64 and s.frame_numbers.shape == (5,)
    assert s.mask.dtype == bool and s.mask.shape == (5, 68)
    assert s.values.dtype == np.int32 and s.values.shape == (5, 68)
    assert s.viseme.shape == (5, 4) and s.expression.shape == (5, 6)
    assert not s.values[:, :2].any()
    assert not s.values[~s.mask].any()          # unmasked entries are stored as 0


def test_from_tracks_names_numbers_rounding():
    s = FapSequence.from_tracks({"open_jaw": [0.4, 10.6, -3], 6: [1, 2, 3]}, fps=30)
    assert s.faps_used() == [3, 6]
    assert s.values[:, 2].tolist() == [0, 11, -3]
    assert s.track("stretch_l_cornerlip").tolist() == [1, 2, 3]
    assert s.track(4).mask.all()
    assert np.allclose(s.times, [0, 1 / 30, 2 / 30])
    assert s.duration == pytest.approx(0.1)


def test_from_tracks_errors():
    with pytest.raises(FapkitError, match="same length"):
        FapSequence.from_tracks({"open_jaw": [1, 2], 6: [1]}, fps=25)
    with pytest.raises(FapkitError, match="viseme/expression argument"):
        FapSequence.from_tracks({"viseme": [1]}, fps=25)
    with pytest.raises(FapkitError, match=r"mask must have shape \(2, 68\)"):
        FapSequence(25, [0, 1], np.zeros((2, 67), bool), np.zeros((2, 68)))
    with pytest.raises(FapkitError, match="finite"):
        FapSequence.from_tracks({"open_jaw": [np.nan]}, fps=25)


def test_viseme_expression_fields_kept_only_where_masked():
    vis = np.array([[1, 2, 63, 0], [3, 4, 10, 1]])
    s = FapSequence.from_tracks({}, fps=25, viseme=vis)
    assert s.mask[:, 0].all() and not s.mask[:, 1].any()
    assert s.viseme.tolist() == vis.tolist()
    m = s.mask.copy()
    m[1, 0] = False
    s2 = FapSequence(25, s.frame_numbers, m, s.values, vis)
    assert s2.viseme[1].tolist() == [0, 0, 0, 0]


def test_slicing_iteration_equality():
    s = _seq(6)
    assert len(s[1:4]) == 3 and s[1:4].frame_numbers.tolist() == [2, 4, 6]
    assert len(s[-1]) == 1 and s[-1].frame_numbers.tolist() == [10]
    assert s[s.frame_numbers >= 6] == s[3:]
    frames = list(s)
    assert frames[2].frame_number == 4 and np.array_equal(frames[2].values, s.values[2])
    assert FapSequence.from_frames(frames, s.fps) == s
    t = s.copy()
    assert t == s
    t.values[0, 5] += 1
    t.mask[0, 5] = True
    assert t != s
    assert s.time_slice(0.1, 0.3).frame_numbers.tolist() == [4, 6]
    assert FapSequence.concatenate([s[:2], s[2:]]) == s
    assert "6 frames at 25 fps" in repr(s)


def test_held_values_like_a_player():
    mask = np.zeros((4, 68), bool)
    values = np.zeros((4, 68))
    mask[1, 2], values[1, 2] = True, 100
    mask[3, 2], values[3, 2] = True, 50
    h = FapSequence(25, range(4), mask, values).held()
    assert h[:, 2].tolist() == [0, 100, 100, 50]


def test_model_units_round_trip():
    fapu = FapuValues.from_distances(IRISD0=12.0, ES0=64.0, ENS0=40.0, MNS0=30.0, MW0=52.0)
    s = FapSequence.from_tracks({"open_jaw": [1024, 512], "head_yaw": [100000, 0],
                                 "stretch_l_cornerlip": [1024, 0]}, fps=25)
    d = s.to_model_units(fapu)
    assert d[0, 2] == pytest.approx(30.0)        # 1024 MNS = MNS0
    assert d[0, 48] == pytest.approx(1.0)        # 100000 AU = 1 rad
    assert d[0, 5] == pytest.approx(52.0)
    back = FapSequence.from_model_units(d, fapu, fps=25, mask=s.mask)
    assert back == s


def test_normalized_round_trip_and_scale():
    scale = normalization_scale()
    assert scale[2] == 1080 and scale[46] == 153600 and scale[48] == 139626 and scale[0] == 1
    s = FapSequence.from_tracks({"open_jaw": [0, 540, 1080], 12: [-600, 0, 600]}, fps=30)
    n = s.to_normalized()
    assert n[:, 2].tolist() == [0, 0.5, 1.0] and n[:, 11].tolist() == [-1.0, 0, 1.0]
    assert FapSequence.from_normalized(n, fps=30, mask=s.mask) == s


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 20), st.integers(0, 2 ** 32 - 1))
def test_from_frames_inverts_iteration(n, seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((n, 68)) < 0.3
    s = FapSequence(10, np.cumsum(rng.integers(1, 3, n)), mask, rng.integers(-2000, 2000, (n, 68)),
                    rng.integers(0, 15, (n, 4)), rng.integers(0, 7, (n, 6)))
    assert FapSequence.from_frames(iter(s), 10) == s


def test_last_sent_rows_is_what_held_holds():
    seq = FapSequence.from_tracks({"open_jaw": [5, 6, 7, 8]}, 25)
    seq.mask[[1, 2], 2] = False
    rows = seq.last_sent_rows()
    assert rows[:, 2].tolist() == [0, 0, 0, 3]
    assert rows[:, 3].tolist() == [-1, -1, -1, -1]
    assert seq.held()[:, 2].tolist() == [5, 5, 5, 8]
    assert FapSequence.empty().last_sent_rows().shape == (0, 68)
