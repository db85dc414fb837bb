"""The linear iterative estimator (eq. 5-7) on a synthetic linear marker model with known T."""
import numpy as np
import pytest

from video_synth import grid_model
from fapkit import spec
from fapkit.errors import FapkitError
from fapkit.video.estimate import (Estimator, HeadState, MarkerModel, _rodrigues, angles_from_rotation,
                                   fap_range, parse_faps, rotation_from_angles)


def _state(scale=1.0):
    return HeadState(_rodrigues(scale * np.array([0.06, -0.12, 0.04])), scale * np.array([6.0, -4.0, 12.0]),
                     scale * np.array([420.0, -150.0, 90.0, 120.0, -60.0]))


def test_recovers_pose_and_faps_from_exact_projections(model, camera):
    est = Estimator(model, camera, hold_px=0, neutral_px=0)
    true = _state()
    uv, *_ = est.project(true)
    fe = est.solve(uv, np.ones(22, bool), HeadState.neutral(5))
    assert fe.converged and fe.iterations <= 6
    assert np.allclose(fe.state.a, true.a, atol=1e-2)
    assert np.allclose(fe.state.t, true.t, atol=1e-3)
    assert np.allclose(fe.state.R, true.R, atol=1e-6)
    assert fe.rms < 1e-4


def test_iterations_counted_small_motion_converges_in_two(model, camera):
    # from the previous frame's state a small change: one solve, one that confirms (< 0.1 %)
    est = Estimator(model, camera)
    prev = _state(1.0)
    cur = HeadState(_rodrigues(np.array([0.005, 0.004, 0.0])) @ prev.R, prev.t + 0.5, prev.a + 10.0)
    uv, *_ = est.project(cur)
    fe = est.solve(uv, np.ones(22, bool), prev)
    assert fe.iterations == 2 and fe.converged
    # one iteration allowed: counted, not converged, but already close (eq. 7 is first order)
    fe1 = est.solve(uv, np.ones(22, bool), prev, max_iterations=1)
    assert fe1.iterations == 1 and not fe1.converged
    assert np.abs(fe1.state.a - cur.a).max() < 1.0


def test_lost_markers_still_estimate(model, camera):
    est = Estimator(model, camera, hold_px=0, neutral_px=0)
    true = _state()
    uv, *_ = est.project(true)
    used = np.ones(22, bool)
    used[[0, 5, 11, 17, 21]] = False
    uv[~used] = np.nan
    fe = est.solve(uv, used, HeadState.neutral(5))
    assert fe.converged and np.allclose(fe.state.a, true.a, atol=1e-2)
    assert np.isnan(fe.residual[~used]).all()


def test_too_few_markers_gives_up_cleanly(model, camera):
    est = Estimator(model, camera)
    used = np.zeros(22, bool)
    used[:2] = True
    fe = est.solve(est.project(_state())[0], used, HeadState.neutral(5))
    assert fe.iterations == 0 and not fe.converged


def test_noise_least_squares(model, camera):
    est = Estimator(model, camera)
    true = _state()
    uv, *_ = est.project(true)
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(20):
        fe = est.solve(uv + rng.normal(0, 0.2, uv.shape), np.ones(22, bool), true)
        errs.append(fe.state.a - true.a)
        assert 0.05 < fe.rms < 0.4
    assert np.abs(np.mean(errs, axis=0)).max() < 3.0     # unbiased within 3 FAPU


def test_tolerance_is_a_fraction_of_the_range(model, camera):
    est = Estimator(model, camera, tolerance=1e-3)
    jaw = spec.fap("open_jaw")
    assert est.ranges[6] == jaw.typical_max - jaw.typical_min == fap_range(3)
    assert est.ranges[0] == pytest.approx(fap_range(48) * spec.AU_RADIANS)


def test_rotation_angles_round_trip():
    for order in ("YXZ", "XYZ", "ZYX"):
        R = rotation_from_angles(0.1, -0.2, 0.3, order)
        assert np.allclose(angles_from_rotation(R, order), [0.1, -0.2, 0.3])
    # directions of spec/faps.csv: pitch down, yaw left, roll right (x left, y up, z forward)
    assert rotation_from_angles(0.1, 0, 0) @ [0, 0, 1] @ [0, 1, 0] < 0
    assert rotation_from_angles(0, 0.1, 0) @ [0, 0, 1] @ [1, 0, 0] > 0
    assert rotation_from_angles(0, 0, 0.1) @ [0, 1, 0] @ [1, 0, 0] < 0


def test_parse_faps():
    assert parse_faps("3,stretch_l_cornerlip, 7") == (3, 6, 7)
    with pytest.raises(FapkitError, match="head rotation, which is always estimated"):
        parse_faps("3,49")
    with pytest.raises(FapkitError, match="high-level"):
        parse_faps([1])


def test_sampled_model_follows_a_curved_path(camera):
    # a marker that moves on a circle as its FAP grows (like a chin on a rotating jaw): the
    # sampled model is exact at the samples, linear between them, and the estimator finds the FAP
    g = np.linspace(-200, 1200, 15)
    ang = g * 1e-4                                  # radians per FAPU
    base = grid_model().neutral
    disp = np.zeros((1, len(g), 22, 3))
    for i, a in enumerate(ang):
        disp[0, i, :11, 1] = -80 * np.sin(a)
        disp[0, i, :11, 2] = -80 * (1 - np.cos(a))
    model = MarkerModel([f"m{i}" for i in range(22)], base, np.zeros(3), (3,), g[None], disp)
    x, T = model.local(np.array([500.0]))
    assert np.allclose(x[0] - base[0], [0, -80 * np.sin(0.05), -80 * (1 - np.cos(0.05))], atol=0.01)
    est = Estimator(model, camera, hold_px=0, neutral_px=0)
    true = HeadState(np.eye(3), np.zeros(3), np.array([650.0]))
    uv, *_ = est.project(true)
    fe = est.solve(uv, np.ones(22, bool), HeadState.neutral(1))
    assert abs(fe.state.a[0] - 650.0) < 0.5


def test_hold_keeps_an_unobserved_fap_and_barely_biases_observed_ones(model, camera):
    # FAP 6 (column 1) moves only markers 0..3; lose them and it stays where it was
    T = model.disp[:, -1] / model.grid[:, -1][:, None, None]        # (k, m, 3)
    T[1, 4:] = 0.0
    m2 = MarkerModel.linear(model.neutral, np.transpose(T, (1, 2, 0)), model.faps)
    est = Estimator(m2, camera, neutral_px=0)                        # hold_px=1
    prev = _state()
    cur = HeadState(prev.R, prev.t, prev.a + np.array([20.0, 30.0, -10.0, 15.0, 5.0]))
    uv, *_ = est.project(cur)
    used = np.ones(22, bool)
    used[:4] = False
    fe = est.solve(uv, used, prev)
    assert abs(fe.state.a[1] - prev.a[1]) < 1e-6                      # held
    others = [0, 2, 3, 4]
    assert np.abs(fe.state.a[others] - cur.a[others]).max() < 0.5     # FAPU
    free = Estimator(m2, camera, hold_px=0, neutral_px=0).solve(uv, used, prev)
    assert not np.isfinite(free.state.a[1]) or abs(free.state.a[1] - prev.a[1]) < 1e3  # no crash
