"""The camera model shared by the renderer and the video estimator (paper eq. 6).

Camera coordinates: x right, y up, z towards the viewer, so points in front of the camera have
z < 0. A point projects to pixel column ``u`` and row ``v`` (row 0 at the top) by

    u = cx - fx * x / z
    v = cy + fy * y / z

which is the paper's ``X = X0 - fx x/z, Y = Y0 - fy y/z`` with the image's vertical axis pointing
down (rows), so that "up" in the world is "up" in the picture. Model (head) coordinates follow
the MPEG-4 neutral face (x to the face's own left, y up, z forward); ``R`` and ``t`` map model
to camera coordinates: ``p_cam = R @ p_model + t``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ArgumentError


@dataclass
class Camera:
    """A pinhole camera with the paper's intrinsics and a model-to-camera pose.

    Attributes
    ----------
    width, height : int, pixels
    fx, fy : float, focal lengths in pixels
    cx, cy : float, principal point in pixels (X0, Y0 of eq. 6)
    R : ndarray float64 (3, 3), model-to-camera rotation
    t : ndarray float64 (3,), model-to-camera translation (model units)
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_camera(self, points) -> np.ndarray:
        """Model coordinates (N, 3) -> camera coordinates (N, 3), float64."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.R.T + self.t

    def project_camera(self, pc) -> np.ndarray:
        """Camera coordinates (N, 3) -> pixel (u, v), float64 (N, 2). Eq. 6."""
        pc = np.asarray(pc, dtype=np.float64)
        z = pc[..., 2]
        return np.stack([self.cx - self.fx * pc[..., 0] / z, self.cy + self.fy * pc[..., 1] / z], axis=-1)

    def project(self, points) -> np.ndarray:
        """Model coordinates (N, 3) -> pixel (u, v), float64 (N, 2)."""
        return self.project_camera(self.to_camera(points))

    def projection_jacobian(self, pc) -> np.ndarray:
        """d(u, v)/d(camera x, y, z) at camera points (N, 3): float64 (N, 2, 3).

        The first-order terms of eq. 7: du = -(fx dx + (u - cx) dz) / z, dv = (fy dy - (v - cy) dz) / z.
        """
        pc = np.asarray(pc, dtype=np.float64)
        x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
        J = np.zeros((len(pc), 2, 3))
        J[:, 0, 0] = -self.fx / z
        J[:, 0, 2] = self.fx * x / z ** 2
        J[:, 1, 1] = self.fy / z
        J[:, 1, 2] = -self.fy * y / z ** 2
        return J

    @classmethod
    def from_string(cls, text: str, width: int, height: int) -> "Camera":
        """From ``"fx,fy,cx,cy"`` (the CLI's ``--camera``); ArgumentError when it is not that."""
        try:
            fx, fy, cx, cy = (float(v) for v in text.split(","))
        except ValueError:
            raise ArgumentError(f"a camera is given as \"fx,fy,cx,cy\" (four numbers), got {text!r}") from None
        return cls(width, height, fx, fy, cx, cy)

    @classmethod
    def looking_at(cls, center, distance, width, height, fov_y_deg=25.0, yaw_deg=0.0,
                   pitch_deg=0.0) -> "Camera":
        """A camera ``distance`` model units from ``center`` (model coords), looking at it.

        ``yaw_deg`` turns the camera round the head's vertical axis towards the face's left
        (+30 is a three-quarter view of the face's left side, +90 a profile).
        """
        f = 0.5 * height / np.tan(np.radians(fov_y_deg) / 2)
        yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
        # Rotate the head by -yaw (about y) and -pitch (about x): same as moving the camera.
        cyaw, syaw = np.cos(-yaw), np.sin(-yaw)
        Ry = np.array([[cyaw, 0, syaw], [0, 1, 0], [-syaw, 0, cyaw]])
        cp, sp = np.cos(pitch), np.sin(pitch)
        Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
        R = Rx @ Ry
        t = -R @ np.asarray(center, dtype=np.float64) + np.array([0.0, 0.0, -float(distance)])
        return cls(width, height, f, f, (width - 1) / 2, (height - 1) / 2, R, t)
