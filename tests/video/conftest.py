"""Fixtures of the video tests."""
import pytest

from fapkit.face.camera import Camera
from video_synth import grid_model


@pytest.fixture
def camera():
    return Camera.looking_at((0.0, 0.0, 0.0), 700.0, 352, 288, 25.0)


@pytest.fixture
def model():
    return grid_model()
