"""Pause detection and decay, the eq. 9 filter and FAPU conversion (postprocess.py)."""
import numpy as np

from fapkit import spec
from fapkit.speech import postprocess as P


def test_detect_pauses_floor_and_relative():
    e = np.array([-80.0, -50.0, -20.0, -56.0, -30.0])
    peak = np.array([-10.0, -10.0, -10.0, -30.0, -10.0])
    assert P.detect_pauses(e, peak, floor_db=-55, relative_db=35).tolist() == [
        True, True, False, True, False]


def test_pause_decays_to_neutral_geometrically():
    d = P.decay_factor(30.0, 0.1)
    assert d == np.exp(-1 / 3)
    y = np.full((10, 5), 0.4)
    pause = np.array([0, 0, 0, 1, 1, 1, 1, 1, 1, 1], bool)
    out = P.PauseDecay(d).apply(y, pause)
    assert np.array_equal(out[:3], y[:3])
    assert np.allclose(out[3:, 0], 0.4 * d ** np.arange(1, 8))
    # after a long pause the face is neutral
    out = P.PauseDecay(d).apply(np.full((200, 5), 0.4), np.r_[False, np.ones(199, bool)])
    assert np.all(np.abs(out[-1]) < 1e-12)


def test_pause_decay_chunked_equals_one_shot():
    rng = np.random.default_rng(0)
    y = rng.uniform(-0.5, 0.5, (300, 5))
    pause = rng.random(300) < 0.4
    whole = P.PauseDecay(0.7).apply(y, pause)
    dec, parts, i = P.PauseDecay(0.7), [], 0
    while i < 300:
        k = int(rng.integers(1, 40))
        parts.append(dec.apply(y[i:i + k], pause[i:i + k]))
        i += k
    assert np.array_equal(np.concatenate(parts), whole)


def test_pause_at_start_stays_neutral():
    out = P.PauseDecay(0.5).apply(np.full((4, 5), 0.3), np.ones(4, bool))
    assert np.all(out == 0)


def test_lowpass_impulse_and_constant():
    p = np.zeros((5, 1))
    p[2] = 1
    assert P.lowpass(p, [0.0], [0.0])[:, 0].tolist() == [0, 0.25, 0.5, 0.25, 0]
    c = np.full((4, 2), 3.0)
    assert np.array_equal(P.lowpass(c, c[0], c[-1]), c)


def test_conversion_to_fapu_uses_typical_range():
    jaw = spec.fap("open_jaw")
    y = np.array([[0.25, 0.1, -0.1, 0.05, 0.6], [-0.3, 0.0, 0.0, 0.0, 0.0]])
    n = P.halved_to_normalised(y)
    assert n[0, 4] == 1.0                                   # 1.2 limited to the typical range
    assert n[1, 0] == jaw.typical_min / jaw.typical_max     # open_jaw is not negative
    f = P.normalised_to_fapu(n)
    assert f.dtype == np.int32
    assert f[0, 0] == round(0.5 * jaw.typical_max)


def test_bilabial_closure_scales_only_open_jaw():
    y = np.full((4, 5), 0.4)
    p_pp = np.array([0.0, 0.25, 0.5, 1.0])
    out = P.bilabial_closure(y, p_pp, 2.0)
    assert np.allclose(out[:, 0], [0.4, 0.2, 0.0, 0.0])
    assert np.array_equal(out[:, 1:], y[:, 1:])
    assert np.array_equal(P.bilabial_closure(y, p_pp, 0.0), y)
