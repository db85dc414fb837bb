"""Green markers: the pixel test of eq. (1), connected regions, centres of gravity, and the
marker layout on the head (eq. 4).

Paper section 3.1: a pixel is a marker pixel when ``g / (r + g + b) > T1`` and
``r + g + b > T2``; connected regions smaller than five pixels are removed; a marker's position
is the centre of gravity of its region; in later frames each marker is searched in a small
window around its previous position.

Pixel coordinates follow ``fapkit.face.camera``: column ``u`` and row ``v`` of a pixel centre
are its integer indices (``img[v, u]``), so a centroid is directly comparable with
``Camera.project``.

The windowed search is this module's one hot loop (``_detect_windows``, numba): the pixel test,
a flood fill and the centroid are computed inside a (2h+1)^2 window per marker, never on the
whole frame, which keeps detection of 22 markers at CIF far below a millisecond.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import ArgumentError, DecodeError, FaceModelError, MarkerWarning
from ..face import geometry

#: Paper 3.1: connected regions smaller than five pixels are removed.
MIN_REGION_PIXELS = 5
#: Default thresholds of eq. (1): green chromaticity and brightness (r + g + b, 0..765).
DEFAULT_T1 = 0.45
DEFAULT_T2 = 60.0
#: Default half size of the search window in later frames, pixels (window is 2h+1 square).
DEFAULT_WINDOW = 10

#: Width (pixels) of the ring round a marker region whose median is its local background.
RING = 2

# Status codes of a detection (per marker and frame).
FOUND, LOST, MERGED, OUTLIER = 0, 1, 2, 3
STATUS_NAMES = {FOUND: "found", LOST: "lost", MERGED: "merged", OUTLIER: "outlier"}


# ---------------------------------------------------------------------------- pixel test
def marker_mask(image, t1=DEFAULT_T1, t2=DEFAULT_T2) -> np.ndarray:
    """Eq. (1) on a whole image.

    Parameters
    ----------
    image : ndarray, uint8 (H, W, 3) or (H, W, 4)
        RGB(A) frame; alpha is ignored.
    t1 : float
        Threshold on the green chromaticity g / (r + g + b), 0..1.
    t2 : float
        Threshold on the brightness r + g + b, 0..765.

    Returns
    -------
    ndarray, bool (H, W)
    """
    rgb = np.asarray(image)[..., :3].astype(np.float32)
    s = rgb.sum(axis=-1)
    # g > t1 * s is eq. (1) without the division (no 0/0 on black pixels).
    return (rgb[..., 1] > t1 * s) & (s > t2)


def auto_thresholds(image, n_markers=22, min_pixels=MIN_REGION_PIXELS):
    """Choose T1 and T2 of eq. (1) from one frame (the first), without knowing the markers.

    T2 keeps out dark pixels, whose chromaticity is mostly noise: a quarter of the median
    brightness of the frame's non-black pixels. T1 lies halfway between the typical green
    chromaticity of the frame (the median over bright pixels: skin, background) and that of the
    greenest pixels (the median of the ``4 * n_markers * min_pixels`` greenest ones, which the
    markers dominate).

    Parameters
    ----------
    image : ndarray, uint8 (H, W, 3|4)
    n_markers : int
        Markers expected in the frame.
    min_pixels : int
        Smallest marker region, pixels.

    Returns
    -------
    (t1, t2) : (float, float)
    """
    rgb = np.asarray(image)[..., :3].astype(np.float32).reshape(-1, 3)
    s = rgb.sum(axis=1)
    lit = s[s > 0]
    if lit.size == 0:
        raise ArgumentError("cannot choose marker thresholds: the frame is black")
    t2 = 0.25 * float(np.median(lit))
    bright = s > t2
    chroma = rgb[bright, 1] / s[bright]
    k = min(chroma.size, 4 * n_markers * min_pixels)
    top = np.partition(chroma, chroma.size - k)[chroma.size - k:]
    base, peak = float(np.median(chroma)), float(np.median(top))
    if peak - base < 0.05:
        import warnings
        warnings.warn(f"no clearly green pixels in the frame (chromaticity {base:.2f} vs {peak:.2f}); "
                      f"marker thresholds T1={DEFAULT_T1}, T2={DEFAULT_T2:g} used", MarkerWarning,
                      stacklevel=2)
        return DEFAULT_T1, DEFAULT_T2
    return 0.5 * (base + peak), t2


# ---------------------------------------------------------------------------- whole frame
@dataclass
class Blobs:
    """Connected marker regions of one frame.

    Attributes
    ----------
    centers : ndarray, float64 (n, 2), pixels (u, v)
    sizes : ndarray, int64 (n,), pixels per region
    """

    centers: np.ndarray
    sizes: np.ndarray

    def __len__(self):
        return len(self.sizes)


def find_blobs(image, t1=DEFAULT_T1, t2=DEFAULT_T2, min_pixels=MIN_REGION_PIXELS,
               weighted=True) -> Blobs:
    """All marker regions of a whole frame (used once, on the first frame).

    Eq. (1), 8-connected regions, regions smaller than ``min_pixels`` removed, centre of gravity
    of each (weighted, when ``weighted``, by ``g - t1 (r + g + b)``: how far the pixel passes the
    test, linear in the colour and so in the marker's coverage of an anti-aliased edge pixel,
    which gives sub-pixel accuracy).

    Returns
    -------
    Blobs
    """
    from scipy import ndimage
    rgb = np.asarray(image)[..., :3].astype(np.float32)
    s = rgb.sum(axis=-1)
    mask = (rgb[..., 1] > t1 * s) & (s > t2)
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n == 0:
        return Blobs(np.zeros((0, 2)), np.zeros(0, np.int64))
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(mask, rgb[..., 1] - t1 * s, 0.0) if weighted else mask.astype(float)
    idx = np.arange(1, n + 1)
    sizes = np.asarray(ndimage.sum(mask, labels, idx), np.int64)
    wsum = np.asarray(ndimage.sum(w, labels, idx))
    vv, uu = np.indices(mask.shape)
    cu = np.asarray(ndimage.sum(w * uu, labels, idx)) / wsum
    cv = np.asarray(ndimage.sum(w * vv, labels, idx)) / wsum
    keep = sizes >= min_pixels
    return Blobs(np.stack([cu[keep], cv[keep]], axis=1), sizes[keep])


# ---------------------------------------------------------------------------- windows
@njit(cache=True)
def _detect_windows(img, centers, half, t1, t2, min_pixels, weighted, out_uv, out_size, out_key):
    """For each predicted centre: pixel test in the window, 8-connected regions by flood fill,
    keep regions >= min_pixels, take the one whose centroid is nearest the prediction.

    With ``weighted`` the chosen region's centre of gravity is then refined with coverage weights:
    ``w = g - t1 (r + g + b)`` is linear in the colour, so on an edge pixel that the marker covers
    by a fraction c it is ``w_bg + c (w_marker - w_bg)``; with ``w_bg`` the median of the window's
    non-marker pixels and ``w_marker`` the region's largest ``w``, c is recovered for the region
    and its one-pixel rim (edge pixels that failed eq. 1 but are partly covered).

    out_uv (m, 2) float64, out_size (m,) int64 (0 = nothing found), out_key (m,) int64: the
    smallest flat pixel index of the chosen region, which names a region across windows.
    """
    H, W = img.shape[0], img.shape[1]
    m = centers.shape[0]
    side = 2 * half + 1
    mask = np.zeros((side, side), np.uint8)
    wgt = np.zeros((side, side), np.float64)
    label = np.zeros((side, side), np.int32)
    inside = np.zeros((side, side), np.uint8)
    stack = np.empty((side * side, 2), np.int64)
    bgbuf = np.empty(side * side, np.float64)
    for k in range(m):
        out_size[k] = 0
        out_key[k] = -1
        out_uv[k, 0] = np.nan
        out_uv[k, 1] = np.nan
        cu, cv = centers[k, 0], centers[k, 1]
        if not (np.isfinite(cu) and np.isfinite(cv)):
            continue
        u0 = int(np.floor(cu + 0.5)) - half
        v0 = int(np.floor(cv + 0.5)) - half
        nbg = 0
        for i in range(side):
            for j in range(side):
                v = v0 + i
                u = u0 + j
                mask[i, j] = 0
                label[i, j] = 0
                inside[i, j] = 0
                wgt[i, j] = 0.0
                if v < 0 or v >= H or u < 0 or u >= W:
                    continue
                inside[i, j] = 1
                r = float(img[v, u, 0])
                g = float(img[v, u, 1])
                b = float(img[v, u, 2])
                s = r + g + b
                wgt[i, j] = g - t1 * s
                # eq. (1): g / (r+g+b) > T1 and r+g+b > T2
                if s > t2 and g > t1 * s:
                    mask[i, j] = 1
                else:
                    bgbuf[nbg] = wgt[i, j]
                    nbg += 1
        best_d = 1e300
        best_label = 0
        n_labels = 0
        for i in range(side):
            for j in range(side):
                if mask[i, j] == 0 or label[i, j] != 0:
                    continue
                # flood fill one region
                n_labels += 1
                top = 0
                stack[0, 0] = i
                stack[0, 1] = j
                label[i, j] = n_labels
                n = 0
                sw = 0.0
                su = 0.0
                sv = 0.0
                key = H * W
                while top >= 0:
                    a = stack[top, 0]
                    c = stack[top, 1]
                    top -= 1
                    n += 1
                    ww = max(wgt[a, c], 1e-9) if weighted else 1.0
                    sw += ww
                    su += ww * (u0 + c)
                    sv += ww * (v0 + a)
                    flat = (v0 + a) * W + (u0 + c)
                    if flat < key:
                        key = flat
                    for da in range(-1, 2):
                        for dc in range(-1, 2):
                            aa = a + da
                            cc = c + dc
                            if aa >= 0 and aa < side and cc >= 0 and cc < side:
                                if mask[aa, cc] == 1 and label[aa, cc] == 0:
                                    label[aa, cc] = n_labels
                                    top += 1
                                    stack[top, 0] = aa
                                    stack[top, 1] = cc
                if n < min_pixels:
                    continue
                mu = su / sw
                mv = sv / sw
                d = (mu - cu) ** 2 + (mv - cv) ** 2
                if d < best_d:
                    best_d = d
                    best_label = n_labels
                    out_uv[k, 0] = mu
                    out_uv[k, 1] = mv
                    out_size[k] = n
                    out_key[k] = key
        if best_label == 0 or not weighted or nbg < 4:
            continue
        # the background next to the marker: non-marker pixels of the region's bounding box
        # grown by RING pixels (the window's other pixels may be lips, nostrils, shadow)
        i0, i1, j0, j1 = side, -1, side, -1
        for i in range(side):
            for j in range(side):
                if label[i, j] == best_label:
                    i0 = min(i0, i)
                    i1 = max(i1, i)
                    j0 = min(j0, j)
                    j1 = max(j1, j)
        nloc = 0
        for i in range(max(i0 - RING, 0), min(i1 + RING + 1, side)):
            for j in range(max(j0 - RING, 0), min(j1 + RING + 1, side)):
                if inside[i, j] == 1 and mask[i, j] == 0:
                    bgbuf[nloc] = wgt[i, j]
                    nloc += 1
        if nloc < 4:
            continue
        w_bg = np.median(bgbuf[:nloc])
        w_fg = -1e300
        for i in range(side):
            for j in range(side):
                if label[i, j] == best_label and wgt[i, j] > w_fg:
                    w_fg = wgt[i, j]
        span = w_fg - w_bg
        if span <= 0:
            continue
        sw = 0.0
        su = 0.0
        sv = 0.0
        for i in range(side):
            for j in range(side):
                if inside[i, j] == 0:
                    continue
                take = label[i, j] == best_label
                if not take and mask[i, j] == 0:
                    # the rim: a non-marker pixel touching the region
                    for da in range(-1, 2):
                        for dc in range(-1, 2):
                            aa = i + da
                            cc = j + dc
                            if aa >= 0 and aa < side and cc >= 0 and cc < side:
                                if label[aa, cc] == best_label:
                                    take = True
                if not take:
                    continue
                c = (wgt[i, j] - w_bg) / span
                if c <= 0.0:
                    continue
                if c > 1.0:
                    c = 1.0
                sw += c
                su += c * (u0 + j)
                sv += c * (v0 + i)
        if sw > 0:
            out_uv[k, 0] = su / sw
            out_uv[k, 1] = sv / sw


@dataclass
class Detections:
    """Markers found in one frame.

    Attributes
    ----------
    uv : ndarray, float64 (m, 2), pixels; NaN where not found
    sizes : ndarray, int64 (m,), region pixels (0 = not found)
    status : ndarray, int8 (m,): FOUND, LOST, MERGED (two markers on one region), OUTLIER
    """

    uv: np.ndarray
    sizes: np.ndarray
    status: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """bool (m,): markers usable for estimation."""
        return self.status == FOUND


def detect_in_windows(image, centers, half=DEFAULT_WINDOW, t1=DEFAULT_T1, t2=DEFAULT_T2,
                      min_pixels=MIN_REGION_PIXELS, weighted=True) -> Detections:
    """Search each marker in a window around its predicted position (paper 3.1).

    Parameters
    ----------
    image : ndarray, uint8 (H, W, 3|4)
    centers : ndarray, float64 (m, 2), pixels (u, v): predicted positions (NaN = skip)
    half : int
        Half size of the square window, pixels.
    t1, t2 : float
        Thresholds of eq. (1).
    min_pixels : int
        Smallest region kept.
    weighted : bool
        Weight the centre of gravity by ``g - t1 (r + g + b)`` (see ``find_blobs``).

    Returns
    -------
    Detections
        A marker whose window holds no region is LOST; markers that chose the same region are
        MERGED (both are left out of the estimate).
    """
    img = np.ascontiguousarray(np.asarray(image)[..., :3])
    if img.dtype != np.uint8:
        raise ArgumentError(f"frames must be uint8 RGB, got {img.dtype}")
    c = np.ascontiguousarray(centers, dtype=np.float64)
    m = len(c)
    uv = np.empty((m, 2))
    size = np.empty(m, np.int64)
    key = np.empty(m, np.int64)
    _detect_windows(img, c, int(half), float(t1), float(t2), int(min_pixels), bool(weighted), uv, size, key)
    status = np.where(size > 0, FOUND, LOST).astype(np.int8)
    found = key >= 0
    if found.sum() > 1:
        keys, counts = np.unique(key[found], return_counts=True)
        if (counts > 1).any():
            status[np.isin(key, keys[counts > 1]) & found] = MERGED
    return Detections(uv, size, status)


# ---------------------------------------------------------------------------- layout
@dataclass
class MarkerLayout:
    """Markers on a head mesh, each a triangle and barycentric coordinates (eq. 4).

    Attributes
    ----------
    names : list of str, (m,)
    triangles : ndarray, int64 (m,): face index into ``head.faces``
    bary : ndarray, float64 (m, 3): barycentric coordinates, each row sums to 1
    info : dict
        Provenance (which head, which function made it).
    """

    names: list
    triangles: np.ndarray
    bary: np.ndarray
    info: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.names)

    def positions(self, head, vertices=None) -> np.ndarray:
        """3D marker positions on ``head`` (eq. 4), float64 (m, 3), mm."""
        return head.point_positions(self.triangles, self.bary, vertices)

    def check(self, head) -> None:
        """Raise FaceModelError when the layout does not fit ``head``."""
        nf = len(head.faces)
        bad = [n for n, t in zip(self.names, self.triangles) if not 0 <= t < nf]
        if bad:
            raise FaceModelError(f"markers {', '.join(bad)} name triangles beyond the head's {nf} faces")

    def to_json(self) -> dict:
        return {"format": "fapkit-marker-layout", "version": 1, "info": self.info,
                "markers": [{"name": n, "triangle": int(t), "bary": [round(float(b), 9) for b in w]}
                            for n, t, w in zip(self.names, self.triangles, self.bary)]}

    def save(self, path) -> None:
        """Write the layout as JSON (atomically)."""
        from .._files import atomic_output
        text = json.dumps(self.to_json(), indent=1) + "\n"
        with atomic_output(path, "w") as f:
            f.write(text)


def read_layout(path, head=None) -> MarkerLayout:
    """A marker layout from a JSON file.

    The file holds ``{"markers": [...]}`` where each marker is either
    ``{"name", "triangle", "bary": [l0, l1, l2]}`` (eq. 4), or ``{"name", "position": [x, y, z]}``
    in mm on the neutral head, which is snapped to the nearest surface point of ``head``.

    Raises
    ------
    DecodeError
        Naming the file and the marker, when an entry is malformed.
    ArgumentError
        When markers are given by position and no ``head`` is.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DecodeError(f"not JSON: {exc.msg}", source=str(path), line=exc.lineno) from None
    entries = data.get("markers") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries:
        raise DecodeError("a marker layout is {\"markers\": [{\"name\", \"triangle\", \"bary\"}, ...]}",
                          source=str(path))
    names, tris, bary, points = [], [], [], {}
    for i, e in enumerate(entries):
        name = str(e.get("name", f"m{i}"))
        names.append(name)
        if "position" in e:
            p = np.asarray(e["position"], np.float64)
            if p.shape != (3,):
                raise DecodeError(f"marker {name}: position must be [x, y, z] in mm", source=str(path))
            points[i] = p
            tris.append(-1)
            bary.append((1.0, 0.0, 0.0))
            continue
        try:
            t = int(e["triangle"])
            w = np.asarray(e["bary"], np.float64)
        except (KeyError, TypeError, ValueError):
            raise DecodeError(f"marker {name}: needs \"triangle\" (int) and \"bary\" (3 numbers) "
                              "or \"position\"", source=str(path)) from None
        if w.shape != (3,) or not np.isfinite(w).all() or abs(w.sum() - 1) > 1e-3 or (w < -1e-3).any():
            raise DecodeError(f"marker {name}: bary must be 3 non-negative numbers summing to 1, "
                              f"got {e['bary']}", source=str(path))
        tris.append(t)
        bary.append(tuple(w / w.sum()))
    if len(set(names)) != len(names):
        raise DecodeError("marker names must be unique", source=str(path))
    tris = np.asarray(tris, np.int64)
    bary = np.asarray(bary, np.float64)
    if points:
        if head is None:
            raise ArgumentError(f"{path}: markers given by position need a head to snap onto")
        idx = sorted(points)
        t, b = snap_to_surface(head, np.stack([points[i] for i in idx]))
        tris[idx], bary[idx] = t, b
    layout = MarkerLayout(names, tris, bary, dict(data.get("info", {}), source=str(path)))
    if head is not None:
        layout.check(head)
    return layout


