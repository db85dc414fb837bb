"""Marker tracking through a video and the whole video -> FAP pipeline.

First frame: every marker region of the frame is found (eq. 1, regions >= 5 px), and which region
is which marker is decided from the projected neutral layout: a 2D similarity is fitted between
the projected layout and the regions by alternating optimal assignment (Hungarian) and a
least-squares fit, then the 3D pose is estimated and the assignment redone from the re-projection.
Later frames: each marker is searched in a small window around its previous position (paper 3.1),
or where the model puts it when it was not found there; markers whose window holds no region are LOST, two markers on one
region are MERGED, a marker far from its re-projection after the estimate is an OUTLIER; the
estimate goes on with the others and a lost marker is searched again where the model puts it.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..errors import FapkitError
from ..stream import FapSequence
from . import markers as mk
from .estimate import DEFAULT_FAPS, Estimator, FrameEstimate, HeadState, MarkerModel, orthonormalize


@dataclass
class FrameResult:
    """One tracked frame: detections, the estimate and where the search windows were.

    Attributes
    ----------
    detections : markers.Detections
    estimate : FrameEstimate
    predicted : ndarray, float64 (m, 2), pixels: window centres
    """

    detections: mk.Detections
    estimate: FrameEstimate
    predicted: np.ndarray


@dataclass
class VideoDiagnostics:
    """Per-frame diagnostics of a tracked video.

    Attributes
    ----------
    marker_names : list of str, (m,)
    translation : ndarray, float64 (n, 3), mm: head translation (head coordinates; not a FAP)
    iterations : ndarray, int64 (n,): linear solves per frame (paper: 2.1 on average)
    converged : ndarray, bool (n,)
    residual_rms, residual_max : ndarray, float64 (n,), pixels
    status : ndarray, int8 (n, m): markers.FOUND / LOST / MERGED / OUTLIER
    detected : ndarray, float64 (n, m, 2), pixels (NaN where not found)
    projected : ndarray, float64 (n, m, 2), pixels: re-projected markers at the estimate
    thresholds : (float, float): T1, T2 of eq. (1) used
    camera : Camera used (with the reference pose)
    fps : float
    """

    marker_names: list
    translation: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    residual_rms: np.ndarray
    residual_max: np.ndarray
    status: np.ndarray
    detected: np.ndarray
    projected: np.ndarray
    thresholds: tuple
    camera: object = None
    fps: float = 25.0
    faps: tuple = field(default_factory=tuple)

    @property
    def mean_iterations(self) -> float:
        return float(self.iterations.mean()) if len(self.iterations) else float("nan")

    def lost_markers(self, i) -> list:
        """Names of the markers not used in frame ``i`` with why: ``["chin_l:lost", ...]``."""
        return [f"{self.marker_names[j]}:{mk.STATUS_NAMES[int(s)]}"
                for j, s in enumerate(self.status[i]) if s != mk.FOUND]

    def summary(self) -> dict:
        bad = self.status != mk.FOUND
        return {"frames": int(len(self.iterations)), "mean_iterations": self.mean_iterations,
                "max_iterations": int(self.iterations.max()) if len(self.iterations) else 0,
                "not_converged": int((~self.converged).sum()),
                "mean_residual_px": float(np.nanmean(self.residual_rms)) if len(self.iterations) else float("nan"),
                "frames_with_lost_markers": int(bad.any(axis=1).sum()),
                "marker_losses": int(bad.sum()), "thresholds": list(self.thresholds)}

    def write_csv(self, path) -> None:
        """Per-frame side file: frame, translation (mm), iterations, residuals, lost markers."""
        from .._files import atomic_output
        with atomic_output(path, "w") as f:
            f.write("frame,tx_mm,ty_mm,tz_mm,iterations,converged,residual_rms_px,residual_max_px,"
                    "markers_used,not_used\n")
            for i in range(len(self.iterations)):
                t = self.translation[i]
                f.write(f"{i},{t[0]:.4f},{t[1]:.4f},{t[2]:.4f},{int(self.iterations[i])},"
                        f"{int(self.converged[i])},{self.residual_rms[i]:.4f},{self.residual_max[i]:.4f},"
                        f"{int((self.status[i] == mk.FOUND).sum())},{';'.join(self.lost_markers(i))}\n")


def read_translation_csv(path) -> np.ndarray:
    """The translation columns of a side file written by ``VideoDiagnostics.write_csv`` (or by
    ``tools/make_marker_video.py``), float64 (n, 3), mm."""
    rows = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    return np.stack([rows["tx_mm"], rows["ty_mm"], rows["tz_mm"]], axis=-1).astype(np.float64).reshape(-1, 3)


def _fit_similarity(src, dst):
    """Least-squares 2D similarity dst ~ s R src + t (Umeyama): returns (s, R (2,2), t (2,))."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    C = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    D = np.diag([1.0, d])
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    s = float((S * np.diag(D)).sum() / var) if var > 0 else 1.0
    return s, R, md - s * R @ ms


