"""The paper's linear iterative estimator (section 3.2, eq. 2-7).

Unknowns per frame: a small rotation (3) and a translation (3) of the head, and the FAP values
``a`` of a chosen set (by default the mouth FAPs 3, 6, 7, 12, 13). A marker's 3D position is

    x(a) = x0 + sum_k d_k(a_k)                      (eq. 2-5, in head coordinates, mm)
    p    = R_head (x(a) - c) + c + t                (head motion about feature point 7.1)
    (u, v) = camera(p)                              (eq. 6)

where ``d_k`` is the head model's displacement of the marker under FAP k alone. For translational
FAPs of a linear head ``d_k(a) = T_k a`` with T of eq. 5 (``head.linear_basis``); the model here
samples ``head.deform`` along each FAP and interpolates piecewise linearly, so a jaw that the head
opens by a rotation is followed too, and its local slope is eq. 5's T at the current value. When
one FAP's motion acts on the others' (the generic head's jaw rotates the lip-corner displacements
with it) the others' slopes are also sampled along that FAP (``MarkerModel.primary``/``cross``).

Each iteration linearises the projection at the current estimate (eq. 7, the camera's
``projection_jacobian`` gives the first-order terms), solves the over-determined system over all
usable markers in the least-squares sense and applies the change ("motion compensation"), until
every parameter changes by less than 0.1 % of its range (paper: 2.1 iterations on average).
Beyond the paper: a step that would make the fit worse is halved; two weak priors (``hold_px``
towards the previous frame, ``neutral_px`` towards 0) keep a FAP whose markers are lost, or that
the layout hardly sees, from running off; both are negligible for FAPs the markers see.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..errors import ArgumentError

#: Default unknown FAPs (paper section 3: open jaw, stretch and raise of both lip corners).
DEFAULT_FAPS = ("open_jaw", "stretch_l_cornerlip", "stretch_r_cornerlip", "raise_l_cornerlip",
                "raise_r_cornerlip")
#: Head rotation FAPs (group 7): pitch, yaw, roll in AU.
HEAD_ROTATION_FAPS = ("head_pitch", "head_yaw", "head_roll")
#: Paper 3.2: iterate until the change is below 0.1 % of each parameter's range.
DEFAULT_TOLERANCE = 1e-3
#: Range (mm) that the translation tolerance is a fraction of; the translation is not a FAP,
#: so the tables give no range for it. 100 mm is about half a head.
DEFAULT_TRANSLATION_RANGE_MM = 100.0


def parse_faps(text) -> tuple:
    """FAP numbers from ``"3,6,7"`` / ``"open_jaw,6"`` / a list; rejects FAP 1, 2 and 48-50
    (the head rotation is always estimated, as the rigid motion)."""
    items = text.split(",") if isinstance(text, str) else list(text)
    out = []
    for item in items:
        if isinstance(item, str) and not item.strip():
            continue
        f = spec.fap(item.strip() if isinstance(item, str) else item)
        if f.is_high_level:
            raise ArgumentError(f"FAP {f.number} ({f.name}) is high-level; the estimator takes low-level FAPs")
        if f.name in HEAD_ROTATION_FAPS:
            raise ArgumentError(f"FAP {f.number} ({f.name}) is the head rotation, which is always estimated")
        if f.number not in out:
            out.append(f.number)
    if not out:
        raise ArgumentError("no FAPs to estimate")
    return tuple(out)


def fap_range(number) -> float:
    """The range a FAP's tolerance is a fraction of: its typical range (spec/faps.csv), FAPU/AU.

    Falls back to the I-plane range when the table gives no typical range."""
    f = spec.fap(number)
    if f.typical_min is not None and f.typical_max is not None and f.typical_max > f.typical_min:
        return float(f.typical_max - f.typical_min)
    lo, hi = f.i_range_fapu
    return float(hi - lo)


# ---------------------------------------------------------------------------- head rotation
_AXIS_OF = {"head_pitch": "X", "head_yaw": "Y", "head_roll": "Z"}
#: Default composition R = R_yaw @ R_pitch @ R_roll (intrinsic Y-X-Z); the direction of each
#: angle follows spec/faps.csv: pitch "down" is +x, yaw "left" is +y, roll "right" is +z in the
#: right-handed MPEG-4 axes (x left, y up, z forward).
DEFAULT_ROTATION_ORDER = "YXZ"


def rotation_from_angles(pitch, yaw, roll, order=DEFAULT_ROTATION_ORDER) -> np.ndarray:
    """Head rotation matrix from pitch, yaw, roll in radians, float64 (3, 3).

    ``order`` names the axes left to right in the matrix product (``"YXZ"``: R = Ry Rx Rz).
    """
    from scipy.spatial.transform import Rotation
    ang = {"X": pitch, "Y": yaw, "Z": roll}
    return Rotation.from_euler(order, [ang[a] for a in order]).as_matrix()


def angles_from_rotation(R, order=DEFAULT_ROTATION_ORDER) -> np.ndarray:
    """Inverse of ``rotation_from_angles``: (pitch, yaw, roll) radians, float64 (3,)."""
    import warnings

    from scipy.spatial.transform import Rotation
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: any split is right
        e = Rotation.from_matrix(R).as_euler(order)
    ang = dict(zip(order, e))
    return np.array([ang["X"], ang["Y"], ang["Z"]])


def _rodrigues(w) -> np.ndarray:
    """Rotation matrix of a rotation vector w (3,), radians."""
    th = float(np.sqrt(w @ w))
    if th < 1e-12:
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.eye(3) + K
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def orthonormalize(R) -> np.ndarray:
    """The rotation nearest a 3x3 matrix (SVD), float64 (3, 3): products of many small rotations
    drift off orthonormality, and an extrapolation R1 R0^T R1 multiplies that drift."""
    U, _, Vt = np.linalg.svd(R)
    Q = U @ Vt
    if np.linalg.det(Q) < 0:
        U[:, -1] = -U[:, -1]
        Q = U @ Vt
    return Q


def detect_rotation_order(head) -> str:
    """Which composition of pitch, yaw and roll ``head.deform`` applies (one of the six orders).

    Deforms the head with all three rotations at once and keeps the order whose matrix moves
    most vertices closest to where the deformation put them.
    """
    idx = [spec.fap(n).index for n in HEAD_ROTATION_FAPS]
    ang = np.array([0.3, -0.4, 0.25])  # radians, large enough to tell the orders apart
    values = np.zeros(spec.NUM_FAPS)
    values[idx] = ang / spec.AU_RADIANS
    moved = np.asarray(head.deform(values), np.float64)
    c = np.asarray(head.feature_points["7.1"], np.float64)
    V = np.asarray(head.vertices, np.float64)
    best, best_err = DEFAULT_ROTATION_ORDER, np.inf
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        R = rotation_from_angles(*ang, order=order)
        # the median: a head may blend its rotation into the neck, which no order explains
        err = float(np.median(np.abs((V - c) @ R.T + c - moved).max(axis=1)))
        if err < best_err:
            best, best_err = order, err
    return best


# ---------------------------------------------------------------------------- marker model
@dataclass
class MarkerModel:
    """How the markers move with the FAPs (eq. 2-5), in head coordinates.

    Attributes
    ----------
    names : list of str, (m,)
    neutral : ndarray, float64 (m, 3), mm: marker positions on the neutral face
    centre : ndarray, float64 (3,), mm: centre of head rotation (feature point 7.1)
    faps : tuple of int, (k,): FAP numbers of the unknowns
    grid : ndarray, float64 (k, s), FAPU: sampled values of each FAP (increasing, includes 0)
    disp : ndarray, float64 (k, s, m, 3), mm: marker displacement at each sample
    rotation_order : str
        Composition of head pitch/yaw/roll (see ``rotation_from_angles``).
    primary : int or None
        Index (into ``faps``) of a FAP whose motion acts on the others' (e.g. a jaw that rotates
        the lip corners' displacement with it), or None when the FAPs add up.
    cross : ndarray, float64 (s, k, m, 3), mm per FAPU, optional
        With ``primary``: the slope of every FAP measured at each sample of the primary FAP's
        grid, minus its slope at the neutral face. Eq. 5's T of FAP j then is
        ``slope_j(a_j) + cross(a_primary)[j]``, exact for FAPs that are linear in their own value
        and moved by the primary FAP afterwards.
    """

    names: list
    neutral: np.ndarray
    centre: np.ndarray
    faps: tuple
    grid: np.ndarray
    disp: np.ndarray
    rotation_order: str = DEFAULT_ROTATION_ORDER
    primary: int | None = None
    cross: np.ndarray | None = None
    _slopes: np.ndarray = field(init=False, repr=False, default=None)

    def __post_init__(self):
        self.neutral = np.asarray(self.neutral, np.float64)
        self.centre = np.asarray(self.centre, np.float64)
        self.grid = np.asarray(self.grid, np.float64)
        self.disp = np.asarray(self.disp, np.float64)
        self.faps = tuple(int(f) for f in self.faps)
        k, s = self.grid.shape
        if self.disp.shape != (k, s, len(self.neutral), 3) or len(self.faps) != k or s < 2:
            raise ArgumentError("MarkerModel: grid (k, s), disp (k, s, m, 3) and faps (k,) disagree")
        # slope of each segment, (k, s-1, m, 3), mm per FAPU
        self._slopes = np.diff(self.disp, axis=1) / np.diff(self.grid, axis=1)[:, :, None, None]
        if self.primary is not None:
            self.cross = np.asarray(self.cross, np.float64)
            if self.cross.shape != (s, k, len(self.neutral), 3):
                raise ArgumentError("MarkerModel: cross must be (s, k, m, 3)")
            self._cross_slopes = (np.diff(self.cross, axis=0)
                                  / np.diff(self.grid[self.primary])[:, None, None, None])

    @property
    def n_markers(self) -> int:
        return len(self.neutral)

    def local(self, a):
        """Marker positions and their derivatives at FAP values ``a``.

        Parameters
        ----------
        a : ndarray, float64 (k,), FAPU

        Returns
        -------
        x : ndarray, float64 (m, 3), mm, head coordinates
        T : ndarray, float64 (k, m, 3), mm per FAPU: eq. 5's T (as columns) at ``a``
        """
        k, s = self.grid.shape
        x = self.neutral.copy()
        T = np.empty((k, self.n_markers, 3))
        for j in range(k):
            # segment index; beyond the grid the end segments extrapolate linearly
            i = min(max(int(np.searchsorted(self.grid[j], a[j])) - 1, 0), s - 2)
            T[j] = self._slopes[j, i]
            x += self.disp[j, i] + (a[j] - self.grid[j, i]) * T[j]
        if self.primary is not None:
            p = self.primary
            g = self.grid[p]
            i = min(max(int(np.searchsorted(g, a[p])) - 1, 0), s - 2)
            C = self.cross[i] + (a[p] - g[i]) * self._cross_slopes[i]          # (k, m, 3)
            C[p] = 0.0
            x += np.einsum("k,kmd->md", a, C)
            T += C
            T[p] += np.einsum("k,kmd->md", a, self._cross_slopes[i])
        return x, T

    def attach(self, head, layout) -> None:
        """Keep the head and layout this model was made from, for ``exact``."""
        self._head, self._layout = head, layout
        self._cols = np.array([spec.fap(f).index for f in self.faps])
        self._exact_cache = (None, None)

    @property
    def has_head(self) -> bool:
        return getattr(self, "_head", None) is not None

    def exact(self, a) -> np.ndarray:
        """Marker positions at FAP values ``a`` (k,) from the head's own deformation (all of its
        non-linear steps: jaw rotation, lip contact), float64 (m, 3), mm. Needs ``attach``."""
        key = np.asarray(a, np.float64)
        if self._exact_cache[0] is not None and np.array_equal(self._exact_cache[0], key):
            return self._exact_cache[1]
        values = np.zeros(spec.NUM_FAPS)
        values[self._cols] = key
        x = self._layout.positions(self._head, self._head.deform(values))
        self._exact_cache = (key.copy(), x)
        return x

    def subset(self, keep) -> "MarkerModel":
        """The same model for some markers only (bool or index array over m)."""
        keep = np.asarray(keep)
        return MarkerModel([self.names[i] for i in np.arange(self.n_markers)[keep]], self.neutral[keep],
                           self.centre, self.faps, self.grid, self.disp[:, :, keep], self.rotation_order,
                           self.primary, None if self.cross is None else self.cross[:, :, keep])

    @classmethod
    def linear(cls, neutral, T, faps, centre=(0.0, 0.0, 0.0), names=None, span=1000.0, **kw):
        """A model that is exactly linear: x = x0 + T a (eq. 5).

        Parameters
        ----------
        neutral : ndarray, float64 (m, 3), mm
        T : ndarray, float64 (m, 3, k), mm per FAPU
        faps : sequence of int, (k,)
        """
        neutral = np.asarray(neutral, np.float64)
        T = np.asarray(T, np.float64)
        k = T.shape[2]
        grid = np.tile([-span, 0.0, span], (k, 1))
        disp = np.einsum("mdk,s->ksmd", T, np.array([-span, 0.0, span]))
        names = names or [f"m{i}" for i in range(len(neutral))]
        return cls(names, neutral, centre, faps, grid, disp, **kw)

    @classmethod
    def from_head(cls, head, layout, faps=DEFAULT_FAPS, samples=9, linear=False, rotation_order=None,
                  interactions=True):
        """The marker model of ``layout`` on ``head``.

        Parameters
        ----------
        head : fapkit.face.HeadModel
        layout : fapkit.video.markers.MarkerLayout
        faps : sequence of FAP names or numbers
        samples : int
            Samples of ``head.deform`` per FAP over its typical range widened by a quarter on
            each side (more samples follow a curved path, e.g. a rotating jaw, more closely).
        linear : bool
            Use eq. 5's T from ``head.linear_basis`` (the neutral-face slope) instead of samples.
        rotation_order : str, optional
            Composition of head pitch/yaw/roll; found from ``head.deform`` when not given.
        interactions : bool
            Measure whether one FAP's motion acts on the others' (the generic head's jaw rotates
            the lip-corner displacements with it) and, if so, model it (``primary``/``cross``).
        """
        faps = parse_faps(faps)
        layout.check(head)
        tri = np.asarray(head.faces, np.int64)[layout.triangles]          # (m, 3) vertex ids
        neutral = layout.positions(head)
        centre = np.asarray(head.feature_points["7.1"], np.float64)
        order = rotation_order or detect_rotation_order(head)
        idx = [spec.fap(f).index for f in faps]
        if linear:
            uniq, inv = np.unique(tri.reshape(-1), return_inverse=True)
            B = np.asarray(head.linear_basis(uniq), np.float64)[:, :, idx]  # (u, 3, k)
            Bm = np.einsum("mj,mjdk->mdk", layout.bary, B[inv.reshape(tri.shape)])
            model = cls.linear(neutral, Bm, faps, centre, list(layout.names), rotation_order=order)
            model.attach(head, layout)
            return model
        grids, disps = [], []
        for f, col in zip(faps, idx):
            fap = spec.fap(f)
            lo = fap.typical_min if fap.typical_min is not None else fap.i_range_fapu[0]
            hi = fap.typical_max if fap.typical_max is not None else fap.i_range_fapu[1]
            pad = 0.25 * (hi - lo)
            g = np.union1d(np.linspace(lo - pad, hi + pad, samples), [0.0])
            d = np.empty((len(g), len(neutral), 3))
            for i, val in enumerate(g):
                values = np.zeros(spec.NUM_FAPS)
                values[col] = val
                d[i] = layout.positions(head, head.deform(values)) - neutral
            grids.append(g)
            disps.append(d)
        s = max(len(g) for g in grids)
        # equal sample counts per FAP (union with 0 may add one): resample onto s points
        G = np.empty((len(faps), s))
        D = np.empty((len(faps), s, len(neutral), 3))
        for j, (g, d) in enumerate(zip(grids, disps)):
            if len(g) < s:
                g2 = np.union1d(g, [0.5 * (g[-1] + g[-2])])
                d2 = np.empty((len(g2), len(neutral), 3))
                for c in range(3):
                    for mm in range(len(neutral)):
                        d2[:, mm, c] = np.interp(g2, g, d[:, mm, c])
                g, d = g2, d2
            G[j], D[j] = g, d
        primary, cross = None, None
        if interactions and len(faps) > 1:
            primary, cross = _interactions(head, layout, neutral, faps, idx, G)
        model = cls(list(layout.names), neutral, centre, faps, G, D, order, primary, cross)
        model.attach(head, layout)
        return model


def _interactions(head, layout, neutral, faps, idx, grids, threshold_mm=0.02):
    """Find the FAP whose motion most changes the others' (None if all add up within
    ``threshold_mm``) and sample the others' slopes along its grid: (primary, cross (s, k, m, 3))."""
    k = len(faps)

    def pos(vals):
        values = np.zeros(spec.NUM_FAPS)
        for col, v in vals.items():
            values[col] = v
        return layout.positions(head, head.deform(values))

    h = np.array([0.25 * (g[-1] - g[0]) for g in grids])        # a quarter of each grid's span
    single = [pos({idx[j]: h[j]}) for j in range(k)]
    worst, primary = threshold_mm, None
    for j in range(k):
        big = float(grids[j][-1]) * 0.8                            # far along the FAP's own range
        base = pos({idx[j]: big})
        err = 0.0
        for q in range(k):
            if q != j:
                both = pos({idx[j]: big, idx[q]: h[q]})
                err = max(err, float(np.abs(both - base - single[q] + neutral).max()))
        if err > worst:
            worst, primary = err, j
    if primary is None:
        return None, None
    g = grids[primary]
    slope0 = np.stack([(single[q] - neutral) / h[q] for q in range(k)])
    cross = np.zeros((len(g), k, len(neutral), 3))
    for i, val in enumerate(g):
        base = pos({idx[primary]: val})
        for q in range(k):
            if q != primary:
                cross[i, q] = (pos({idx[primary]: val, idx[q]: h[q]}) - base) / h[q] - slope0[q]
    return primary, cross