def snap_to_surface(head, points, faces=None):
    """Nearest surface point of ``head`` for each point, as triangle and barycentric coordinates.

    Parameters
    ----------
    head : HeadModel
    points : ndarray, float64 (m, 3), mm
    faces : ndarray, int (F,), optional
        Candidate face indices (default: faces of the "skin" part when the head has one).

    Returns
    -------
    triangles : ndarray, int64 (m,)
    bary : ndarray, float64 (m, 3)
    """
    vertices = np.asarray(head.vertices, np.float64)
    if faces is None:
        faces = skin_faces(head)
    faces = np.asarray(faces, np.int64)
    triangles = vertices[np.asarray(head.faces, np.int64)[faces]]
    tris, bars = [], []
    for p in np.asarray(points, np.float64):
        k, bary = geometry.nearest_triangle(triangles, p)
        tris.append(int(faces[k]))
        bars.append(bary)
    return np.asarray(tris, np.int64), np.asarray(bars, np.float64)


def skin_faces(head) -> np.ndarray:
    """Indices of faces whose three vertices are all in the head's "skin" part (all faces when
    the head has no such part), int64 (k,)."""
    F = np.asarray(head.faces, np.int64)
    parts = getattr(head, "parts", None) or {}
    if "skin" not in parts:
        return np.arange(len(F))
    skin = np.zeros(len(head.vertices), bool)
    skin[np.asarray(parts["skin"], np.int64)] = True
    return np.flatnonzero(skin[F].all(axis=1))