def _assign(pred, blobs, gate):
    """Optimal one-to-one assignment of predictions (m, 2) to blobs (n, 2) within ``gate`` pixels:
    int64 (m,) blob index or -1."""
    from scipy.optimize import linear_sum_assignment
    out = np.full(len(pred), -1, np.int64)
    ok = np.isfinite(pred).all(axis=1)
    if len(blobs) == 0 or not ok.any():
        return out
    d = np.linalg.norm(pred[ok, None, :] - blobs[None, :, :], axis=2)
    r, c = linear_sum_assignment(np.minimum(d, 1e6))
    keep = d[r, c] <= gate
    out[np.flatnonzero(ok)[r[keep]]] = c[keep]
    return out


class Tracker:
    """Tracks the markers of one video and estimates the head state in each frame.

    Parameters
    ----------
    model : MarkerModel
    camera : Camera
        Intrinsics, and the model-to-camera pose of the head at rest when known. When the pose
        puts the head behind the camera (the default R = I, t = 0 of an intrinsics-only camera),
        the reference is the head facing the camera on the optical axis at the distance found in
        the first frame.
    t1, t2 : float, optional
        Eq. (1) thresholds; chosen from the first frame when not given.
    window : int
        Half size of the search window, pixels.
    min_pixels : int
        Smallest marker region kept (paper: 5).
    outlier_px : float
        A marker further than this from its re-projection (and than 4 times the frame's median
        residual) is dropped and the frame estimated again.
    estimator_options : dict
        Passed to ``Estimator`` (tolerance, max_iterations, translation_range, hold_px, ...).
    predict : bool
        Start each frame's iteration from the state extrapolated at constant velocity from the
        two frames before (pose and FAPs) instead of from the previous frame's (the paper's
        start). The answer is the same; under fast head motion the linearisation then starts
        closer to it, which saves about one iteration a frame. The FAPs stay held at the
        previous frame's values (``Estimator`` ``hold_px``), so a FAP whose markers are lost is
        not extrapolated.
    """

    def __init__(self, model: MarkerModel, camera, t1=None, t2=None, window=mk.DEFAULT_WINDOW,
                 min_pixels=mk.MIN_REGION_PIXELS, outlier_px=3.0, estimator_options=None, predict=True):
        self.model = model
        self.camera = camera
        self.t1, self.t2 = t1, t2
        self.window = int(window)
        self.min_pixels = int(min_pixels)
        self.outlier_px = float(outlier_px)
        self.estimator_options = dict(estimator_options or {})
        self.predict = bool(predict)
        self.estimator = None
        self.state = None
        self._prev_state = None  # the frame before the previous one, for the prediction
        self._history = []       # [detected - re-projected (m, 2)] of the last frame, NaN = not used

    # ------------------------------------------------------------------ first frame
    def _has_pose(self) -> bool:
        pc = self.camera.to_camera(self.model.neutral)
        return bool((pc[:, 2] < 0).all())

    def start(self, image) -> FrameResult:
        """Identify the markers in the first frame and estimate its state."""
        import copy
        image = np.asarray(image)
        if self.t1 is None or self.t2 is None:
            a1, a2 = mk.auto_thresholds(image, self.model.n_markers, self.min_pixels)
            self.t1 = a1 if self.t1 is None else self.t1
            self.t2 = a2 if self.t2 is None else self.t2
        blobs = mk.find_blobs(image, self.t1, self.t2, self.min_pixels)
        m = self.model.n_markers
        if len(blobs) < 4:
            raise FapkitError(f"first frame: only {len(blobs)} marker regions found (eq. 1 with "
                              f"T1={self.t1:.3f}, T2={self.t2:.1f}); {m} markers expected. "
                              "Check the thresholds (--t1/--t2) and that the markers are green.")
        cam = copy.deepcopy(self.camera)
        known_pose = self._has_pose()
        if not known_pose:
            # Facing the camera; distance from the ratio of layout size (mm) to blob spread (px).
            cam.R = np.eye(3)
            spread_mm = np.sqrt(((self.model.neutral[:, :2] - self.model.neutral[:, :2].mean(0)) ** 2).sum(1).mean())
            spread_px = np.sqrt(((blobs.centers - blobs.centers.mean(0)) ** 2).sum(1).mean())
            dist = 0.5 * (cam.fx + cam.fy) * spread_mm / max(spread_px, 1e-9)
            cam.t = np.array([0.0, 0.0, -dist]) - self.model.centre
        self.camera = cam
        self.estimator = Estimator(self.model, cam, **self.estimator_options)
        if known_pose:
            self.estimator.check_observability()
        pred = cam.project(self.model.neutral)
        spacing = np.median(np.sort(np.linalg.norm(pred[:, None] - pred[None], axis=2), axis=1)[:, 1])
        if known_pose:
            s, R2, t2 = 1.0, np.eye(2), np.zeros(2)
        else:
            s, R2 = 1.0, np.eye(2)
            t2 = blobs.centers.mean(0) - pred.mean(0)
        assign = np.full(m, -1)
        for it in range(8):
            p = s * pred @ R2.T + t2
            gate = (2.0 if it < 2 else 0.6) * s * spacing
            assign = _assign(p, blobs.centers, gate)
            ok = assign >= 0
            if ok.sum() < 3:
                break
            s, R2, t2 = _fit_similarity(pred[ok], blobs.centers[assign[ok]])
        ok = assign >= 0
        if ok.sum() < 4:
            raise FapkitError(f"first frame: could not tell which of the {len(blobs)} regions are the "
                              f"{m} markers (only {int(ok.sum())} matched the projected layout)")
        uv = np.full((m, 2), np.nan)
        uv[ok] = blobs.centers[assign[ok]]
        # 3D: pose and FAPs from the neutral start (many iterations allowed: a first frame may be
        # far from it).
        est = self.estimator
        hold, est.hold = est.hold, 0.0        # the first frame may be far from the neutral start
        state = HeadState.neutral(len(self.model.faps))
        fe = est.solve(uv, ok, state, max_iterations=100)
        state = fe.state
        # re-assign from the 3D re-projection, then detect in windows like any later frame
        assign = _assign(fe.projected, blobs.centers, 0.5 * s * spacing)
        ok = assign >= 0
        uv = np.full((m, 2), np.nan)
        uv[ok] = blobs.centers[assign[ok]]
        fe = est.solve(uv, ok, state, max_iterations=100)
        if not known_pose:
            # Reference: facing the camera at this distance; put the found depth into the camera.
            dz = fe.state.t[2]
            cam.t = cam.t + cam.R @ np.array([0.0, 0.0, dz])
            fe.state.t = fe.state.t - np.array([0.0, 0.0, dz])
            est.check_observability()
        self.state = fe.state
        centres = np.where(ok[:, None], uv, fe.projected)
        res = self._track(image, centres, max_iterations=100)
        self._prev_state = None                # no velocity yet
        est.hold = hold
        return res

    # ------------------------------------------------------------------ later frames
    def _start_state(self) -> HeadState:
        """Where the iteration starts: the previous estimate (paper), or with ``predict`` the
        constant-velocity extrapolation of the last two."""
        cur, prev = self.state, self._prev_state
        if not self.predict or prev is None:
            return cur
        # rotation: the last frame-to-frame rotation applied once more, kept a rotation
        R = orthonormalize(cur.R @ prev.R.T @ cur.R)
        return HeadState(R, 2 * cur.t - prev.t, 2 * cur.a - prev.a)

    def _track(self, image, centres, max_iterations=None) -> FrameResult:
        det = mk.detect_in_windows(image, centres, self.window, self.t1, self.t2, self.min_pixels)
        start = self._start_state() if max_iterations is None else self.state
        fe = self.estimator.solve(det.uv, det.valid, start, max_iterations, anchor=self.state)
        r = fe.residual
        if self.outlier_px > 0 and det.valid.sum() > 6:
            med = np.nanmedian(r)
            bad = det.valid & (r > max(self.outlier_px, 4 * med))
            if bad.any():
                det.status[bad] = mk.OUTLIER
                fe2 = self.estimator.solve(det.uv, det.valid, start, max_iterations, anchor=self.state)
                fe2.iterations += fe.iterations
                fe = fe2
        self._prev_state = self.state
        self.state = fe.state
        offset = np.where(det.valid[:, None], det.uv - fe.projected, np.nan)
        self._history = [offset]
        return FrameResult(det, fe, centres)

    def step(self, image) -> FrameResult:
        """Track one later frame: windowed search around the predicted positions, then estimate.

        A marker found in the previous frame is searched around where it was found (paper 3.1:
        "in a small range around the previously determined positions"), moved on by the motion
        the model predicts for it (``predict``; none without); a marker lost or rejected there is
        searched where the model projects it, which brings it back when it reappears.
        """
        if self.state is None:
            return self.start(image)
        centres, *_ = self.estimator.project(self._start_state())
        if self._history:
            offset = self._history[-1]
            ok = np.isfinite(offset).all(axis=1)
            centres[ok] += offset[ok]
        return self._track(np.asarray(image), centres)


