"""Synthetic marker frames with known positions for the video tests (no head model needed).

A uniquely named module (not conftest) so that ``from video_synth import ...`` cannot pick up
another folder's conftest."""
import numpy as np

from fapkit.video.estimate import MarkerModel

SKIN = (200, 150, 120)
GREEN = (40, 200, 60)


def draw_discs(uv, width=352, height=288, radius=2.6, ss=4, bg=SKIN, colour=GREEN, noise=0.0, seed=0):
    """uint8 (H, W, 3) frame with anti-aliased discs (supersampled ss x ss) centred at uv (m, 2)."""
    half = int(np.ceil(radius)) + 2
    pad = half + 1
    img = np.empty((height + 2 * pad, width + 2 * pad, 3), np.float64)   # padded: discs may cross the border
    img[:] = bg
    side = 2 * half + 1
    sub = (np.arange(side * ss) + 0.5) / ss - 0.5
    for u, v in np.asarray(uv, np.float64):
        if not np.isfinite([u, v]).all():
            continue
        u0, v0 = int(np.floor(u)) - half, int(np.floor(v)) - half
        if not (-pad <= u0 and u0 + side <= width + pad and -pad <= v0 and v0 + side <= height + pad):
            continue
        su, sv = np.meshgrid(u0 + sub, v0 + sub)
        cover = ((su - u) ** 2 + (sv - v) ** 2 <= radius ** 2).reshape(side, ss, side, ss).mean(axis=(1, 3))
        sl = img[v0 + pad:v0 + pad + side, u0 + pad:u0 + pad + side]
        c = cover[..., None]
        sl[:] = sl * (1 - c) + np.asarray(colour, np.float64) * c
    img = img[pad:pad + height, pad:pad + width]
    if noise:
        img += np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def grid_model(seed=0, k=5):
    """A linear marker model (eq. 5 exactly linear): 22 markers on a face-sized curved patch,
    known T, FAPs 3, 6, 7, 12, 13 (or the first k of them)."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.linspace(-45, 45, 5), np.linspace(-70, 60, 5))
    pts = np.c_[xs.ravel(), ys.ravel()][:22]
    z = 80 - 0.01 * (pts ** 2).sum(1)
    x0 = np.c_[pts, z]
    T = rng.normal(0, 0.01, (22, 3, k))
    faps = (3, 6, 7, 12, 13)[:k]
    return MarkerModel.linear(x0, T, faps, centre=(0.0, 0.0, 0.0))
