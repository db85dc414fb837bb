"""Video input and output for the video producer: frames from a video file (PyAV) or a folder of
PNG frames, the camera from ``fx,fy,cx,cy`` or a small calibration JSON, and an MP4 writer for
debug videos.

Calibration JSON (what ``write_camera`` writes, and ``tools/make_marker_video.py`` beside each
video)::

    {"width": 352, "height": 288, "fx": 650.0, "fy": 650.0, "cx": 175.5, "cy": 143.5,
     "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, -600]}

``R`` and ``t`` (optional) are the model-to-camera pose of the head at rest (mm); without them the
reference is the head facing the camera at the distance found in the first frame.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .._mp4 import Mp4Writer
from .._optional import import_optional
from ..errors import DecodeError, FapkitError
from ..face.camera import Camera

#: Vertical field of view assumed when no camera is given, degrees.
DEFAULT_FOV_Y_DEG = 25.0
IMAGE_EXTENSIONS = (".png",)


def _av():
    return import_optional("av", "video", "reading and writing video files")


def open_frames(source):
    """Frames of a video file, a folder of PNG frames, or an iterable of arrays.

    Parameters
    ----------
    source : str, Path, or iterable of ndarray uint8 (H, W, 3|4)

    Returns
    -------
    frames : iterator of ndarray, uint8 (H, W, 3), RGB
    meta : dict
        ``fps`` (float or None), ``frames`` (count or None), ``source`` (name).
    """
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
            if not files:
                raise FapkitError(f"{path}: a frame folder must hold PNG files (frame_0000.png, ...)")
            fps = _folder_fps(path)
            return (_read_png(p) for p in files), {"fps": fps, "frames": len(files), "source": str(path)}
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such video file or frame folder")
        return read_video(path)
    if isinstance(source, np.ndarray) and source.ndim == 4:
        return (f for f in source), {"fps": None, "frames": len(source), "source": "<array>"}
    return (np.asarray(f) for f in source), {"fps": None, "frames": None, "source": "<frames>"}


def _folder_fps(path):
    # A folder may say its frame rate in fps.txt (one number), as fapkit's PNG writers can.
    f = path / "fps.txt"
    if f.exists():
        try:
            return float(f.read_text().strip())
        except ValueError:
            raise DecodeError("fps.txt must hold one number", source=str(f), line=1) from None
    return None


def _read_png(path) -> np.ndarray:
    from PIL import Image
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except OSError as exc:
        raise DecodeError(f"not a readable PNG: {exc}", source=str(path)) from None


def read_video(path):
    """Decode a video file with PyAV.

    Returns
    -------
    frames : iterator of ndarray, uint8 (H, W, 3) RGB
    meta : dict with ``fps``, ``frames`` (count when the container says), ``source``
    """
    av = _av()
    try:
        container = av.open(str(path))
    except Exception as exc:  # PyAV raises its own error classes per FFmpeg error
        raise DecodeError(f"cannot open as video: {exc}", source=str(path)) from None
    if not container.streams.video:
        container.close()
        raise DecodeError("no video stream in the file", source=str(path))
    stream = container.streams.video[0]
    fps = float(stream.average_rate) if stream.average_rate else None
    count = stream.frames or None

    def gen():
        try:
            for frame in container.decode(stream):
                yield frame.to_ndarray(format="rgb24")
        finally:
            container.close()
    return gen(), {"fps": fps, "frames": count, "source": str(path)}


def read_camera(path, width=None, height=None) -> Camera:
    """A camera from a calibration JSON (see the module docstring).

    ``width``/``height`` (the video's) fill in a file that leaves them out.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DecodeError(f"not JSON: {exc.msg}", source=str(path), line=exc.lineno) from None
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
    if missing:
        raise DecodeError(f"a camera file needs fx, fy, cx, cy (missing {', '.join(missing)})", source=str(path))
    w = int(d.get("width", width or 0))
    h = int(d.get("height", height or 0))
    cam = Camera(w, h, float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))
    if "R" in d or "t" in d:
        R = np.asarray(d.get("R", np.eye(3)), np.float64)
        t = np.asarray(d.get("t", np.zeros(3)), np.float64)
        if R.shape != (3, 3) or t.shape != (3,):
            raise DecodeError("R must be 3x3 and t three numbers", source=str(path))
        cam.R, cam.t = R, t
    return cam