# The generic layout (like the paper's figure 4): 22 markers round the mouth, on the chin, the
# cheeks, the nose and the forehead. Each is a blend of feature points (weights sum to 1) plus an
# offset in FAPU-scaled units, snapped to the skin. Rigid ones (nose, forehead) carry the head
# pose; the mouth and chin ones the mouth FAPs (3, 6, 7, 12, 13 move 2.1, 2.4, 2.5 and, with
# them, the outer lip contour 8.x of spec/feature_points.csv).
_GENERIC_RECIPE = (
    # name, {feature point: weight}, (dx in MW0, dy in MNS0) offset
    ("lip_corner_l", {"8.3": 1.0}, (0.08, 0.0)),
    ("lip_corner_r", {"8.4": 1.0}, (-0.08, 0.0)),
    ("upper_lip_m", {"8.1": 1.0}, (0.0, 0.12)),
    ("upper_lip_l", {"8.5": 1.0}, (0.0, 0.12)),
    ("upper_lip_r", {"8.6": 1.0}, (0.0, 0.12)),
    ("lower_lip_m", {"8.2": 1.0}, (0.0, -0.15)),
    ("lower_lip_l", {"8.7": 1.0}, (0.0, -0.15)),
    ("lower_lip_r", {"8.8": 1.0}, (0.0, -0.15)),
    ("chin_m", {"2.10": 1.0}, (0.0, 0.0)),
    ("chin_l", {"2.11": 1.0}, (0.0, 0.0)),
    ("chin_r", {"2.12": 1.0}, (0.0, 0.0)),
    ("cheek_l", {"5.1": 1.0}, (0.0, 0.0)),
    ("cheek_r", {"5.2": 1.0}, (0.0, 0.0)),
    ("cheekbone_l", {"5.3": 1.0}, (0.0, 0.0)),
    ("cheekbone_r", {"5.4": 1.0}, (0.0, 0.0)),
    ("nose_tip", {"9.3": 1.0}, (0.0, 0.0)),
    ("nostril_l", {"9.1": 1.0}, (0.0, 0.0)),
    ("nostril_r", {"9.2": 1.0}, (0.0, 0.0)),
    ("nose_bridge", {"9.12": 1.0}, (0.0, 0.0)),
    ("forehead_m", {"4.1": 0.3, "4.2": 0.3, "11.1": 0.4}, (0.0, 0.0)),
    ("forehead_l", {"4.3": 0.6, "11.3": 0.4}, (0.0, 0.0)),
    ("forehead_r", {"4.4": 0.6, "11.2": 0.4}, (0.0, 0.0)),
)