# ---------------------------------------------------------------------------- estimator
@dataclass
class HeadState:
    """Head pose and FAP values of one frame.

    Attributes
    ----------
    R : ndarray, float64 (3, 3): head rotation about the model's centre (head coordinates)
    t : ndarray, float64 (3,), mm: head translation (head coordinates, after the rotation)
    a : ndarray, float64 (k,), FAPU: the estimated FAPs
    """

    R: np.ndarray
    t: np.ndarray
    a: np.ndarray

    @classmethod
    def neutral(cls, k) -> "HeadState":
        return cls(np.eye(3), np.zeros(3), np.zeros(k))

    def copy(self) -> "HeadState":
        return HeadState(self.R.copy(), self.t.copy(), self.a.copy())


@dataclass
class FrameEstimate:
    """What the estimator found in one frame.

    Attributes
    ----------
    state : HeadState
    iterations : int
        Linear solves until every change was below the tolerance (the last one included).
    converged : bool
    residual : ndarray, float64 (m,), pixels: distance of each marker from its re-projection
        (NaN for markers not used)
    used : ndarray, bool (m,)
    projected : ndarray, float64 (m, 2), pixels: re-projected markers at the estimate
    """

    state: HeadState
    iterations: int
    converged: bool
    residual: np.ndarray
    used: np.ndarray
    projected: np.ndarray

    @property
    def rms(self) -> float:
        r = self.residual[self.used]
        return float(np.sqrt(np.mean(r ** 2))) if r.size else float("nan")


