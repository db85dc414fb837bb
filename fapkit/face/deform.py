"""FAP deformation: from FAP values to vertex positions (the paper's eq. 2-5).

How a head moves (all of it precomputed once per head by :func:`build_rig`):

* **Control points and weights (eq. 2-3).** The feature points on the deformable surfaces are the
  control points ``c_j``. Every vertex is tied to them by weights ``N_ij`` that sum to one over
  the controls plus one *anchor* column (the parts of the head that never move locally), so a
  vertex follows ``v - v0 = sum_j N_ij (c_j - c0_j)`` (eq. 3 applied to displacements). A FAP
  moves its feature point by ``value x FAPU`` along its direction (eq. 2, spec/faps.csv), so
  each translational FAP contributes the displacement field ``N[:, j] x FAPU x direction``.
  The weights are normalised inverse-square *geodesic* distances (along mesh edges, so the
  upper lip is far from the lower lip although they touch), each cut off smoothly at a radius
  that scales with the face (ES0), with ``N_jj = 1`` at the control itself. Hence a FAP moves
  its own feature point by exactly ``value x FAPU``; the rest of the region follows smoothly.
  A FAP whose feature point is not a control (the outer lip corners 8.3/8.4, which sit next to
  the inner corners and would otherwise tear the corner whenever only the inner-lip FAPs are
  sent) borrows the field of the control that weighs most at that point, scaled so the point
  still moves exactly.
* **Eyelids (FAPs 19-22)** slide over the eyeball instead of cutting through it: each lid vertex
  moves along the chord from its neutral place to where a rotation about the eye's horizontal
  axis takes it (by the angle that brings its margin vertex onto the other lid at 1024 IRISD,
  times a falloff up the lid, when the head's builder lists the lid columns; by ``N_ij`` times
  the feature point's closing angle otherwise). The chord of the feature point itself is
  straight down (up) and exactly ``IRISD`` per unit, so the field stays linear and exact, and
  the lid closes at ``close_t_*_eyelid = 1024``.
* **Rotations.** ``open_jaw`` (3) rotates the jaw (chin, lower lip, lower teeth, tongue and the
  floor of the mouth, by jaw weights that blend smoothly into the cheeks) about an axis parallel
  to x through the jaw pivot, by the angle that moves 2.1 down by exactly ``value x MNS``
  (:func:`jaw_angle`; at first order ``theta = value x MNS / (z_2.1 - z_pivot)``). The pivot
  sits a little above the mouth corners and in front of the jaw angle, so the chin moves down
  and back along the jaw's arc, less back than a hinge at the ear would swing it; a head's
  builder may add a forward glide of the jaw (``Rig.jaw_glide``, as the condyles slide forward
  in a real jaw) that takes back part of that swing without changing the drop. The lips'
  jaw weights are graded along the mouth (the builder's ``jaw_graded`` hint) so the mouth opens
  to an oval. Corner and protrusion FAPs can carry whole lips (the builder's ``fap_profiles``
  hint, :func:`_with_profile`). ``thrust_jaw``/``shift_jaw`` (14, 15)
  translate the same jaw region. Eyeballs (23-26) rotate rigidly about their centres
  (yaw about +y, pitch about +x; pitch first), the tongue's sides roll up about the tongue's long
  axis (47), and the head (48-50) rotates about 7.1 as ``R = R_y(yaw) R_x(pitch) R_z(roll)``,
  blending into the neck. Signs follow spec/faps.csv directions with x left, y up, z forward:
  pitch "down" is a rotation about +x, yaw "left" about +y, roll "right" about +z.
  One angle unit is ``spec.AU_RADIANS``.
* **Contact.** Lips and eyelids touch in the neutral face. After the linear step and the jaw,
  any pair of upper/lower slit vertices that crossed is pushed back to where they meet (half
  each), spreading the correction over the lip (lid) above and below, so lips and lids never
  pass through each other. The same step keeps the lip and cheek skin in front of the dental
  arches (the builder's ``teeth_guard``; the lower arch in the jaw's frame) and the two inner lip
  corners at least a quarter of the mouth's width apart (pushed back along the corner FAPs' own
  fields), so a mouth pulled narrow never shows teeth through the skin nor crosses its corners.
  This is the only non-linear step besides the rotations; ``deform(..., contact=False)`` skips
  it.

``HeadModel.linear_basis`` gives eq. 5's ``T = d vertex / d FAP`` at the neutral face: the
translational columns exactly, the rotations to first order.

Per frame the work is one sparse matrix-vector product (the basis, column-major so it costs its
non-zeros only), a handful of small rotations, and the weighted rotations of the jaw and the
head in one compiled loop (``_kernels.blend_rotate``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..errors import FaceModelError
from ._kernels import blend_rotate, csr_matvec, keep_in_front

# scipy.sparse is imported where a rig is built or a matrix is asked for, not at import: a head
# loaded from its arrays deforms with the CSR arrays alone (_Csr), and scipy's import is a
# tenth of a short render's time.

# Radii of influence per feature-point group, in units of ES0 (the face's eye separation), so a
# bigger face gets proportionally bigger regions. Chosen by looking at the generic head.
_RADIUS_ES0 = {2: 0.42, 3: 0.26, 4: 0.50, 5: 0.65, 6: 0.55, 8: 0.36, 9: 0.34, 10: 0.70, 11: 0.6}
# Feature points that do not act as controls: they lie in the middle of a region that should move
# with its neighbours (outer eyelid contour, Cupid's bow, top and back of the skull).
_FREE_POINTS = {"3.9", "3.10", "3.13", "3.14", "8.9", "8.10", "11.4", "11.5", "11.6", "7.1"}
# Outer lip corners lie next to the inner ones on most meshes: pinning both as separate controls
# would tear the corner whenever only the inner-lip FAPs are sent (the paper's 6, 7, 12, 13).
# They follow the inner corner instead (see _follower_field).
_FOLLOWERS = {"8.3", "8.4"}
# Feature points that lie on rigid parts (eyeballs, teeth): never weight controls.
_RIGID_POINTS = {"3.5", "3.6", "9.8", "9.9", "9.10", "9.11"}
_EYES = {"l": ("3.1", "3.3", "3.5"), "r": ("3.2", "3.4", "3.6")}
_EYELID_FAPS = {"close_t_l_eyelid": "l", "close_b_l_eyelid": "l",
                "close_t_r_eyelid": "r", "close_b_r_eyelid": "r"}
_EYEBALL_FAPS = {"l": ("yaw_l_eyeball", "pitch_l_eyeball", "thrust_l_eyeball", "dilate_l_pupil"),
                 "r": ("yaw_r_eyeball", "pitch_r_eyeball", "thrust_r_eyeball", "dilate_r_pupil")}
_JAW_TRANSLATIONS = ("thrust_jaw", "shift_jaw")
_JAW_ONE_POINTS = ("2.1", "2.3", "2.8", "2.9", "2.10", "2.11", "2.12", "2.13", "2.14", "9.9", "9.11",
                   "6.1", "6.2", "6.3", "6.4", "8.2", "8.7", "8.8")
_JAW_HALF_POINTS = ("2.4", "2.5", "8.3", "8.4")
_JAW_ZERO_POINTS = ("2.2", "2.6", "2.7", "8.1", "8.5", "8.6", "8.9", "8.10", "9.1", "9.2", "9.3", "9.4",
                    "9.5", "9.15", "9.8", "9.10", "5.3", "5.4", "3.1", "3.2", "3.3", "3.4", "4.1", "4.2",
                    "10.7", "10.8", "10.5", "10.6")


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


@dataclass
class Rig:
    """Everything :func:`deform` needs, precomputed for one head (arrays only, so it can be saved).

    Attributes
    ----------
    basis : scipy.sparse.csr_matrix float64 (3V, 68)
        Translational displacement fields, mm (model units) per FAPU; row ``3 i + axis``.
    weights : scipy.sparse.csr_matrix float64 (V, C + 1)
        Eq. 3's ``N``: weight of control ``j`` (``control_names[j]``) at vertex ``i``; the last
        column is the anchor. Rows sum to one.
    control_names : tuple of str
    jaw_idx : int64 (J,), jaw_w : float64 (J,)
        Vertices that follow the jaw and how much (0..1).
    jaw_pivot : float64 (3,)
        A point on the jaw axis (parallel to x), model units.
    jaw_rate : float
        Radians of jaw rotation per FAPU of open_jaw at the neutral face (first order).
    jaw_chin : float64 (3,)
        Feature point 2.1 (neutral): the angle is the one that takes it down by exactly
        ``value x MNS`` (:func:`jaw_angle`); zeros = unknown, the angle is then linear.
    jaw_glide : float
        The jaw also slides forward by this fraction of the backward swing the rotation gives
        2.1 (the condyles glide forward as a real jaw opens), so the chin drops more than it
        retreats; 0 = a pure hinge. The drop of 2.1 is unchanged.
    corner_ids : int64 (2,) or (0,), corner_min : float
        The inner lip corners 2.4, 2.5 and the least distance (x, model units) the contact step
        keeps between them: corners pulled in past it are pushed back apart along the corner
        FAPs' own fields, so they never cross.
    guard_idx : int64 (G,), guard_margin : float64 (G,), guard_arches : float64 (k, 6)
        Lip and cheek vertices that the contact step keeps at least their margin in front of
        the dental arches (front z, half width, depth, lowest y, highest y, 1 if the arch turns
        with the jaw), so a mouth pulled narrow never shows the teeth through the skin.
    head_idx : int64 (H,), head_w : float64 (H,)
        Vertices that follow head rotation (1 on the head, fading down the neck).
    head_centre : float64 (3,)
        Feature point 7.1.
    eye_idx : dict "l"/"r" -> int64 (E,), eye_centre : dict -> float64 (3,)
    tongue_idx : int64 (T,), tongue_w : float64 (T,), tongue_axis : float64 (3,)
        Signed roll weight (+ left side, - right side) and a point on the roll axis (parallel to z).
    contact_up, contact_lo : int64 (P,)
        Upper / lower slit vertices that touch in the neutral face.
    contact_spread_up, contact_spread_lo : csr (V, P)
        How a contact correction at pair ``p`` spreads over the vertices above / below.
    unsupported : tuple of str
        FAP names this head cannot show (a feature point or part is missing).
    """

    basis: sp.csr_matrix
    weights: sp.csr_matrix
    control_names: tuple
    jaw_idx: np.ndarray
    jaw_w: np.ndarray
    jaw_pivot: np.ndarray
    jaw_rate: float
    head_idx: np.ndarray
    head_w: np.ndarray
    head_centre: np.ndarray
    eye_idx: dict = field(default_factory=dict)
    eye_centre: dict = field(default_factory=dict)
    tongue_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    tongue_w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tongue_axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    contact_up: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    contact_lo: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    contact_spread_up: sp.csr_matrix = None
    contact_spread_lo: sp.csr_matrix = None
    unsupported: tuple = ()
    jaw_chin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    jaw_glide: float = 0.0
    corner_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    corner_min: float = 0.0
    guard_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    guard_margin: np.ndarray = field(default_factory=lambda: np.zeros(0))
    guard_arches: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    # ------------------------------------------------------------------ (de)serialisation
    _SPARSE = ("basis", "weights", "contact_spread_up", "contact_spread_lo")
    _ARRAYS = ("jaw_idx", "jaw_w", "jaw_pivot", "head_idx", "head_w", "head_centre", "tongue_idx",
               "tongue_w", "tongue_axis", "contact_up", "contact_lo", "jaw_chin", "corner_ids",
               "guard_idx", "guard_margin", "guard_arches")
    # absent from arrays saved before them
    _OPTIONAL = ("jaw_chin", "corner_ids", "corner_min", "guard_idx", "guard_margin", "guard_arches")

    def to_arrays(self, prefix: str = "rig_") -> dict:
        """Plain arrays (for ``np.savez``)."""
        out = {}
        for name in self._SPARSE:
            m = getattr(self, name)
            if m is None:
                continue
            m = m.tocsr()
            out[f"{prefix}{name}_data"] = m.data
            out[f"{prefix}{name}_indices"] = m.indices
            out[f"{prefix}{name}_indptr"] = m.indptr
            out[f"{prefix}{name}_shape"] = np.array(m.shape)
        for name in self._ARRAYS:
            out[prefix + name] = np.asarray(getattr(self, name))
        out[prefix + "jaw_rate"] = np.array(self.jaw_rate)
        out[prefix + "corner_min"] = np.array(self.corner_min)
        out[prefix + "jaw_glide"] = np.array(self.jaw_glide)
        out[prefix + "control_names"] = np.array(self.control_names)
        out[prefix + "unsupported"] = np.array(self.unsupported, dtype=str)
        for tag in self.eye_idx:
            out[f"{prefix}eye_idx_{tag}"] = self.eye_idx[tag]
            out[f"{prefix}eye_centre_{tag}"] = self.eye_centre[tag]
        return out

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "rig_") -> "Rig":
        kw = {}
        for name in cls._SPARSE:
            if f"{prefix}{name}_data" in arrays:
                kw[name] = _Csr(arrays[f"{prefix}{name}_data"], arrays[f"{prefix}{name}_indices"],
                                arrays[f"{prefix}{name}_indptr"],
                                tuple(int(k) for k in arrays[f"{prefix}{name}_shape"]))
        for name in cls._ARRAYS:
            if prefix + name in arrays or name not in cls._OPTIONAL:
                kw[name] = np.asarray(arrays[prefix + name])
        if "guard_arches" in kw:
            kw["guard_arches"] = kw["guard_arches"].reshape(-1, 6)
        if prefix + "corner_min" in arrays:
            kw["corner_min"] = float(arrays[prefix + "corner_min"])
        if prefix + "jaw_glide" in arrays:
            kw["jaw_glide"] = float(arrays[prefix + "jaw_glide"])
        kw["jaw_rate"] = float(arrays[prefix + "jaw_rate"])
        kw["control_names"] = tuple(str(s) for s in arrays[prefix + "control_names"])
        kw["unsupported"] = tuple(str(s) for s in arrays[prefix + "unsupported"])
        kw["eye_idx"], kw["eye_centre"] = {}, {}
        for tag in ("l", "r"):
            if f"{prefix}eye_idx_{tag}" in arrays:
                kw["eye_idx"][tag] = np.asarray(arrays[f"{prefix}eye_idx_{tag}"])
                kw["eye_centre"][tag] = np.asarray(arrays[f"{prefix}eye_centre_{tag}"])
        return cls(**kw)


class _Csr:
    """A CSR matrix as its arrays (``data``, ``indices``, ``indptr``, ``shape``) as a rig's file
    holds them: enough for the per-frame path, which needs no scipy. Anything else asked of it
    (``tocsc``, indexing, ``@``, ``sum`` ...) is asked of scipy's ``csr_matrix`` of the same
    arrays, made on first use."""

    __slots__ = ("data", "indices", "indptr", "shape", "_matrix")

    def __init__(self, data, indices, indptr, shape):
        self.data, self.indices, self.indptr, self.shape = data, indices, indptr, shape
        self._matrix = None

    def tocsr(self):
        if self._matrix is None:
            import scipy.sparse as sp
            self._matrix = sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)
        return self._matrix

    def __getattr__(self, name):
        if name.startswith("_"):    # a slot not set yet (unpickling, copying), or a dunder
            raise AttributeError(name)
        return getattr(self.tocsr(), name)

    def __getitem__(self, key):
        return self.tocsr()[key]

    def __matmul__(self, other):
        return self.tocsr() @ other

    def __rmatmul__(self, other):
        return other @ self.tocsr()


def _csr_arrays(m):
    """(indptr, indices, data) of a CSR matrix (``_Csr`` or scipy's) with each row's column
    indices increasing, contiguous, for ``_kernels.csr_matvec``."""
    if not isinstance(m, _Csr):
        m = m.tocsr()
    indptr, indices = np.ascontiguousarray(m.indptr), np.ascontiguousarray(m.indices)
    step = np.diff(indices.astype(np.int64))
    ends = indptr[1:-1].astype(np.int64) - 1      # the last entry of each row but the last
    step[ends[(ends >= 0) & (ends < len(step))]] = 1
    if np.any(step <= 0):
        m = m.tocsr().sorted_indices()
        indptr, indices = np.ascontiguousarray(m.indptr), np.ascontiguousarray(m.indices)
    return indptr, indices, np.ascontiguousarray(m.data, np.float64)


def _matvec(arrays, x):
    """``A @ x`` float64 for ``A`` as ``_csr_arrays``: the same numbers as scipy's CSR and
    (indices sorted) CSC products, whose sums run in the same order."""
    indptr, indices, data = arrays
    y = np.empty(len(indptr) - 1, np.float64)
    csr_matvec(indptr, indices, data, np.ascontiguousarray(x, np.float64), y)
    return y


# ------------------------------------------------------------------------------ building
def edge_graph(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric sparse graph of mesh edges weighted by length (V, V)."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    length = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    length = np.maximum(length, 1e-9)
    import scipy.sparse as sp
    n = len(vertices)
    g = sp.coo_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n))
    return (g + g.T).tocsr()


def _multi_source(graph, sources, limit=np.inf) -> np.ndarray:
    # csgraph pulls in scipy.sparse.linalg and scipy.linalg; only building a rig needs it
    from scipy.sparse.csgraph import dijkstra
    sources = np.unique(np.asarray(sources, np.int64))
    if len(sources) == 0:
        return np.full(graph.shape[0], np.inf)
    return dijkstra(graph, indices=sources, min_only=True, limit=limit)


def _jaw_field(graph, ones, zeros, halves, background, graded=None) -> np.ndarray:
    """Shepard interpolation of jaw membership over geodesic distance (1, 0, 0.5 sources, and
    ``graded`` = (vertex ids, weights) sources with weights of their own)."""
    eps = 1e-12
    sources = [(ones, 1.0), (zeros, 0.0), (halves, 0.5)]
    if graded is not None and len(graded[0]):
        ids, vals = np.asarray(graded[0], np.int64), np.round(np.asarray(graded[1], np.float64), 4)
        sources += [(ids[vals == u], float(u)) for u in np.unique(vals)]
    num = np.zeros(graph.shape[0])
    den = np.full(graph.shape[0], background)
    exact = []
    for ids, value in sources:
        d = _multi_source(graph, ids)
        with np.errstate(divide="ignore"):
            p = np.where(np.isfinite(d), 1.0 / np.maximum(d, eps) ** 2, 0.0)
        num += p * value
        den += p
        exact.append((d == 0, value))
    w = num / den
    for at, value in exact:
        w[at] = value
    return np.clip(w, 0.0, 1.0)


def _component_of(labels, vertex):
    return np.where(labels == labels[vertex])[0]


@dataclass
class _RigInput:
    """What every stage of :func:`build_rig` reads: the mesh, its edge graph and the points."""

    V: np.ndarray            # float64 (V, 3), model units
    graph: sp.csr_matrix     # edge lengths (V, V)
    labels: np.ndarray       # connected component of each vertex, int (V,)
    fp_vertex: dict          # FP -> vertex index
    pos: dict                # FP -> float64 (3,): every known point (on the mesh or not)
    fapu: object
    parts: dict
    hints: dict
    es0: float               # eye separation, model units (regions scale with it)

    @property
    def n(self) -> int:
        return len(self.V)


def build_rig(vertices, faces, fp_vertex: dict, fp_position: dict, fapu, parts=None, hints=None) -> Rig:
    """Precompute the deformation of a head from its mesh and feature points.

    Parameters
    ----------
    vertices : float64 (V, 3), model units; faces : int (F, 3)
    fp_vertex : dict FP -> vertex index (the points that lie on the mesh)
    fp_position : dict FP -> (3,) neutral positions of all known points (7.1 may be off-mesh)
    fapu : FapuValues
    parts : dict name -> vertex indices, optional ("l_eyeball", "tongue", ...)
    hints : dict, optional
        Extra rigging the builder of a head knows (the generic head gives slit pairs, jaw
        regions, anchors, eye centres); without it everything is derived from the points.
    """
    from scipy.sparse.csgraph import connected_components
    V = np.asarray(vertices, np.float64)
    graph = edge_graph(V, faces)
    _, labels = connected_components(graph, directed=False)
    pos = {k: np.asarray(v, np.float64) for k, v in fp_position.items()}
    for k, i in fp_vertex.items():
        pos.setdefault(k, V[i])
    inp = _RigInput(V, graph, labels, fp_vertex, pos, fapu, parts or {}, hints or {},
                    fapu.ES * spec.fapu("ES").divisor)

    eye_idx, eye_centre = _eyeballs(inp)
    rigid = _rigid_vertices(inp, eye_idx)
    controls, N = _control_weights(inp, rigid)
    unsupported = []
    jaw_idx, jaw_w, jaw_pivot, jaw_rate = _jaw(inp, rigid, eye_idx, unsupported)
    tongue_idx, tongue_w, tongue_axis = _tongue(inp, unsupported)
    centre, head_idx, head_w = _head_and_neck(inp)
    basis = _translation_basis(inp, N, controls, eye_idx, eye_centre, jaw_idx, jaw_w, unsupported)
    up, lo, spread_up, spread_lo = _contact(inp)
    corner_ids, corner_min = np.zeros(0, np.int64), 0.0
    if "2.4" in inp.fp_vertex and "2.5" in inp.fp_vertex and "stretch_l_cornerlip" not in unsupported \
            and "stretch_r_cornerlip" not in unsupported:
        corner_ids = np.array([inp.fp_vertex["2.4"], inp.fp_vertex["2.5"]], np.int64)
        # a pursed mouth is still about a quarter of its neutral width wide
        corner_min = 0.25 * float(abs(inp.pos["2.4"][0] - inp.pos["2.5"][0]))
    return Rig(basis=basis, weights=N, control_names=tuple(controls) + ("anchor",),
               jaw_idx=jaw_idx, jaw_w=jaw_w, jaw_pivot=jaw_pivot, jaw_rate=float(jaw_rate),
               head_idx=head_idx, head_w=head_w, head_centre=np.asarray(centre, np.float64),
               eye_idx=eye_idx, eye_centre=eye_centre, tongue_idx=tongue_idx, tongue_w=tongue_w,
               tongue_axis=tongue_axis, contact_up=up, contact_lo=lo,
               contact_spread_up=spread_up, contact_spread_lo=spread_lo,
               unsupported=tuple(dict.fromkeys(unsupported)),
               jaw_chin=np.asarray(inp.pos["2.1"], np.float64) if len(jaw_idx) else np.zeros(3),
               corner_ids=corner_ids, corner_min=corner_min,
               jaw_glide=float(inp.hints.get("jaw_glide", 0.0)) if len(jaw_idx) else 0.0, **_teeth_guard(inp))


def _eyeballs(inp: _RigInput) -> tuple:
    """The eyeballs (rigid parts): vertex ids and centre per eye ("l"/"r") that the head has."""
    V, labels, fp_vertex, hints = inp.V, inp.labels, inp.fp_vertex, inp.hints
    eye_idx, eye_centre = {}, {}
    for tag, (upper, _lower, pupil) in _EYES.items():
        if f"{tag}_eyeball" in inp.parts:
            idx = np.asarray(inp.parts[f"{tag}_eyeball"], np.int64)
        elif pupil in fp_vertex:
            # a separate connected piece holding the pupil and no other face point is an eyeball
            idx = _component_of(labels, fp_vertex[pupil])
            own = labels[fp_vertex[pupil]]
            others = [k for k, i in fp_vertex.items() if k not in ("3.5", "3.6") and labels[i] == own]
            if others or len(idx) > 0.25 * inp.n:
                continue
        else:
            continue
        eye_idx[tag] = idx
        eye_centre[tag] = (hints.get("eye_centres", {}).get(tag) if "eye_centres" in hints
                           else 0.5 * (V[idx].min(axis=0) + V[idx].max(axis=0)))
        eye_centre[tag] = np.asarray(eye_centre[tag], np.float64)
    return eye_idx, eye_centre


def _rigid_vertices(inp: _RigInput, eye_idx) -> np.ndarray:
    """bool (V,): vertices of the eyeballs and teeth, which never take control weights."""
    rigid = np.zeros(inp.n, bool)
    for idx in eye_idx.values():
        rigid[idx] = True
    for name in ("upper_teeth", "lower_teeth"):
        if name in inp.parts:
            rigid[np.asarray(inp.parts[name])] = True
    return rigid


def _control_weights(inp: _RigInput, rigid) -> tuple:
    """Eq. 3's controls and weights: (control names, csr (V, C + 1) with the anchor column last)."""
    from scipy.sparse.csgraph import dijkstra
    graph, fp_vertex, n, es0 = inp.graph, inp.fp_vertex, inp.n, inp.es0
    controls = [k for k in sorted(fp_vertex, key=spec.feature_point_key)
                if k not in _FREE_POINTS and k not in _FOLLOWERS and k not in _RIGID_POINTS
                and not rigid[fp_vertex[k]]]
    anchors = np.asarray(inp.hints.get("anchors", []), np.int64)
    # a point inside the anchored region is pinned already: not a control of its own
    seen, uniq = set(int(i) for i in anchors), []
    for k in controls:
        if fp_vertex[k] not in seen:
            seen.add(fp_vertex[k])
            uniq.append(k)
    controls = uniq
    control_vertices = np.array([fp_vertex[k] for k in controls], np.int64)
    radii = np.array([_RADIUS_ES0.get(spec.feature_point_key(k)[0], 0.4) * es0 for k in controls])
    rows, cols, vals = [], [], []
    # psi: the unnormalised inverse-square weight of each control over the vertices it reaches
    psis = []
    for j, (vertex, radius) in enumerate(zip(control_vertices, radii)):
        dist_all = dijkstra(graph, indices=int(vertex), limit=radius)
        reached = np.where(np.isfinite(dist_all))[0]
        dist = dist_all[reached]
        with np.errstate(divide="ignore"):
            psi = np.where(dist > 0, (1.0 - dist / radius) ** 2 / np.maximum(dist, 1e-12) ** 2, np.inf)
        psis.append((reached, psi))
    d_anchor = _multi_source(graph, anchors) if len(anchors) else np.full(n, np.inf)
    background = 1.0 / (0.5 * es0) ** 2
    with np.errstate(divide="ignore"):
        psi_anchor = np.where(np.isfinite(d_anchor), 1.0 / np.maximum(d_anchor, 1e-12) ** 2, 0.0) + background
    psi_anchor[d_anchor == 0] = np.inf
    total = psi_anchor.copy()
    for reached, psi in psis:
        finite = np.isfinite(psi)
        total[reached[finite]] += psi[finite]
    at_control = np.full(n, -1)
    for j, (reached, psi) in enumerate(psis):
        at_control[reached[~np.isfinite(psi)]] = j
    for j, (reached, psi) in enumerate(psis):
        total_here = total[reached]
        safe = np.isfinite(psi) & np.isfinite(total_here)
        w = np.where(np.isfinite(psi), 0.0, 1.0)
        w[safe] = psi[safe] / total_here[safe]
        w = np.where((at_control[reached] >= 0) & (at_control[reached] != j), 0.0, w)
        w = np.where(~np.isfinite(psi_anchor[reached]), 0.0, w)
        keep = w > 1e-4
        rows.append(reached[keep])
        cols.append(np.full(keep.sum(), j))
        vals.append(w[keep])
    rows = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    cols = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    vals = np.concatenate(vals) if vals else np.zeros(0)
    import scipy.sparse as sp
    N = sp.csr_matrix((vals, (rows, cols)), shape=(n, len(controls) + 1))
    # the anchor column takes the rest, so rows sum to one exactly (dropped tiny weights included)
    rest = 1.0 - np.asarray(N.sum(axis=1)).ravel()
    N = (N + sp.csr_matrix((rest, (np.arange(n), np.full(n, len(controls)))), shape=N.shape)).tocsr()
    N.eliminate_zeros()
    return controls, N


def _jaw(inp: _RigInput, rigid, eye_idx, unsupported) -> tuple:
    """The jaw: (vertex ids int64 (J,), weights float64 (J,), pivot (3,), radians per FAPU of
    open_jaw). Without a chin point the jaw FAPs are added to ``unsupported``."""
    fp_vertex, pos, parts, hints, es0 = inp.fp_vertex, inp.pos, inp.parts, inp.hints, inp.es0
    if "jaw_one" in hints:
        ones = np.concatenate([hints["jaw_one"], hints.get("jaw_region_one", []),
                               [fp_vertex[k] for k in _JAW_ONE_POINTS if k in fp_vertex]]).astype(np.int64)
        zeros = np.concatenate([hints["jaw_zero"], hints.get("jaw_region_zero", [])]).astype(np.int64)
        halves = np.array([fp_vertex[k] for k in _JAW_HALF_POINTS if k in fp_vertex], np.int64)
    else:
        ones = np.array([fp_vertex[k] for k in _JAW_ONE_POINTS if k in fp_vertex], np.int64)
        zeros = np.array([fp_vertex[k] for k in _JAW_ZERO_POINTS if k in fp_vertex], np.int64)
        halves = np.array([fp_vertex[k] for k in _JAW_HALF_POINTS if k in fp_vertex], np.int64)
    if not ("2.1" in fp_vertex and len(ones)):
        unsupported += ["open_jaw", "thrust_jaw", "shift_jaw"]
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(3), 0.0
    graded = hints.get("jaw_graded")
    jaw_weight = _jaw_field(inp.graph, ones, zeros, halves, background=1.0 / (0.6 * es0) ** 2,
                            graded=None if graded is None else (graded[0], graded[1]))
    jaw_weight[rigid & (jaw_weight < 1.0)] = 0.0
    if "lower_teeth" in parts:
        jaw_weight[np.asarray(parts["lower_teeth"])] = 1.0
    for idx in eye_idx.values():
        jaw_weight[idx] = 0.0
    jaw_idx = np.where(jaw_weight > 1e-4)[0]
    jaw_w = jaw_weight[jaw_idx]
    corners = [pos[k] for k in ("2.4", "2.5") if k in pos]
    y_pivot = (np.mean([c[1] for c in corners]) if corners else pos["2.1"][1] + 0.7 * es0) + 0.1 * es0
    backs = [pos[k] for k in ("2.13", "2.14") if k in pos]
    z_pivot = (np.mean([b[2] for b in backs]) + 0.05 * es0) if backs else pos["2.1"][2] - 1.3 * es0
    jaw_pivot = np.array([0.0, y_pivot, z_pivot])
    lever = pos["2.1"][2] - z_pivot
    if lever <= 0:
        raise FaceModelError("feature point 2.1 (chin) lies behind the jaw pivot: check the axes "
                             "(z must point forward, out of the face)")
    return jaw_idx, jaw_w, jaw_pivot, inp.fapu.MNS / lever


def _tongue(inp: _RigInput, unsupported) -> tuple:
    """The tongue's roll (FAP 47): (vertex ids, signed weights, a point on the roll axis)."""
    V, fp_vertex, pos, labels = inp.V, inp.fp_vertex, inp.pos, inp.labels
    tongue_idx, tongue_w, tongue_axis = np.zeros(0, np.int64), np.zeros(0), np.zeros(3)
    if "tongue" in inp.parts:
        tongue_idx = np.asarray(inp.parts["tongue"], np.int64)
    elif "6.1" in fp_vertex:
        # likewise a separate piece holding only tongue points is the tongue
        component = _component_of(labels, fp_vertex["6.1"])
        others = [k for k, i in fp_vertex.items() if not k.startswith("6.") and labels[i] == labels[fp_vertex["6.1"]]]
        if not others and len(component) <= 0.25 * inp.n:
            tongue_idx = component
    if len(tongue_idx) and "6.3" in pos and "6.4" in pos:
        mid = 0.5 * (pos["6.3"] + pos["6.4"])
        half = max(abs(pos["6.3"][0] - mid[0]), 1e-9)
        dx = V[tongue_idx, 0] - mid[0]
        tongue_w = np.sign(dx) * np.clip(np.abs(dx) / half, 0.0, 1.0) ** 2 * (3 - 2 * np.clip(np.abs(dx) / half, 0, 1))
        tongue_axis = np.array([mid[0], mid[1], 0.0])
    else:
        unsupported.append("tongue_roll")
    return tongue_idx, tongue_w, tongue_axis


def _head_and_neck(inp: _RigInput) -> tuple:
    """Head rotation about 7.1: (centre (3,), vertex ids, weights: 1 on the head, fading down
    the neck below the builder's neck plane)."""
    V = inp.V
    centre = inp.pos.get("7.1")
    if centre is None:
        raise FaceModelError("feature point 7.1 (centre of head rotation) is needed to turn the head")
    if "neck_plane" in inp.hints:
        y0, z0, slope = inp.hints["neck_plane"]
        above = V[:, 1] - (y0 + slope * (V[:, 2] - z0))
        head_weight = _smooth01((above + 45.0) / 45.0)
    else:
        head_weight = np.ones(inp.n)
    head_idx = np.where(head_weight > 1e-4)[0]
    return centre, head_idx, head_weight[head_idx]


def _translation_basis(inp: _RigInput, N, controls, eye_idx, eye_centre, jaw_idx, jaw_w,
                       unsupported) -> sp.csr_matrix:
    """Eq. 2 through eq. 3: the displacement field of each translational FAP, csr (3V, 68),
    model units per FAPU. FAPs this head cannot show are added to ``unsupported``."""
    V, fp_vertex, fapu, hints, n = inp.V, inp.fp_vertex, inp.fapu, inp.hints, inp.n
    col_of = {k: j for j, k in enumerate(controls)}
    basis_rows, basis_cols, basis_vals = [], [], []

    def add_field(fap, idx, disp):
        idx = np.asarray(idx, np.int64)
        disp = np.asarray(disp, np.float64).reshape(len(idx), 3)
        for a in range(3):
            nz = disp[:, a] != 0
            basis_rows.append(3 * idx[nz] + a)
            basis_cols.append(np.full(nz.sum(), fap.index))
            basis_vals.append(disp[nz, a])

    for f in spec.low_level_faps():
        if f.is_rotation or f.name == "open_jaw":
            continue
        unit = getattr(fapu, f.unit)
        fp = f.feature_points[0] if f.feature_points else None
        direction = f.direction_vector
        if f.name in _JAW_TRANSLATIONS:
            if len(jaw_idx):
                add_field(f, jaw_idx, jaw_w[:, None] * unit * np.asarray(direction)[None])
            continue
        tags = [t for t, names in _EYEBALL_FAPS.items() if f.name in names]
        if tags:
            tag = tags[0]
            if tag not in eye_idx:
                unsupported.append(f.name)
                continue
            idx = eye_idx[tag]
            if f.name.startswith("thrust"):
                add_field(f, idx, np.tile(unit * np.asarray(direction), (len(idx), 1)))
            else:
                add_field(f, idx, _dilation_field(V[idx], eye_centre[tag], V[fp_vertex[_EYES[tag][2]]],
                                                  fapu.IRISD))
            continue
        if direction is None or fp not in fp_vertex:
            unsupported.append(f.name)
            continue
        if fp in col_of:
            col = N[:, col_of[fp]].tocsc()
            idx, w = col.indices, col.data
        else:
            # a feature point that is not a control borrows the field of the control that
            # weighs most at it, scaled so that the point itself moves exactly value x FAPU
            row = N[fp_vertex[fp]].toarray().ravel()[:-1]
            if not len(row) or row.max() < 0.3:
                unsupported.append(f.name)
                continue
            col = N[:, int(np.argmax(row))].tocsc()
            idx, w = col.indices, col.data / row.max()
        tag = _EYELID_FAPS.get(f.name)
        if tag in eye_centre and tag in hints.get("lid_chains", {}):
            idx, disp = _eyelid_chain_field(V, hints["lid_chains"][tag], eye_centre[tag],
                                            upper=f.direction == "down", fp_vertex=fp_vertex[fp], unit=unit)
            add_field(f, idx, disp)
            continue
        if tag in eye_centre:
            disp = _eyelid_field(V[idx], w, V[fp_vertex[fp]], eye_centre[tag], inp.pos, _EYES[tag], unit)
            k = np.where(idx == fp_vertex[fp])[0]
            disp[k] = unit * np.asarray(direction)
        else:
            profile = hints.get("fap_profiles", {}).get(f.name)
            slide = None
            if profile is not None:
                idx, w, slide = _with_profile(n, idx, w, *profile)
            disp = w[:, None] * unit * np.asarray(direction)[None]
            if slide is not None:
                disp[:, 2] += disp[:, 0] * slide
        add_field(f, idx, disp)
    for tag, names in _EYEBALL_FAPS.items():
        if tag not in eye_idx:
            unsupported += list(names[:2])
    import scipy.sparse as sp
    return sp.csr_matrix((np.concatenate(basis_vals), (np.concatenate(basis_rows), np.concatenate(basis_cols))),
                         shape=(3 * n, spec.NUM_FAPS))


def _with_profile(n, idx, w, p_idx, p_w, p_cover, p_slide=None) -> tuple:
    """A FAP's weights ``w`` at ``idx`` blended into the builder's profile: ``p_w`` where the
    profile covers a vertex fully (``p_cover`` 1), the FAP's own weight where it does not (0).
    The generic head's lip-wide fields (a mouth corner drags the whole lip along in proportion,
    so a narrowing mouth stays oval; a lip protrudes as a whole) use it. Profiles give their
    feature point weight 1, so it still moves exactly value x FAPU. Returns (ids, weights,
    slide (dz per unit of the FAP's own motion, 0 where the profile gives none))."""
    full = np.zeros(n)
    full[np.asarray(idx, np.int64)] = w
    p_idx = np.asarray(p_idx, np.int64)
    cover = np.clip(np.asarray(p_cover, np.float64), 0.0, 1.0)
    full[p_idx] = full[p_idx] * (1.0 - cover) + np.clip(np.asarray(p_w, np.float64), 0.0, 1.0)
    slide = np.zeros(n)
    if p_slide is not None:
        slide[p_idx] = p_slide
    keep = np.where(full > 0)[0]
    return keep, full[keep], slide[keep]


#: Largest angle parameter of a dental arch (its ends): x = half width sin t, |t| <= this.
_ARCH_END = 1.25


def _arch_clearance(q, arch) -> tuple:
    """For points q (k, 3): in the arch's reach (bool (k,)) and how far in front of its front
    surface they are, model units (k,). ``arch`` = (front z, half width, depth, y0, y1, jaw)."""
    fz, hw, depth, y0, y1 = arch[:5]
    u = np.clip(q[:, 0] / hw, -1.0, 1.0)
    reach = (np.abs(q[:, 0]) < hw * np.sin(_ARCH_END)) & (q[:, 1] > y0) & (q[:, 1] < y1)
    return reach, q[:, 2] - (fz - depth * (1.0 - np.sqrt(1.0 - u * u)))


def _teeth_guard(inp: _RigInput) -> dict:
    """The builder's ``teeth_guard`` hint (vertex ids, arches (k, 6)) as Rig fields: each
    vertex keeps the clearance it has in the neutral face (at most 1 model unit); vertices that
    are not clear of an arch there (deep in the mouth) are left out."""
    hint = inp.hints.get("teeth_guard")
    if not hint:
        return {}
    ids = np.asarray(hint["ids"], np.int64)
    arches = np.asarray(hint["arches"], np.float64).reshape(-1, 6)
    margin = np.ones(len(ids))
    ok = np.ones(len(ids), bool)
    for arch in arches:
        reach, clear = _arch_clearance(inp.V[ids], arch)
        ok &= ~reach | (clear > 0.2)
        margin = np.where(reach, np.minimum(margin, clear), margin)
    return dict(guard_idx=ids[ok], guard_margin=np.clip(margin[ok], 0.0, 1.0), guard_arches=arches)


def _keep_in_front_of_teeth(rig: Rig, v, theta, glide=0.0) -> None:
    """In place: push guarded vertices that went behind an arch's front forward (along z, in
    the jaw's frame for the lower arch) to their margin in front of it (``_kernels``)."""
    keep_in_front(v, rig.guard_idx, rig.guard_margin, rig.guard_arches, rig.jaw_pivot, float(theta),
                  float(glide), _ARCH_END)


def _contact(inp: _RigInput) -> tuple:
    """The slit pairs that touch in the neutral face (the builder's ``contact`` hint): upper and
    lower vertex ids int64 (P,) and how a correction at each pair spreads, csr (V, P) each."""
    contact = inp.hints.get("contact", [])
    up = np.array([c[0][0][0] for c in contact], np.int64)
    lo = np.array([c[1][0][0] for c in contact], np.int64)

    def spread(which):
        import scipy.sparse as sp
        r, c, v = [], [], []
        for p, pair in enumerate(contact):
            for vid, wt in pair[which]:
                r.append(vid)
                c.append(p)
                v.append(wt)
        return sp.csr_matrix((v, (r, c)), shape=(inp.n, len(contact)))

    return up, lo, spread(0), spread(1)


def _smooth01(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _eyelid_field(P, w, p_fp, eye_c, pos, eye_points, unit):
    """Displacement per FAPU of lid vertices ``P`` (k, 3) with weights ``w`` (k,): the chord to
    their place after a rotation by ``w`` times the closing angle about the eye's x axis."""
    upper, lower, _ = eye_points
    y_mid = 0.5 * (pos[upper][1] + pos[lower][1]) if upper in pos and lower in pos else eye_c[1]
    c = np.array([eye_c[0], y_mid, eye_c[2]])
    rel = p_fp - c
    theta = 2.0 * np.arctan2(rel[1], rel[2])      # takes the lid margin to its mirror image
    travel = 2.0 * abs(rel[1])                    # model units moved by the feature point
    if travel <= 0:
        return np.zeros_like(P)
    q = P - c
    ang = w * theta
    cs, sn = np.cos(ang), np.sin(ang)
    y2 = q[:, 1] * cs - q[:, 2] * sn
    z2 = q[:, 1] * sn + q[:, 2] * cs
    disp = np.stack([np.zeros(len(P)), y2 - q[:, 1], z2 - q[:, 2]], axis=1)
    return disp * (unit / travel)


def _eyelid_chain_field(V, chains, eye_c, upper, fp_vertex, unit):
    """Eyelid closing by lid columns (when the head's builder knows them): each margin vertex
    turns about the eye's x axis by the angle that brings it onto its partner on the other lid,
    the lid skin behind it by that angle times its falloff weight. Scaled so the feature point
    moves one FAPU per unit (its chord is vertical: the lids are symmetric about the eye centre
    at the feature point's column)."""
    c = np.asarray(eye_c, np.float64)
    ids, disp = [], []
    travel = None
    for up_chain, lo_chain in chains:
        mine, other = (up_chain, lo_chain) if upper else (lo_chain, up_chain)
        m, o = mine[0][0], other[0][0]
        qm, qo = V[m] - c, V[o] - c
        theta = np.arctan2(qm[1], qm[2]) - np.arctan2(qo[1], qo[2])
        for vid, w in mine:
            q = V[vid] - c
            a = w * theta
            cs, sn = np.cos(a), np.sin(a)
            ids.append(vid)
            disp.append([0.0, q[1] * cs - q[2] * sn - q[1], q[1] * sn + q[2] * cs - q[2]])
        if m == fp_vertex:
            travel = abs(V[m][1] - V[o][1])
    if not travel:
        raise FaceModelError("the eyelid feature point is not on a lid margin the builder listed")
    ids = np.array(ids, np.int64)
    disp = np.array(disp) * (unit / travel)
    k = np.where(ids == fp_vertex)[0]
    disp[k] = [0.0, -unit if upper else unit, 0.0]
    return ids, disp


def _dilation_field(P, centre, pupil, irisd):
    """Pupil dilation (29/30, "growing"): vertices inside the pupil border and the inner iris move
    away from the gaze axis so the pupil diameter grows by one IRISD per unit."""
    axis = pupil - centre
    axis = axis / np.linalg.norm(axis)
    q = P - centre
    along = q @ axis
    radial = q - along[:, None] * axis
    r = np.linalg.norm(radial, axis=1)
    radius = np.linalg.norm(pupil - centre)
    ang = np.arctan2(r, along)
    # the pupil and the first iris ring move fully, the mid iris partly, the iris border not at all
    a_out = np.arcsin(min(0.95 * irisd * spec.fapu("IRISD").divisor / 2.0 / radius, 1.0))
    a_in = 0.5 * a_out
    f = np.where(ang <= a_in, 1.0, np.clip((a_out - ang) / (a_out - a_in), 0.0, 1.0) * 0.75)
    f = np.where(along > 0, f, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(r[:, None] > 1e-9, radial / r[:, None], 0.0)
    return u * (0.5 * irisd * f)[:, None]


# --------------------------------------------------------------------------------- deform
_I = {name: spec.fap(name).index for name in
      ("tongue_roll", "open_jaw", "head_pitch", "head_yaw", "head_roll")}
_I_EYE = {tag: (spec.fap(names[0]).index, spec.fap(names[1]).index) for tag, names in _EYEBALL_FAPS.items()}


def _index_or_slice(idx):
    """A slice when ``idx`` is a contiguous range (parts are), which numpy indexes faster."""
    idx = np.asarray(idx)
    if len(idx) and idx[-1] - idx[0] + 1 == len(idx) and np.all(np.diff(idx) == 1):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


def _prepare(rig: Rig) -> dict:
    """Per-rig index helpers for the per-frame path (cached on the rig object)."""
    cache = getattr(rig, "_fast", None)
    if cache is None:
        for name in ("jaw_idx", "head_idx", "guard_idx"):
            setattr(rig, name, np.ascontiguousarray(getattr(rig, name), np.int64))
        rig.guard_margin = np.ascontiguousarray(rig.guard_margin, np.float64)
        rig.guard_arches = np.ascontiguousarray(np.reshape(rig.guard_arches, (-1, 6)), np.float64)
        for name in ("jaw_w", "head_w", "jaw_pivot", "head_centre"):
            setattr(rig, name, np.ascontiguousarray(getattr(rig, name), np.float64))
        cache = {
            "eyes": {t: _index_or_slice(i) for t, i in rig.eye_idx.items()},
            "tongue": _index_or_slice(rig.tongue_idx),
            # CSR products in compiled loops (the sums of scipy's, in its order: the same numbers)
            "basis": _csr_arrays(rig.basis),
        }
        if rig.contact_spread_up is not None:
            cache["spread_up"] = _csr_arrays(rig.contact_spread_up)
            cache["spread_lo"] = _csr_arrays(rig.contact_spread_lo)
        if len(rig.corner_ids):
            # the corner FAPs' fields (6 moves 2.4 left, 7 moves 2.5 right), per model unit of
            # their corner's own motion: what pushes crossing corners back apart
            indptr, indices, data = cache["basis"]
            row = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
            cols = np.zeros((len(indptr) - 1, 2))
            for k, name in enumerate(("stretch_l_cornerlip", "stretch_r_cornerlip")):
                at = indices == spec.fap(name).index
                cols[row[at], k] = data[at]
            cols = cols.reshape(rig.basis.shape[0] // 3, 3, 2)
            l_id, r_id = rig.corner_ids
            cache["corner_push"] = (cols[:, :, 0] / cols[l_id, 0, 0], cols[:, :, 1] / -cols[r_id, 0, 1])
        rig._fast = cache
    return cache


def deform(rig: Rig, neutral: np.ndarray, a: np.ndarray, contact: bool = True) -> np.ndarray:
    """Vertex positions float64 (V, 3) for low-level FAP values ``a`` float64 (68,) (FAPU/AU)."""
    fast = _prepare(rig)
    n = len(neutral)
    v = _matvec(fast["basis"], a).reshape(n, 3)
    v += neutral
    au = spec.AU_RADIANS
    # tongue roll (47): the sides turn up about the tongue's long axis (before the jaw carries it)
    roll = a[_I["tongue_roll"]] * au
    if roll and len(rig.tongue_idx):
        idx = fast["tongue"]
        ang = rig.tongue_w * roll
        q = v[idx] - rig.tongue_axis
        cs, sn = np.cos(ang), np.sin(ang)
        v[idx, 0] = rig.tongue_axis[0] + q[:, 0] * cs - q[:, 1] * sn
        v[idx, 1] = rig.tongue_axis[1] + q[:, 0] * sn + q[:, 1] * cs
    # eyeballs: pitch then yaw about the (thrust-moved) centre
    for tag, idx in fast["eyes"].items():
        iy, ip = _I_EYE[tag]
        yaw, pitch = a[iy] * au, a[ip] * au
        if yaw or pitch:
            # the centre moves with thrust; the dilation field is symmetric about the gaze axis,
            # so the mean displacement of the eyeball is the thrust alone
            c = rig.eye_centre[tag] + (v[idx] - neutral[idx]).mean(axis=0)
            R = _rot("y", yaw) @ _rot("x", pitch)
            v[idx] = (v[idx] - c) @ R.T + c
    # jaw
    theta = jaw_angle(rig, a[_I["open_jaw"]])
    glide = 0.0
    if theta and len(rig.jaw_idx):
        blend_rotate(v, rig.jaw_idx, rig.jaw_w, _rot("x", theta) - np.eye(3), rig.jaw_pivot)
        if rig.jaw_glide:
            glide = _jaw_glide(rig, theta)
            v[rig.jaw_idx, 2] += rig.jaw_w * glide
    if contact and len(rig.contact_up):
        o = v[rig.contact_lo, 1] - v[rig.contact_up, 1]
        if o.max() > 0:
            o = np.maximum(o, 0.0) * 0.5
            v[:, 1] += _matvec(fast["spread_up"], o) - _matvec(fast["spread_lo"], o)
    if contact and len(rig.guard_idx):
        _keep_in_front_of_teeth(rig, v, theta, glide)
    if contact and len(rig.corner_ids):
        l_id, r_id = rig.corner_ids
        short = rig.corner_min - (v[l_id, 0] - v[r_id, 0])
        if short > 0:
            push_l, push_r = fast["corner_push"]
            v += 0.5 * short * (push_l + push_r)
    # head rotation about 7.1
    pitch, yaw, rollh = a[_I["head_pitch"]] * au, a[_I["head_yaw"]] * au, a[_I["head_roll"]] * au
    if pitch or yaw or rollh:
        R = _rot("y", yaw) @ _rot("x", pitch) @ _rot("z", rollh)
        blend_rotate(v, rig.head_idx, rig.head_w, R - np.eye(3), rig.head_centre)
    return v


def _jaw_glide(rig: Rig, theta: float) -> float:
    """Forward slide (model units) of the jaw at rotation ``theta``: ``jaw_glide`` times the
    backward swing of 2.1, ``-(q_y sin theta + q_z (cos theta - 1))``."""
    q = np.asarray(rig.jaw_chin, np.float64) - rig.jaw_pivot
    return -rig.jaw_glide * float(q[1] * np.sin(theta) + q[2] * (np.cos(theta) - 1.0))


def jaw_motion(rig: Rig, value: float) -> tuple:
    """The jaw's rotation (radians, about +x through ``jaw_pivot``) and forward glide (model
    units, along +z) for ``open_jaw = value``, as :func:`deform` applies them: for writers that
    re-create the jaw elsewhere (fapkit.face.gltf's jaw joint)."""
    theta = jaw_angle(rig, value)
    return theta, (_jaw_glide(rig, theta) if theta and rig.jaw_glide and len(rig.jaw_idx) else 0.0)


def jaw_angle(rig: Rig, value: float) -> float:
    """Radians of jaw rotation for ``open_jaw = value`` (MNS): the angle that moves 2.1 down by
    exactly ``value x MNS`` (the FAP's definition), not only at first order. With ``q`` = 2.1
    relative to the pivot (y, z), the drop after a rotation by theta about +x is
    ``q_y (1 - cos theta) + q_z sin theta``; solved for theta. ``value x jaw_rate`` (first
    order) when the rig has no chin point, and beyond the reach of the arc."""
    linear = value * rig.jaw_rate
    q = np.asarray(rig.jaw_chin, np.float64) - rig.jaw_pivot
    if not linear or not np.any(rig.jaw_chin):
        return linear
    qy, qz = q[1], q[2]
    radius = np.hypot(qy, qz)
    drop = linear * qz                    # value x MNS, model units
    arg = (drop - qy) / radius
    if not -1.0 <= arg <= 1.0:
        return linear
    return float(np.arctan2(qy, qz) + np.arcsin(arg))


def linear_basis(rig: Rig, neutral: np.ndarray, vertex_ids=None) -> np.ndarray:
    """Eq. 5's T at the neutral face: float64 (k, 3, 68), model units per FAPU (per AU)."""
    n = len(neutral)
    ids = np.arange(n) if vertex_ids is None else np.asarray(vertex_ids, np.int64).reshape(-1)
    rows = (3 * ids[:, None] + np.arange(3)[None]).ravel()
    T = rig.basis[rows].toarray().reshape(len(ids), 3, spec.NUM_FAPS)
    pos_in = {int(v): k for k, v in enumerate(ids)}
    au = spec.AU_RADIANS

    def add_rot(fap_name, idx, weights, axis, origin, rate):
        col = spec.fap(fap_name).index
        sel = [(pos_in[int(i)], w) for i, w in zip(idx, weights) if int(i) in pos_in]
        if not sel:
            return
        k = np.array([s[0] for s in sel])
        w = np.array([s[1] for s in sel])
        q = neutral[ids[k]] - origin
        T[k, :, col] += rate * w[:, None] * np.cross(_AXES[axis], q)

    if len(rig.jaw_idx):
        add_rot("open_jaw", rig.jaw_idx, rig.jaw_w, "x", rig.jaw_pivot, rig.jaw_rate)
        if rig.jaw_glide:
            # the glide's first order: -jaw_glide q_y theta, theta = jaw_rate x value
            qy = float(rig.jaw_chin[1] - rig.jaw_pivot[1])
            sel = [(pos_in[int(i)], w) for i, w in zip(rig.jaw_idx, rig.jaw_w) if int(i) in pos_in]
            if sel:
                k = np.array([t[0] for t in sel])
                w = np.array([t[1] for t in sel])
                T[k, 2, spec.fap("open_jaw").index] += -rig.jaw_glide * qy * rig.jaw_rate * w
    for tag, idx in rig.eye_idx.items():
        yaw, pitch = _EYEBALL_FAPS[tag][:2]
        ones = np.ones(len(idx))
        add_rot(yaw, idx, ones, "y", rig.eye_centre[tag], au)
        add_rot(pitch, idx, ones, "x", rig.eye_centre[tag], au)
    if len(rig.tongue_idx):
        add_rot("tongue_roll", rig.tongue_idx, rig.tongue_w, "z", rig.tongue_axis, au)
    for name, axis in (("head_pitch", "x"), ("head_yaw", "y"), ("head_roll", "z")):
        add_rot(name, rig.head_idx, rig.head_w, axis, rig.head_centre, au)
    T[:, :, :spec.FIRST_LOW_LEVEL - 1] = 0.0
    return T