def make_generic_layout(head) -> MarkerLayout:
    """The 22-marker layout of the generic head, computed from its feature points.

    Each marker is a weighted blend of feature points plus a small offset (in MW0 / MNS0 of the
    head, so the recipe fits any head with the 84 feature points), snapped to the nearest skin
    triangle. This is the function that made ``fapkit/video/data/markers_generic.json``.

    Returns
    -------
    MarkerLayout
    """
    fp = head.feature_points
    dist = head.fapu.distances()
    targets = []
    for name, blend, (dx, dy) in _GENERIC_RECIPE:
        missing = [p for p in blend if p not in fp]
        if missing:
            raise FaceModelError(f"marker {name} needs feature points {', '.join(missing)}")
        p = sum(w * np.asarray(fp[k], np.float64) for k, w in blend.items())
        targets.append(p + np.array([dx * dist["MW0"], dy * dist["MNS0"], 0.0]))
    tris, bary = snap_to_surface(head, np.stack(targets))
    return MarkerLayout([r[0] for r in _GENERIC_RECIPE], tris, bary,
                        {"head": "fapkit generic head", "made_by": "fapkit.video.markers.make_generic_layout",
                         "note": "22 markers like Eisert et al. fig. 4: mouth, chin, cheeks, nose, forehead"})


