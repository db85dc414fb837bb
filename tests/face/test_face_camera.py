"""fapkit.face.camera: the pinhole camera of eq. 6-7 (projection is tested with the video producer)."""
import pytest

from fapkit.errors import ArgumentError
from fapkit.face.camera import Camera


def test_camera_from_string():
    cam = Camera.from_string("400, 410,175.5,143.5", 352, 288)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (400.0, 410.0, 175.5, 143.5)
    for bad in ("400,410,175.5", "a,b,c,d"):
        with pytest.raises(ArgumentError, match=r'a camera is given as "fx,fy,cx,cy" \(four numbers\), got'):
            Camera.from_string(bad, 352, 288)
    with pytest.raises(ValueError):          # ArgumentError is a ValueError too
        Camera.from_string("1,2", 352, 288)