def track_frames(frames, model, camera, **options):
    """Run a Tracker over an iterable of frames; yields FrameResult per frame."""
    tracker = Tracker(model, camera, **options)
    for img in frames:
        yield tracker.step(img)


def estimate_video(path_or_frames, camera=None, *, fps=None, head=None, layout=None,
                   faps=DEFAULT_FAPS, model=None, t1=None, t2=None, window=mk.DEFAULT_WINDOW,
                   min_pixels=mk.MIN_REGION_PIXELS, tolerance=None, linear=False, exact=False,
                   predict=True, progress=False, keep_results=False):
    """Video of a face with green markers -> FAPs (paper section 3).

    Parameters
    ----------
    path_or_frames : str or Path or iterable of ndarray
        A video file (MP4/AVI/... through PyAV), a folder of PNG frames, or frames as uint8
        (H, W, 3|4) RGB arrays.
    camera : Camera, str or Path, optional
        A Camera, ``"fx,fy,cx,cy"``, or a calibration JSON (see ``fapkit.video.io.read_camera``).
        Default: 25 degree vertical field of view, principal point at the centre, pose unknown.
    fps : float, optional
        Frame rate of the output (default: the video's, or 25 for frames).
    head : HeadModel, optional
        Default ``fapkit.face.generic_head()``.
    layout : MarkerLayout or path, optional
        Default: the generic 22-marker layout.
    faps : sequence of FAP names/numbers
        Unknown FAPs besides the head pose (default 3, 6, 7, 12, 13).
    model : MarkerModel, optional
        Use this instead of building one from ``head`` and ``layout``.
    t1, t2 : float, optional
        Eq. (1) thresholds (default: chosen from the first frame).
    window : int
        Half size of the search window, pixels.
    tolerance : float, optional
        Fraction of each parameter's range the iteration stops at (default 0.001).
    linear : bool
        Use the head's eq. 5 basis at the neutral face instead of sampled deformations.
    exact : bool
        Motion compensation with ``head.deform`` itself (see ``Estimator``); slower.
    predict : bool
        Start each frame from the constant-velocity prediction (see ``Tracker``); False starts
        from the previous frame's estimate as the paper does.
    progress : bool
        Show a progress bar (tqdm).
    keep_results : bool
        Also return the per-frame ``FrameResult`` list in ``diagnostics.results``.

    Returns
    -------
    seq : FapSequence
        The estimated FAPs and the head pitch/yaw/roll (48-50, AU), every frame.
    diagnostics : VideoDiagnostics
        Translation (mm), iterations, residuals, marker status per frame.
    """
    from . import io as vio
    frames, meta = vio.open_frames(path_or_frames)
    if fps is None:
        fps = meta.get("fps") or 25.0
    if model is None:
        if head is None:
            from ..face import generic_head
            head = generic_head()
        if layout is None:
            layout = mk.generic_layout(head)
        elif not isinstance(layout, mk.MarkerLayout):
            layout = mk.read_layout(layout, head)
        model = MarkerModel.from_head(head, layout, faps, linear=linear)
    frames = iter(frames)
    try:
        first = next(frames)
    except StopIteration:
        raise FapkitError(f"{meta.get('source', 'video')}: no frames") from None
    h, w = np.asarray(first).shape[:2]
    camera = vio.resolve_camera(camera, w, h)
    options = {}
    if tolerance is not None:
        options["tolerance"] = tolerance
    if exact:
        options["exact"] = True
    tracker = Tracker(model, camera, t1, t2, window, min_pixels, estimator_options=options, predict=predict)
    results = []
    it = _chain(first, frames)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, total=meta.get("frames"), unit="frame", desc="video2fap")
    for img in it:
        results.append(tracker.step(img))
    return _collect(results, tracker, fps, keep_results)


