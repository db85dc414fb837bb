#!/usr/bin/env python
"""Make a test video for ``fapkit video2fap``: the generic head wearing green markers, animated by a
FAP sequence, with ground truth beside it.

    python tools/make_marker_video.py [--faps TRUTH.fap] -o VIDEO.mp4 [--head-motion slow|fast]
        [--noise SIGMA] [--blur PX] [--lighting front|side|dim|uneven|flicker] [--camera fx,fy,cx,cy]

Writes
    VIDEO.mp4 (or a folder of PNG frames when -o ends in "/" or has no extension), CIF 352x288 at
    the stream's frame rate;
    VIDEO.truth.fap    the true FAPs, including the head rotation 48-50 (AU);
    VIDEO.truth.csv    per frame: the true head translation (mm, not a FAP) and each marker's true
                       pixel position and visibility;
    VIDEO.camera.json  the camera (intrinsics and the head-at-rest pose) for ``--camera``.

Without ``--faps`` a speech-like mouth sequence is generated (open jaw and the four lip-corner FAPs
as smooth random syllables, seeded). The markers are drawn by the renderer as discs of paint where
the marker point is visible (z-buffer), at the 3D positions of the layout (eq. 4) on the deformed
head.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import fapkit  # noqa: E402
from fapkit import spec  # noqa: E402
from fapkit.face.camera import Camera  # noqa: E402
from fapkit.stream import FapSequence  # noqa: E402

CIF = (352, 288)
MARKER_GREEN = (0.1, 0.85, 0.2)
#: Fraction of the frame height the face (chin to hairline) fills.
FACE_FILL = 0.8
LIGHTING = {
    # name: (light_dir in camera coordinates, ambient, diffuse)
    "front": ((-0.35, 0.45, 0.82), 0.35, 0.65),
    "side": ((-0.95, 0.2, 0.25), 0.3, 0.7),
    "dim": ((-0.35, 0.45, 0.82), 0.2, 0.4),
    "uneven": ((-0.35, 0.45, 0.82), 0.35, 0.65),
    "flicker": ((-0.35, 0.45, 0.82), 0.35, 0.65),
}
MOUTH_FAPS = ("open_jaw", "stretch_l_cornerlip", "stretch_r_cornerlip", "raise_l_cornerlip",
              "raise_r_cornerlip")


def _smooth_random(rng, n, fps, rate_hz, lo, hi):
    """Random targets ``rate_hz`` times a second in [lo, hi], joined by a smooth cubic: (n,)."""
    from scipy.interpolate import CubicSpline
    step = max(1, int(round(fps / rate_hz)))
    knots = np.arange(0, n + 2 * step, step)
    vals = rng.uniform(lo, hi, len(knots))
    return CubicSpline(knots, vals, bc_type="natural")(np.arange(n))


def generate_mouth(n, fps, seed=0) -> dict:
    """Speech-like mouth tracks, FAPU (n,) each, within the typical ranges of spec/faps.csv."""
    rng = np.random.default_rng(seed)
    out = {}
    jaw = spec.fap("open_jaw")
    # syllables at ~4 Hz: open between 0 and 70 % of the typical opening
    out["open_jaw"] = np.clip(_smooth_random(rng, n, fps, 4.0, -0.2, 0.7) * jaw.typical_max, 0, None)
    for name, share in (("stretch_l_cornerlip", 0.5), ("stretch_r_cornerlip", 0.5),
                        ("raise_l_cornerlip", 0.4), ("raise_r_cornerlip", 0.4)):
        f = spec.fap(name)
        out[name] = _smooth_random(rng, n, fps, 2.5, share * f.typical_min, share * f.typical_max)
    return out


def generate_head_motion(n, fps, kind="slow", seed=0):
    """Head rotation tracks (AU) and translation (mm) for ``kind`` none|slow|fast.

    slow: up to ~5 degrees and 10 mm over seconds; fast: up to ~12 degrees and 25 mm, about one
    swing a second (markers move several pixels a frame).
    """
    rng = np.random.default_rng(seed + 1)
    if kind == "none":
        return {}, np.zeros((n, 3))
    amp_rad, amp_mm, rate = {"slow": (0.09, 10.0, 0.7), "fast": (0.21, 25.0, 2.0)}[kind]
    tracks = {}
    for name in ("head_pitch", "head_yaw", "head_roll"):
        share = 0.6 if name == "head_roll" else 1.0
        tracks[name] = _smooth_random(rng, n, fps, rate, -share * amp_rad, share * amp_rad) / spec.AU_RADIANS
    t = np.stack([_smooth_random(rng, n, fps, rate, -amp_mm, amp_mm) for _ in range(3)], axis=1)
    t[:, 2] *= 0.5
    return tracks, t


def face_camera(head, width=CIF[0], height=CIF[1], intrinsics=None, fov_y_deg=25.0) -> Camera:
    """A frontal camera that frames the face (chin 2.1 to hairline 11.1) at FACE_FILL of the height.

    ``intrinsics``: (fx, fy, cx, cy) to use instead of the field of view.
    """
    fp = head.feature_points
    top, chin = np.asarray(fp["11.1"]), np.asarray(fp["2.1"])
    centre = 0.5 * (top + chin)
    face_h = float(top[1] - chin[1])
    cam = Camera.looking_at(centre, 1.0, width, height, fov_y_deg)
    if intrinsics is not None:
        cam.fx, cam.fy, cam.cx, cam.cy = (float(v) for v in intrinsics)
    dist = cam.fy * face_h / (FACE_FILL * height) + float(np.max(head.vertices[:, 2]) - centre[2]) * 0.5
    cam.t = -cam.R @ centre + np.array([0.0, 0.0, -dist])
    return cam


def render_frames(head, layout, values, translation, camera, lighting="front", noise=0.0, blur=0.0,
                  marker_radius=3.0, supersample=2, seed=0, hidden=None):
    """Yield (frame uint8 (H, W, 3), true marker pixels (m, 2), visible bool (m,)) per row.

    values : (n, 68) FAPU held values; translation : (n, 3) mm; hidden : optional dict
    row -> marker indices not drawn (occluded on purpose).
    """
    from fapkit.render import Renderer
    light, amb, dif = LIGHTING[lighting]
    r = Renderer(camera.width, camera.height, camera=camera, supersample=supersample,
                 background=(0.80, 0.84, 0.88), light_dir=light, ambient=amb, diffuse=dif)
    rng = np.random.default_rng(seed + 2)
    w = camera.width
    gain = None
    if lighting == "uneven":
        # a brightness ramp across the face (markers too), like a lamp on one side
        gain = np.linspace(1.15, 0.7, w)[None, :, None]
    for i in range(len(values)):
        verts = np.asarray(head.deform(values[i]), np.float64) + translation[i]
        pts = layout.positions(head, verts)
        show = np.ones(len(pts), bool)
        if hidden and i in hidden:
            show[list(hidden[i])] = False
        img = r.draw(verts, head.faces, head.colors, getattr(head, "uv", None), getattr(head, "texture", None),
                     markers=pts[show], marker_color=MARKER_GREEN, marker_radius=marker_radius)
        uv = camera.project(pts)
        vis = _visible(r, camera, pts, uv) & show
        f = img[..., :3].astype(np.float64)
        if gain is not None:
            f = f * gain
        if lighting == "flicker":
            f = f * (1.0 + 0.08 * np.sin(2 * np.pi * i / 7.0))
        if blur > 0:
            from scipy.ndimage import gaussian_filter
            f = gaussian_filter(f, sigma=(blur, blur, 0))
        if noise > 0:
            f = f + rng.normal(0.0, noise, f.shape)
        yield np.clip(np.rint(f), 0, 255).astype(np.uint8), uv, vis


def _visible(renderer, camera, pts, uv):
    # same rule as the renderer's discs: the centre's depth is not behind the surface there
    s = renderer.supersample
    depth = renderer.depth
    pc = camera.to_camera(pts)
    out = np.zeros(len(pts), bool)
    for j, (u, v) in enumerate(uv):
        iu, iv = int(np.floor((u + 0.5) * s)), int(np.floor((v + 0.5) * s))
        if 0 <= iv < depth.shape[0] and 0 <= iu < depth.shape[1]:
            out[j] = -pc[j, 2] <= depth[iv, iu] * (1 + 5e-3)
    return out


def make_video(out, truth=None, n_frames=90, fps=30.0, head_motion="none", noise=0.0, blur=0.0,
               lighting="front", intrinsics=None, seed=0, hidden=None, crf=16, head=None, layout=None,
               marker_radius=3.0, progress=False):
    """Render a marker video and its ground truth; returns a dict of the paths written."""
    from fapkit.face import generic_head
    from fapkit.video import io as vio
    from fapkit.video.markers import generic_layout
    head = head or generic_head()
    layout = layout or generic_layout(head)
    if truth is None:
        tracks = generate_mouth(n_frames, fps, seed)
        truth_fps = fps
    else:
        tracks = {spec.fap(k + 1).name: truth.held()[:, k] for k in np.flatnonzero(truth.mask.any(0)) if k >= 2}
        n_frames, truth_fps = len(truth), truth.fps
    rot, trans = generate_head_motion(n_frames, truth_fps, head_motion, seed)
    for k, v in rot.items():
        tracks.setdefault(k, v)
    seq = FapSequence.from_tracks(tracks, truth_fps, name="truth")
    values = seq.held()
    camera = face_camera(head, intrinsics=intrinsics)
    folder = Path(out).suffix == "" or str(out).endswith("/")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out if folder else out.with_suffix("")
    paths = {"video": out, "truth": Path(f"{stem}.truth.fap"), "truth_csv": Path(f"{stem}.truth.csv"),
             "camera": Path(f"{stem}.camera.json")}
    frames = render_frames(head, layout, values, trans, camera, lighting, noise, blur, marker_radius,
                           seed=seed, hidden=hidden)
    if progress:
        from tqdm import tqdm
        frames = tqdm(frames, total=len(values), unit="frame", desc="render")
    rows = []
    if folder:
        from PIL import Image
        out.mkdir(parents=True, exist_ok=True)
        (out / "fps.txt").write_text(f"{truth_fps:g}\n")
        for i, (img, uv, vis) in enumerate(frames):
            Image.fromarray(img).save(out / f"frame_{i:06d}.png")
            rows.append((uv, vis))
    else:
        with vio.VideoWriter(out, truth_fps, camera.width, camera.height, crf=crf) as wr:
            for img, uv, vis in frames:
                wr.write(img)
                rows.append((uv, vis))
    fapkit.write(seq, paths["truth"])
    vio.write_camera(camera, paths["camera"])
    with open(paths["truth_csv"], "w") as f:
        cols = ["frame", "tx_mm", "ty_mm", "tz_mm"]
        for name in layout.names:
            cols += [f"{name}_u", f"{name}_v", f"{name}_visible"]
        f.write(",".join(cols) + "\n")
        for i, (uv, vis) in enumerate(rows):
            t = trans[i]
            cells = [str(i), f"{t[0]:.5f}", f"{t[1]:.5f}", f"{t[2]:.5f}"]
            for j in range(len(uv)):
                cells += [f"{uv[j, 0]:.4f}", f"{uv[j, 1]:.4f}", str(int(vis[j]))]
            f.write(",".join(cells) + "\n")
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--faps", metavar="TRUTH.fap", help="FAP sequence to animate (default: a generated one)")
    p.add_argument("-o", "--output", required=True, metavar="VIDEO.mp4", help=".mp4, or a folder for PNG frames")
    p.add_argument("--frames", type=int, default=90, help="frames of a generated sequence (default 90)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of a generated sequence (default 30)")
    p.add_argument("--head-motion", nargs="?", const="slow", default="none", choices=["none", "slow", "fast"],
                   help="add head rotation (48-50) and translation; bare flag = slow")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="Gaussian pixel noise (0..255 scale)")
    p.add_argument("--blur", type=float, default=0.0, metavar="PX", help="Gaussian blur sigma, pixels")
    p.add_argument("--lighting", default="front", choices=sorted(LIGHTING))
    p.add_argument("--camera", metavar="fx,fy,cx,cy", help="intrinsics (default: 25 degree field of view)")
    p.add_argument("--marker-radius", type=float, default=3.0, help="marker disc radius, pixels (default 3)")
    p.add_argument("--crf", type=int, default=16, help="H.264 quality (lower is better)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    truth = fapkit.read(a.faps) if a.faps else None
    intr = None
    if a.camera:
        intr = tuple(float(v) for v in a.camera.split(","))
        if len(intr) != 4:
            p.error("--camera wants fx,fy,cx,cy")
    paths = make_video(a.output, truth, a.frames, a.fps, a.head_motion, a.noise, a.blur, a.lighting, intr,
                       a.seed, crf=a.crf, marker_radius=a.marker_radius, progress=True)
    for k, v in paths.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