def write_camera(camera, path) -> None:
    """Write a calibration JSON (atomically)."""
    from .._files import atomic_output
    d = {"width": camera.width, "height": camera.height, "fx": camera.fx, "fy": camera.fy,
         "cx": camera.cx, "cy": camera.cy, "R": np.asarray(camera.R).tolist(),
         "t": np.asarray(camera.t).tolist()}
    with atomic_output(path, "w") as f:
        f.write(json.dumps(d, indent=1) + "\n")


def default_camera(width, height) -> Camera:
    """Principal point at the image centre, 25 degree vertical field of view, pose unknown."""
    f = 0.5 * height / np.tan(np.radians(DEFAULT_FOV_Y_DEG) / 2)
    return Camera(width, height, f, f, (width - 1) / 2, (height - 1) / 2)


def resolve_camera(camera, width, height) -> Camera:
    """A Camera from a Camera, ``"fx,fy,cx,cy"``, a calibration JSON path, or None (default)."""
    if camera is None:
        return default_camera(width, height)
    if isinstance(camera, Camera):
        return camera
    text = str(camera)
    if os.path.exists(text) or text.lower().endswith(".json"):
        return read_camera(text, width, height)
    try:
        return Camera.from_string(text, width, height)
    except ValueError as exc:
        raise FapkitError(str(exc)) from None


class VideoWriter(Mp4Writer):
    """Write RGB frames to an MP4 (H.264) with PyAV, atomically: the one H.264 writer
    (``fapkit._mp4.Mp4Writer``) with the debug videos' settings (x264's default preset, the
    container named by the extension: .mp4, .m4v or .mov).

    Parameters
    ----------
    path : str or Path
    fps : float
    width, height : int, pixels
    crf : int
        x264 quality (lower is better; 0 lossless).
    pix_fmt : str
        "yuv420p" plays everywhere; "yuv444p" keeps full colour resolution.
    """

    #: FFmpeg muxer per extension (what FFmpeg itself picks for these names).
    CONTAINERS = {".mp4": "mp4", ".m4v": "ipod", ".mov": "mov"}

    def __init__(self, path, fps, width, height, crf=18, pix_fmt="yuv420p"):
        container = self.CONTAINERS.get(Path(path).suffix.lower(), "mp4")
        super().__init__(path, width, height, fps, crf=crf, preset=None, pix_fmt=pix_fmt,
                         container=container)


def draw_markers(image, detected, projected, status=None) -> np.ndarray:
    """A debug frame: detected markers as white crosses, re-projected ones as red squares
    (markers not used: yellow crosses at their window centre are not drawn; only found ones).

    Parameters
    ----------
    image : ndarray uint8 (H, W, 3|4)
    detected, projected : ndarray float64 (m, 2), pixels (NaN = not drawn)
    status : ndarray int8 (m,), optional: non-FOUND markers get their square in yellow

    Returns
    -------
    ndarray uint8 (H, W, 3)
    """
    out = np.array(np.asarray(image)[..., :3], dtype=np.uint8, copy=True)
    H, W = out.shape[:2]

    def put(v, u, colour):
        if 0 <= v < H and 0 <= u < W:
            out[v, u] = colour
    for j, (u, v) in enumerate(np.asarray(projected)):
        if not np.isfinite([u, v]).all():
            continue
        colour = (255, 40, 40) if status is None or status[j] == 0 else (255, 220, 0)
        ui, vi = int(round(u)), int(round(v))
        for d in range(-3, 4):
            put(vi - 3, ui + d, colour)
            put(vi + 3, ui + d, colour)
            put(vi + d, ui - 3, colour)
            put(vi + d, ui + 3, colour)
    for u, v in np.asarray(detected):
        if not np.isfinite([u, v]).all():
            continue
        ui, vi = int(round(u)), int(round(v))
        for d in range(-2, 3):
            put(vi, ui + d, (255, 255, 255))
            put(vi + d, ui, (255, 255, 255))
    return out