GENERIC_LAYOUT_FILE = Path(__file__).with_name("data") / "markers_generic.json"


def generic_layout(head=None, check=True) -> MarkerLayout:
    """The shipped 22-marker layout of the generic head (``data/markers_generic.json``).

    With ``check`` (and a head), the file is compared with what ``make_generic_layout`` makes
    from that head; when they differ (the generic head was rebuilt since the file was made) a
    MarkerWarning says so and the freshly made layout is used.
    """
    import warnings
    shipped = read_layout(GENERIC_LAYOUT_FILE) if GENERIC_LAYOUT_FILE.exists() else None
    if head is None:
        if shipped is not None:
            return shipped
        from ..face import generic_head
        head = generic_head()
    if shipped is not None and not check and _fits(shipped, head):
        return shipped
    made = make_generic_layout(head)
    if shipped is None:
        return made
    if (shipped.names == made.names and np.array_equal(shipped.triangles, made.triangles)
            and np.allclose(shipped.bary, made.bary, atol=1e-6)):
        return shipped
    warnings.warn(f"{GENERIC_LAYOUT_FILE.name} does not match this head (rebuilt since?); the layout "
                  "made from its feature points is used (python -c 'from fapkit.video.markers import "
                  "write_generic_layout; write_generic_layout()' refreshes the file)", MarkerWarning,
                  stacklevel=2)
    return made


def _fits(layout, head) -> bool:
    try:
        layout.check(head)
    except FaceModelError:
        return False
    n = layout.info.get("n_faces")
    return n is None or int(n) == len(head.faces)


def write_generic_layout(path=GENERIC_LAYOUT_FILE, head=None) -> MarkerLayout:
    """(Re)make ``markers_generic.json`` from the generic head. Returns the layout."""
    if head is None:
        from ..face import generic_head
        head = generic_head()
    layout = make_generic_layout(head)
    layout.info["n_faces"] = int(len(head.faces))
    os.makedirs(Path(path).parent, exist_ok=True)
    layout.save(path)
    return layout
