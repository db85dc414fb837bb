#!/usr/bin/env python
"""Speed of the video estimator: marker detection + estimation per frame (decoding excluded).

    python tools/bench_video.py [--frames 60] [--repeat 3]

A CIF marker video is rendered (tools/make_marker_video.py, slow head motion) and decoded once;
then each variant tracks all frames and the best of ``--repeat`` runs is kept. The process is
pinned to one core with numba/BLAS single-threaded. Variants, side by side in one run:

    baseline    eq. (1) and connected components on the whole frame (scipy.ndimage) each frame,
                nearest region per marker, same estimator
    fapkit      windowed search (numba, one window per marker), same estimator (the default)
    exact       windowed search, motion compensation with head.deform every iteration
    detect only / estimate only: the two halves of the default, timed apart

Target: the default at >= 200 frames/s.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from fapkit.video import io as vio  # noqa: E402
from fapkit.video import markers as mk  # noqa: E402
from fapkit.video.estimate import MarkerModel  # noqa: E402
from fapkit.video.tracking import Tracker  # noqa: E402

import make_marker_video as mmv  # noqa: E402


class WholeFrameTracker(Tracker):
    """The baseline: every later frame searched whole, then the region nearest each prediction."""

    def _track(self, image, centres, max_iterations=None):
        blobs = mk.find_blobs(image, self.t1, self.t2, self.min_pixels)
        m = len(centres)
        uv = np.full((m, 2), np.nan)
        if len(blobs):
            d = np.linalg.norm(centres[:, None] - blobs.centers[None], axis=2)
            j = d.argmin(axis=1)
            ok = d[np.arange(m), j] <= self.window
            uv[ok] = blobs.centers[j[ok]]
        status = np.where(np.isfinite(uv).all(1), mk.FOUND, mk.LOST).astype(np.int8)
        det = mk.Detections(uv, np.zeros(m, np.int64), status)
        start = self._start_state() if max_iterations is None else self.state
        fe = self.estimator.solve(det.uv, det.valid, start, max_iterations, anchor=self.state)
        self._prev_state = self.state
        self.state = fe.state
        self._history = [np.where(det.valid[:, None], det.uv - fe.projected, np.nan)]
        from fapkit.video.tracking import FrameResult
        return FrameResult(det, fe, centres)


def time_tracker(make, frames, repeat):
    best = np.inf
    for _ in range(repeat):
        tr = make()
        tr.step(frames[0])                      # identification, not timed
        t0 = time.perf_counter()
        for f in frames[1:]:
            tr.step(f)
        best = min(best, time.perf_counter() - t0)
    return (len(frames) - 1) / best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass
    from fapkit.face import generic_head
    head = generic_head()
    layout = mk.generic_layout(head)
    model = MarkerModel.from_head(head, layout)
    with tempfile.TemporaryDirectory() as tmp:
        paths = mmv.make_video(Path(tmp) / "bench.mp4", None, a.frames, 30.0, head_motion="slow",
                               head=head, layout=layout)
        camera = vio.read_camera(paths["camera"])
        frames = list(vio.open_frames(paths["video"])[0])
    # warm the numba cache and scipy imports
    time_tracker(lambda: Tracker(model, camera), frames[:3], 1)

    rows = []
    rows.append(("baseline: whole-frame detection", time_tracker(lambda: WholeFrameTracker(model, camera), frames, a.repeat)))
    rows.append(("fapkit: windowed detection (default)", time_tracker(lambda: Tracker(model, camera), frames, a.repeat)))
    rows.append(("fapkit --exact", time_tracker(lambda: Tracker(model, camera, estimator_options={"exact": True}),
                                               frames, a.repeat)))
    # the two halves of the default
    tr = Tracker(model, camera)
    results = [tr.step(f) for f in frames]
    centres = [r.predicted for r in results]
    best_d = best_e = np.inf
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        dets = [mk.detect_in_windows(f, c, tr.window, tr.t1, tr.t2) for f, c in zip(frames[1:], centres[1:])]
        best_d = min(best_d, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for i, d in enumerate(dets):
            tr.estimator.solve(d.uv, d.valid, results[i].estimate.state)
        best_e = min(best_e, time.perf_counter() - t0)
    n = len(frames) - 1
    rows.append(("  detection only (22 windows)", n / best_d))
    rows.append(("  estimation only", n / best_e))
    base = rows[0][1]
    print(f"CIF {frames[0].shape[1]}x{frames[0].shape[0]}, {len(layout)} markers, {n} frames, best of {a.repeat}, "
          "one core")
    print(f"{'variant':<40}{'frames/s':>10}{'ms/frame':>10}{'vs baseline':>13}")
    for name, fps in rows:
        print(f"{name:<40}{fps:>10.0f}{1000 / fps:>10.2f}{fps / base:>12.1f}x")
    print(f"target: default >= 200 frames/s -> {'met' if rows[1][1] >= 200 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