class Estimator:
    """Linearised eq. 7 solved by least squares over all markers, iterated with motion
    compensation until each change is below ``tolerance`` times its parameter's range.

    Parameters
    ----------
    model : MarkerModel
    camera : fapkit.face.camera.Camera
        Intrinsics (fx, fy, cx, cy = X0, Y0) and the model-to-camera pose of the head at rest.
    tolerance : float
        Fraction of each parameter's range (default 0.1 %, paper 3.2).
    max_iterations : int
    translation_range : float, mm
        Range the translation's tolerance refers to (not a FAP, so not in the tables).
    hold_px : float, pixels
        A FAP's change from the start state by its whole range costs as much as a residual of
        this many pixels. Negligible for a FAP the markers see (a full range moves them tens of
        pixels), it holds a FAP whose markers are lost at its last value instead of letting the
        least squares run off along an unobserved direction.
    neutral_px : float, pixels
        Like ``hold_px`` but towards the neutral face (0): a FAP the markers hardly see decays to
        0 instead of drifting from frame to frame; negligible for the others.
    exact : bool
        Motion compensation with the head's own ``deform`` (one call per iteration, under a
        millisecond on the generic head): the markers' positions at the current FAPs are then
        exact, whatever the head does non-linearly (its jaw rotates, its lips push back where
        they would cross), and the sampled model only gives eq. 5's T. Slower (several times
        fewer frames per second) and, with T approximate, more iterations; off by default, as
        the sampled model with its jaw interaction follows the generic head closely.
    """

    def __init__(self, model: MarkerModel, camera, tolerance=DEFAULT_TOLERANCE, max_iterations=20,
                 translation_range=DEFAULT_TRANSLATION_RANGE_MM, hold_px=1.0, neutral_px=2.0,
                 exact=False):
        self.model = model
        self.hold = float(hold_px) ** 2
        self.pull = float(neutral_px) ** 2
        self.exact = bool(exact)
        if self.exact and not model.has_head:
            raise ArgumentError("exact motion compensation needs a model made by MarkerModel.from_head")
        self.camera = camera
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        rot = spec.fap("head_pitch")
        rot_range = fap_range(rot.number) * spec.AU_RADIANS
        self.ranges = np.concatenate([[rot_range] * 3, [float(translation_range)] * 3,
                                      [fap_range(f) for f in model.faps]])

    @property
    def n_params(self) -> int:
        return 6 + len(self.model.faps)

    def observability(self) -> np.ndarray:
        """How far each unknown moves the markers at the neutral face: the norm over all markers
        of d(u, v) for a change by the parameter's whole range, float64 (6 + k,), pixels."""
        _, A = self.jacobian(HeadState.neutral(len(self.model.faps)))
        return np.linalg.norm(A.reshape(-1, self.n_params) * self.ranges, axis=0)

    def check_observability(self, min_px=5.0) -> list:
        """Warn (MarkerWarning) about FAPs that move no marker more than ``min_px`` pixels over
        their whole range: the layout cannot measure them. Returns their numbers."""
        import warnings

        from ..errors import MarkerWarning
        obs = self.observability()[6:]
        weak = [f for f, o in zip(self.model.faps, obs) if o < min_px]
        for f, o in zip(self.model.faps, obs):
            if o < min_px:
                warnings.warn(f"FAP {f} ({spec.fap(f).name}) moves the markers by only {o:.1f} px over its "
                              "whole range: this marker layout cannot measure it (it stays near 0)",
                              MarkerWarning, stacklevel=2)
        return weak

    def project(self, state: HeadState):
        """Marker pixels at ``state``: (uv (m, 2), camera points (m, 3), rotated offsets (m, 3),
        eq. 5's T (k, m, 3))."""
        m = self.model
        x, T = m.local(state.a)
        if self.exact:
            # motion compensation with the head itself; T (eq. 5) stays the model's
            x = m.exact(state.a)
        w = (x - m.centre) @ state.R.T
        pc = (w + m.centre + state.t) @ self.camera.R.T + self.camera.t
        uv = self.camera.project_camera(pc)
        return uv, pc, w, T

    def jacobian(self, state: HeadState):
        """d(u, v)/d(parameters) at ``state``: (uv (m, 2), A (m, 2, 6 + k)).

        Parameters are: a small rotation vector (radians, applied after the current rotation),
        the translation (mm) and the FAPs (FAPU).
        """
        uv, pc, w, T = self.project(state)
        m = len(uv)
        J = self.camera.projection_jacobian(pc) @ self.camera.R             # (m, 2, 3) per model mm
        D = np.zeros((m, 3, self.n_params))
        # d(omega x w)/d(omega) = -[w]x
        D[:, 0, 1], D[:, 0, 2] = w[:, 2], -w[:, 1]
        D[:, 1, 0], D[:, 1, 2] = -w[:, 2], w[:, 0]
        D[:, 2, 0], D[:, 2, 1] = w[:, 1], -w[:, 0]
        D[:, 0, 3] = D[:, 1, 4] = D[:, 2, 5] = 1.0
        D[:, :, 6:] = np.einsum("ij,kmj->mik", state.R, T)                 # R T_k
        return uv, np.einsum("mij,mjp->mip", J, D)

    def solve(self, uv_obs, used, state: HeadState, max_iterations=None, anchor=None) -> FrameEstimate:
        """Estimate the state of one frame from the observed markers.

        Parameters
        ----------
        uv_obs : ndarray, float64 (m, 2), pixels
        used : ndarray, bool (m,): markers to use
        state : HeadState
            Start (the previous frame's estimate, or a prediction); not modified.
        max_iterations : int, optional
        anchor : HeadState, optional
            Where ``hold_px`` holds the FAPs (default: ``state``); give the previous frame's
            state when ``state`` is a prediction, so an unseen FAP is held, not extrapolated.
        """
        used = np.asarray(used, bool) & np.isfinite(uv_obs).all(axis=1)
        state = state.copy()
        n_it = 0
        converged = False
        tol = self.tolerance * self.ranges
        limit = self.max_iterations if max_iterations is None else int(max_iterations)
        if used.sum() * 2 < 6:
            uv, *_ = self.project(state)
            return FrameEstimate(state, 0, False, np.full(len(used), np.nan), used, uv)
        scale = self.ranges
        a0 = (state if anchor is None else anchor).a.copy()
        fap_diag = (np.arange(6, self.n_params), np.arange(6, self.n_params))
        all_diag = (np.arange(self.n_params), np.arange(self.n_params))
        lam = self.hold

        pull = self.pull

        def total(r, a):
            d = (a - a0) / scale[6:]
            z = a / scale[6:]
            return float(r @ r) + lam * float(d @ d) + pull * float(z @ z)
        uv, A = self.jacobian(state)
        r = (uv_obs[used] - uv[used]).reshape(-1)                           # eq. 7 left side
        cost = total(r, state.a)
        while n_it < limit:
            As = A[used].reshape(-1, self.n_params) * scale                  # columns in ranges
            N = As.T @ As
            rhs = As.T @ r
            # the hold on the FAPs (see hold_px), plus a whisper of damping for the pose
            N[fap_diag] += lam + pull
            rhs[6:] -= lam * (state.a - a0) / scale[6:] + pull * state.a / scale[6:]
            N[all_diag] += 1e-9 * (np.trace(N) / len(N) + 1e-30)
            delta = np.linalg.solve(N, rhs) * scale
            n_it += 1
            # Motion compensation: apply the change and re-linearise there. A step that makes the
            # fit worse (far from the answer, eq. 7's first order is poor) is halved until not.
            full = True
            for _ in range(8):
                new = HeadState(_rodrigues(delta[:3]) @ state.R, state.t + delta[3:6], state.a + delta[6:])
                uv, A = self.jacobian(new)
                r_new = (uv_obs[used] - uv[used]).reshape(-1)
                new_cost = total(r_new, new.a)
                if new_cost <= cost * (1 + 1e-9) + 1e-12:
                    break
                delta = 0.5 * delta
                full = False
            else:
                break                       # no step along the solution lowers the cost: a minimum
            state, r, cost = new, r_new, new_cost
            # converged when a full step is below the tolerance (a halved one says nothing)
            if full and np.all(np.abs(delta) < tol):
                converged = True
                break
        state.R = orthonormalize(state.R)
        uv, *_ = self.project(state)
        res = np.full(len(used), np.nan)
        res[used] = np.linalg.norm(uv_obs[used] - uv[used], axis=1)
        return FrameEstimate(state, n_it, converged, res, used, uv)

    # ------------------------------------------------------------------ FAP output
    def state_to_faps(self, state: HeadState) -> dict:
        """{FAP number: value} in FAPU/AU (floats) for the estimated FAPs and the head rotation."""
        out = {f: float(v) for f, v in zip(self.model.faps, state.a)}
        ang = angles_from_rotation(state.R, self.model.rotation_order) / spec.AU_RADIANS
        for name, v in zip(HEAD_ROTATION_FAPS, ang):
            out[spec.fap(name).number] = float(v)
        return out
