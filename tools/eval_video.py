#!/usr/bin/env python
"""Evaluate ``fapkit video2fap`` on generated marker videos with ground truth.

    python tools/eval_video.py [--frames 90] [--keep DIR] [--scenarios clean,noisy,fast,occluded]

For each scenario a video is rendered by ``tools/make_marker_video.py`` (generated speech-like mouth
FAPs, seeded), written as H.264 MP4, decoded again and estimated. Printed per scenario: RMSE and max
error per FAP in FAPU and in % of the range the truth used, head rotation error, translation error,
mean/max iterations, marker losses; then the speed of detection + estimation (frames already
decoded, one core) against the targets:

    open_jaw RMSE <= 2 % of its range, lip corners <= 3 %, mean iterations <= 2.1, >= 200 frames/s.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import fapkit  # noqa: E402
from fapkit import spec  # noqa: E402
from fapkit.video import io as vio  # noqa: E402
from fapkit.video import markers as mk  # noqa: E402
from fapkit.video.estimate import MarkerModel  # noqa: E402
from fapkit.video.tracking import Tracker, _collect  # noqa: E402

import make_marker_video as mmv  # noqa: E402

SCENARIOS = {
    # name: make_video options
    "clean": dict(head_motion="slow"),
    "noisy": dict(head_motion="slow", noise=6.0, blur=0.8, lighting="uneven"),
    "fast": dict(head_motion="fast"),
    # three markers hidden through the middle third: a rigid one, a chin one and one next to a
    # lip corner (the corner markers themselves are the only ones that see FAPs 6/7 and 12/13)
    "occluded": dict(head_motion="slow", hidden="chin_l,upper_lip_r,nose_tip"),
    # the right lip-corner marker hidden: FAPs 7 and 13 lose their main witness (held, degraded)
    "corner_lost": dict(head_motion="slow", hidden="lip_corner_r"),
    # the camera given as fx,fy,cx,cy only: the reference pose is found in the first frame
    "intrinsics": dict(head_motion="slow", intrinsics_only=True),
}
EST_OPTIONS = {}
TRACK_OPTIONS = {}
TARGETS = {"open_jaw": 2.0, "stretch_l_cornerlip": 3.0, "stretch_r_cornerlip": 3.0,
           "raise_l_cornerlip": 3.0, "raise_r_cornerlip": 3.0}


def run_scenario(name, opts, n, workdir, head, layout, model, seed):
    opts = dict(opts)
    intrinsics_only = opts.pop("intrinsics_only", False)
    hidden = None
    if "hidden" in opts:
        idx = [layout.names.index(m) for m in opts.pop("hidden").split(",")]
        hidden = {i: idx for i in range(n // 3, 2 * n // 3)}     # occluded through the middle third
    out = Path(workdir) / f"{name}.mp4"
    paths = mmv.make_video(out, None, n, 30.0, head=head, layout=layout, seed=seed, hidden=hidden, **opts)
    truth = fapkit.read(paths["truth"])
    trans_truth = np.genfromtxt(paths["truth_csv"], delimiter=",", names=True)
    trans_truth = np.stack([trans_truth["tx_mm"], trans_truth["ty_mm"], trans_truth["tz_mm"]], 1)
    camera = vio.read_camera(paths["camera"])
    if intrinsics_only:
        from fapkit.face.camera import Camera
        camera = Camera(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
    frames, meta = vio.open_frames(out)
    frames = list(frames)                      # decoding is not part of the timed estimator
    tracker = Tracker(model, camera, estimator_options=EST_OPTIONS, **TRACK_OPTIONS)
    results = [tracker.step(frames[0])]        # first frame: identification (not timed)
    t0 = time.perf_counter()
    for img in frames[1:]:
        results.append(tracker.step(img))
    dt = time.perf_counter() - t0
    seq, diag = _collect(results, tracker, meta.get("fps") or 30.0)
    return truth, trans_truth, seq, diag, (len(frames) - 1) / dt, hidden


def report(name, truth, trans_truth, seq, diag, fps, hidden, rows):
    tv, ev = truth.held(), seq.values
    print(f"\n== {name}: {len(seq)} frames, mean iterations {diag.mean_iterations:.2f} "
          f"(frames 1..: {diag.iterations[1:].mean():.2f}), max {diag.iterations[1:].max()}, "
          f"residual {np.nanmean(diag.residual_rms):.3f} px, {fps:.0f} frames/s")
    print(f"   {'FAP':<22}{'RMSE':>9}{'max':>9}{'range':>8}{'RMSE %':>8}{'max %':>7}{'target':>8}")
    for f in list(seq_faps(diag)) + [48, 49, 50]:
        fap = spec.fap(f)
        err = ev[:, fap.index] - tv[:, fap.index]
        rng = float(np.ptp(tv[:, fap.index])) or 1.0
        rmse, mx = float(np.sqrt(np.mean(err ** 2))), float(np.abs(err).max())
        tgt = TARGETS.get(fap.name)
        ok = "" if tgt is None else ("ok" if 100 * rmse / rng <= tgt else "MISS")
        unit = fap.unit
        print(f"   {fap.name:<22}{rmse:>9.1f}{mx:>9.1f}{rng:>8.0f}{100 * rmse / rng:>8.2f}{100 * mx / rng:>7.1f}"
              f"{(f'<={tgt:g}% ' + ok) if tgt else '':>8}  {unit}")
        rows.append((name, fap.name, rmse, mx, rng, 100 * rmse / rng))
    rot_err = np.abs(ev[:, 47:50] - tv[:, 47:50]) * spec.AU_RADIANS * 180 / np.pi
    print(f"   head rotation error: RMS {np.sqrt(np.mean(rot_err ** 2)):.3f} deg, max {rot_err.max():.3f} deg")
    te = diag.translation - trans_truth
    note = ""
    if name == "intrinsics":
        te = te - te[0]      # another reference pose: compare the motion from the first frame
        note = " (motion relative to frame 0: the reference pose differs)"
    print(f"   head translation error{note}: RMS {np.sqrt(np.mean(te ** 2)):.3f} mm, max {np.abs(te).max():.3f} mm")
    s = diag.summary()
    lost = (diag.status != mk.FOUND)
    line = f"   markers not used: {s['marker_losses']} marker-frames in {s['frames_with_lost_markers']} frames"
    if hidden:
        idx = next(iter(hidden.values()))
        rows_h = sorted(hidden)
        caught = lost[np.ix_(rows_h, idx)].mean()
        line += f"; occluded on purpose: {len(idx)} markers x {len(rows_h)} frames, {100 * caught:.0f}% reported"
        occ = np.zeros(len(seq), bool)
        occ[rows_h] = True
        cols = [spec.fap(f).index for f in diag.faps]
        e_in = np.sqrt(np.mean((ev[occ][:, cols] - tv[occ][:, cols]) ** 2, axis=0))
        e_out = np.sqrt(np.mean((ev[~occ][:, cols] - tv[~occ][:, cols]) ** 2, axis=0))
        line += ("\n   RMSE (FAPU) while occluded / otherwise: "
                 + ", ".join(f"{spec.fap(f).name} {a:.1f}/{b:.1f}" for f, a, b in zip(diag.faps, e_in, e_out)))
    print(line)
    return diag


def seq_faps(diag):
    return diag.faps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=90)
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--keep", metavar="DIR", help="keep the videos in DIR")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--linear", action="store_true", help="linear eq. 5 model instead of sampled deformations")
    p.add_argument("--exact", action="store_true", help="motion compensation with head.deform (slower)")
    p.add_argument("--no-predict", action="store_true", help="start each frame from the previous estimate (paper)")
    p.add_argument("--translation-range", type=float, help="mm the translation tolerance is 0.1 %% of")
    a = p.parse_args(argv)
    if a.exact:
        EST_OPTIONS["exact"] = True
    if a.no_predict:
        TRACK_OPTIONS["predict"] = False
    if a.translation_range:
        EST_OPTIONS["translation_range"] = a.translation_range
    from fapkit.face import generic_head
    head = generic_head()
    layout = mk.generic_layout(head)
    t0 = time.perf_counter()
    model = MarkerModel.from_head(head, layout, linear=a.linear)
    print(f"marker model: {len(layout)} markers, FAPs {model.faps}, rotation order {model.rotation_order}, "
          f"built in {time.perf_counter() - t0:.2f} s")
    rows, speeds, iters = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        work = a.keep or tmp
        os.makedirs(work, exist_ok=True)
        for name in a.scenarios.split(","):
            truth, tt, seq, diag, fps, hidden = run_scenario(name, SCENARIOS[name], a.frames, work, head, layout,
                                                             model, a.seed)
            report(name, truth, tt, seq, diag, fps, hidden, rows)
            speeds.append(fps)
            iters.append(diag.iterations[1:])
    it = np.concatenate(iters)
    print(f"\nall scenarios: mean iterations {it.mean():.2f} (target <= 2.1), "
          f"speed {min(speeds):.0f}..{max(speeds):.0f} frames/s detection + estimation, one core (target >= 200)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
