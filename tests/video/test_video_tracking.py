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


# ---------------------------------------------------- frames that cannot be measured (issue 12)

def test_frames_with_too_few_markers_are_held_flagged_and_counted(tmp_path, model, camera):
    import warnings
    states = _states(16)
    drop = {i: list(range(model.n_markers)) for i in (6, 7, 8)}   # frames 6..8: no marker
    frames, _ = _frames(model, camera, states, drop=drop)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq, diag = estimate_video(frames, camera, model=model)
    found = [str(w.message) for w in caught if issubclass(w.category, mk.MarkerWarning)]
    assert found == [f"<frames>: 3 of 16 frames show fewer than 6 of the {model.n_markers} "
                     "markers; their pose and FAPs are held from the frame before and marked held "
                     "in the side file"]
    assert diag.held.tolist() == [i in drop for i in range(16)]
    assert (seq.values[6:9] == seq.values[5]).all()               # held, not estimated
    assert (diag.iterations[6:9] == 0).all() and diag.summary()["held_frames"] == 3
    truth = np.array([s.a for s in states])
    assert np.abs(seq.values[10:, [2, 5, 6, 11, 12]] - truth[10:]).max() < 4.0   # found again
    diag.write_csv(tmp_path / "s.csv")
    rows = (tmp_path / "s.csv").read_text().splitlines()
    assert rows[0].endswith(",held") and rows[7].endswith(",1") and rows[5].endswith(",0")


def test_a_random_noise_video_is_refused_with_one_line(model, camera):
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (288, 352, 3), dtype=np.uint8) for _ in range(8)]
    # (the generic head's 22 markers: noise matches 11 of them in the first frame, 0 to 3 later)
    with pytest.raises(FapkitError, match=r"^<frames>: 7 of 8 frames show fewer than 6 of the 22 "
                                          r"markers and cannot be measured; is this a video") as e:
        estimate_video(frames)
    assert "\n" not in str(e.value)


def test_video2fap_progress_bar_only_on_a_terminal(tmp_path, model, camera, capsys, monkeypatch):
    from fapkit.cli.main import main
    from fapkit.render.writers import write_png
    frames, _ = _frames(model, camera, _states(3))
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(frames):
        write_png(f, folder / f"frame_{i:06d}.png")
    import fapkit.video.tracking as tracking
    seen = {}
    real = tracking.estimate_video

    def spy(*a, **kw):
        seen["progress"] = kw.get("progress")
        raise FapkitError("stop here")
    monkeypatch.setattr(tracking, "estimate_video", spy)
    assert main(["video2fap", str(folder), "-o", str(tmp_path / "o.fap")]) == 2
    assert seen["progress"] is False                       # stderr is not a terminal here
    assert real is not spy