def _chain(first, rest):
    yield first
    yield from rest


def _collect(results, tracker, fps, keep_results=False):
    est = tracker.estimator
    model = tracker.model
    n, m = len(results), model.n_markers
    values = np.zeros((n, spec.NUM_FAPS))
    mask = np.zeros((n, spec.NUM_FAPS), bool)
    for i, r in enumerate(results):
        for f, v in est.state_to_faps(r.estimate.state).items():
            values[i, f - 1] = v
            mask[i, f - 1] = True
    seq = FapSequence.from_arrays(np.rint(values), fps, mask=mask, name="fapkit video2fap")
    res = np.stack([r.estimate.residual for r in results]) if n else np.zeros((0, m))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: nothing used
        rms = np.sqrt(np.nanmean(res ** 2, axis=1)) if n else np.zeros(0)
        mx = np.nanmax(res, axis=1) if n else np.zeros(0)
    diag = VideoDiagnostics(
        list(model.names),
        np.stack([r.estimate.state.t for r in results]) if n else np.zeros((0, 3)),
        np.array([r.estimate.iterations for r in results], np.int64),
        np.array([r.estimate.converged for r in results], bool),
        rms, mx,
        np.stack([r.detections.status for r in results]) if n else np.zeros((0, m), np.int8),
        np.stack([r.detections.uv for r in results]) if n else np.zeros((0, m, 2)),
        np.stack([r.estimate.projected for r in results]) if n else np.zeros((0, m, 2)),
        (float(tracker.t1 or 0), float(tracker.t2 or 0)), tracker.camera, float(fps), model.faps)
    if keep_results:
        diag.results = results
    return seq, diag
