"""Tracking synthetic marker frames: identification, windowed search, lost and merged markers."""
import numpy as np
import pytest

from video_synth import draw_discs
from fapkit.errors import FapkitError
from fapkit.face.camera import Camera
from fapkit.video import markers as mk
from fapkit.video.estimate import Estimator, HeadState, _rodrigues
from fapkit.video.tracking import Tracker, estimate_video


def _states(n=24):
    out = []
    for i in range(n):
        out.append(HeadState(_rodrigues(np.array([0.04, 0.08, -0.03]) * np.sin(i / 5)),
                             np.array([4.0, -3.0, 8.0]) * np.sin(i / 7),
                             np.array([500.0, -120.0, 60.0, 90.0, -50.0]) * np.sin(i / 4) ** 2))
    return out


def _frames(model, camera, states, drop=None, noise=0.0):
    est = Estimator(model, camera)
    frames, uvs = [], []
    for i, s in enumerate(states):
        uv, *_ = est.project(s)
        uvs.append(uv)
        shown = uv.copy()
        if drop and i in drop:
            shown[drop[i]] = np.nan
        frames.append(draw_discs(shown, noise=noise, seed=i))
    return frames, np.array(uvs)


@pytest.mark.parametrize("known_pose", [True, False])
def test_tracks_and_estimates_through_motion(model, camera, known_pose):
    states = _states()
    frames, uvs = _frames(model, camera, states)
    cam = camera if known_pose else Camera(352, 288, camera.fx, camera.fy, camera.cx, camera.cy)
    seq, diag = estimate_video(frames, cam, model=model, fps=30)
    assert len(seq) == len(states) and seq.fps == 30
    assert (diag.status == mk.FOUND).all()
    assert np.nanmax(np.abs(diag.detected - uvs)) < 0.05         # detection, sub-pixel
    a = seq.values[:, [2, 5, 6, 11, 12]]
    truth = np.array([s.a for s in states])
    assert np.sqrt(((a - truth) ** 2).mean()) < 2.0              # FAPU
    if known_pose:
        t = np.array([s.t for s in states])
        assert np.abs(diag.translation - t).max() < 0.5           # mm
    else:
        # reference: facing the camera at the first frame's distance; x/y as the truth
        t = np.array([s.t for s in states])
        assert np.abs(diag.translation[:, :2] - t[:, :2]).max() < 0.5
    assert diag.iterations[1:].max() <= 3 and diag.mean_iterations <= 2.2
    assert seq.mask[:, [2, 5, 6, 11, 12, 47, 48, 49]].all() and seq.mask.sum(axis=1).max() == 8


def test_lost_marker_is_reported_and_estimate_goes_on(model, camera):
    states = _states(16)
    drop = {i: [3, 12] for i in range(5, 10)}                   # occluded in frames 5..9
    frames, _ = _frames(model, camera, states, drop=drop)
    seq, diag = estimate_video(frames, camera, model=model)
    assert (diag.status[5:10, [3, 12]] == mk.LOST).all()
    assert (diag.status[10:, [3, 12]] == mk.FOUND).all()          # found again where the model puts it
    assert diag.lost_markers(6) == [f"{model.names[3]}:lost", f"{model.names[12]}:lost"]
    truth = np.array([s.a for s in states])
    assert np.abs(seq.values[:, [2, 5, 6, 11, 12]] - truth).max() < 4.0
    s = diag.summary()
    assert s["frames_with_lost_markers"] == 5 and s["marker_losses"] == 10


def test_first_frame_identification_ignores_extra_green_blobs(model, camera):
    states = _states(3)
    frames, uvs = _frames(model, camera, states)
    f0 = frames[0]
    f0[5:10, 5:10] = (30, 220, 40)                              # a green patch in the corner
    seq, diag = estimate_video(frames, camera, model=model)
    assert np.nanmax(np.abs(diag.detected[0] - uvs[0])) < 0.05


def test_no_markers_is_a_clear_error(model, camera):
    frames = [np.full((288, 352, 3), (200, 150, 120), np.uint8)]
    with pytest.raises(FapkitError, match="first frame: only 0 marker regions found"):
        with pytest.warns(mk.MarkerWarning):
            estimate_video(frames, camera, model=model)


def test_side_file(tmp_path, model, camera):
    from fapkit.video.tracking import read_translation_csv
    frames, _ = _frames(model, camera, _states(4))
    _, diag = estimate_video(frames, camera, model=model)
    diag.write_csv(tmp_path / "s.csv")
    text = (tmp_path / "s.csv").read_text().splitlines()
    assert text[0].startswith("frame,tx_mm,ty_mm,tz_mm,iterations") and len(text) == 5
    assert np.allclose(read_translation_csv(tmp_path / "s.csv"), diag.translation, atol=1e-4)


def test_prediction_saves_iterations_under_fast_motion_same_answer(model, camera):
    # a steady fast turn: 0.03 rad and 2 mm a frame
    states = [HeadState(_rodrigues(np.array([0.0, 0.03 * i, 0.0])), np.array([2.0 * i, 0.0, 0.0]),
                        np.array([300.0, 0.0, 0.0, 0.0, 0.0])) for i in range(12)]
    frames, _ = _frames(model, camera, states)
    runs = {}
    for predict in (False, True):
        tr = Tracker(model, camera, predict=predict)
        runs[predict] = [tr.step(f) for f in frames]
    it = {p: np.mean([r.estimate.iterations for r in runs[p][3:]]) for p in runs}
    assert it[True] < it[False]
    a = {p: np.array([r.estimate.state.a for r in runs[p]]) for p in runs}
    assert np.abs(a[True] - a[False]).max() < 0.5                # FAPU: the same minimum
    for r in runs[True]:
        R = r.estimate.state.R
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-12         # stays a rotation


def test_orthonormalize():
    from fapkit.video.estimate import orthonormalize
    R = _rodrigues(np.array([0.3, -0.2, 0.1]))
    noisy = R + 1e-6 * np.random.default_rng(0).normal(size=(3, 3))
    Q = orthonormalize(noisy)
    assert np.allclose(Q @ Q.T, np.eye(3), atol=1e-14) and np.abs(Q - R).max() < 1e-5
