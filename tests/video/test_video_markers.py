"""Eq. (1) pixel test, regions >= 5 px, centres of gravity, windowed search, layouts."""
import json

import numpy as np
import pytest

from video_synth import draw_discs
from fapkit.errors import ArgumentError, DecodeError, FapkitWarning, MarkerWarning
from fapkit.video import markers as mk


def _true_uv(seed=3, n=22):
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.linspace(60, 290, 6), np.linspace(40, 250, 4))
    return np.c_[xs.ravel(), ys.ravel()][:n] + rng.uniform(-0.5, 0.5, (n, 2))


def test_pixel_test_is_eq1():
    img = np.array([[[40, 200, 60], [100, 100, 100], [5, 20, 5], [0, 0, 0]]], np.uint8)
    # chromaticities 0.667, 0.333, 0.667 (but dark: 30 < T2), 0/0
    assert mk.marker_mask(img, 0.45, 60).tolist() == [[True, False, False, False]]
    assert mk.marker_mask(img, 0.45, 20).tolist() == [[True, False, True, False]]


def test_find_blobs_subpixel_and_small_regions_removed():
    uv = _true_uv()
    img = draw_discs(uv)
    img[10, 10] = img[10, 11] = (0, 255, 0)            # a 2-pixel green speck: removed (< 5 px)
    blobs = mk.find_blobs(img)
    assert len(blobs) == len(uv)
    d = np.linalg.norm(blobs.centers[:, None] - uv[None], axis=2)
    assert np.all(d.min(axis=0) < 0.08)                # sub-pixel: within 1/12 px
    assert set(blobs.sizes) <= set(range(15, 30))


def test_detect_in_windows_matches_whole_frame_and_flags_lost_and_merged():
    uv = _true_uv()
    img = draw_discs(uv)
    pred = uv + np.random.default_rng(0).uniform(-4, 4, uv.shape)
    det = mk.detect_in_windows(img, pred, half=8)
    assert (det.status == mk.FOUND).all()
    assert np.abs(det.uv - uv).max() < 0.04              # coverage-weighted: 1/25 px
    # a marker with no region near its prediction is lost
    pred2 = pred.copy()
    pred2[0] = (5.0, 280.0)
    det = mk.detect_in_windows(img, pred2, half=8)
    assert det.status[0] == mk.LOST and np.isnan(det.uv[0]).all()
    # two predictions that pick the same region are both merged
    pred3 = pred.copy()
    pred3[1] = uv[2] + 1.0
    det = mk.detect_in_windows(img, pred3, half=8)
    assert det.status[1] == det.status[2] == mk.MERGED
    assert (det.status[3:] == mk.FOUND).all()


def test_window_at_the_image_border_and_noise():
    uv = np.array([[1.5, 1.5], [350.0, 286.0], [170.2, 140.7]])
    img = draw_discs(uv, noise=4.0, seed=1)
    det = mk.detect_in_windows(img, uv + 1.0, half=6)
    assert det.status[2] == mk.FOUND and np.abs(det.uv[2] - uv[2]).max() < 0.08
    assert det.status[0] == mk.FOUND and det.status[1] == mk.FOUND   # partly outside: still found


def test_auto_thresholds_separate_markers_from_skin():
    img = draw_discs(_true_uv(), noise=3.0)
    t1, t2 = mk.auto_thresholds(img)
    # skin chromaticity 150/470 = 0.32, marker 200/300 = 0.67
    assert 0.4 < t1 < 0.6 and 50 < t2 < 200
    assert len(mk.find_blobs(img, t1, t2)) == 22


def test_auto_thresholds_warn_without_green():
    img = np.full((50, 50, 3), (200, 150, 120), np.uint8)
    assert mk.MarkerWarning is MarkerWarning and issubclass(MarkerWarning, FapkitWarning)
    with pytest.warns(MarkerWarning, match="no clearly green"):
        assert mk.auto_thresholds(img) == (mk.DEFAULT_T1, mk.DEFAULT_T2)


def test_layout_file_round_trip_and_errors(tmp_path):
    layout = mk.MarkerLayout(["a", "b"], np.array([3, 7]), np.array([[0.2, 0.3, 0.5], [1, 0, 0]]), {"x": 1})
    p = tmp_path / "l.json"
    layout.save(p)
    back = mk.read_layout(p)
    assert back.names == ["a", "b"] and back.triangles.tolist() == [3, 7]
    assert np.allclose(back.bary, layout.bary)
    p.write_text(json.dumps({"markers": [{"name": "a", "triangle": 1, "bary": [0.5, 0.6, 0.1]}]}))
    with pytest.raises(DecodeError, match="marker a: bary must be 3 non-negative numbers summing to 1"):
        mk.read_layout(p)
    p.write_text("{nope")
    with pytest.raises(DecodeError, match="l.json, line 1: not JSON"):
        mk.read_layout(p)
    for markers, message in (
            ([], "l.json: a marker layout is"),
            ([{"name": "a", "position": [1, 2]}], r"l.json: marker a: position must be \[x, y, z\] in mm"),
            ([{"name": "a", "triangle": "x", "bary": [1, 0, 0]}], 'l.json: marker a: needs "triangle"'),
            ([{"name": "a", "triangle": 1, "bary": [1, 0, 0]}] * 2, "l.json: marker names must be unique")):
        p.write_text(json.dumps({"markers": markers}))
        with pytest.raises(DecodeError, match=message):
            mk.read_layout(p)
    p.write_text(json.dumps({"markers": [{"name": "a", "position": [1, 2, 3]}]}))
    with pytest.raises(ArgumentError, match="l.json: markers given by position need a head to snap onto"):
        mk.read_layout(p)


def test_bad_frames_are_argument_errors():
    with pytest.raises(ArgumentError, match="cannot choose marker thresholds: the frame is black"):
        mk.auto_thresholds(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="frames must be uint8 RGB, got float64"):
        mk.detect_in_windows(np.zeros((8, 8, 3)), np.zeros((1, 2)))


def test_snap_to_surface_finds_the_triangle_under_a_point():
    # (the closest-point arithmetic itself is tested in tests/face/test_face_geometry.py)
    class Sheet:   # two triangles of the unit square, z = 0, and one far away
        vertices = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [9, 9, 9], [9, 8, 9], [8, 9, 9]])
        faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
        parts = {}
    tri, bary = mk.snap_to_surface(Sheet, np.array([[0.8, 0.1, 2.0], [0.1, 0.8, -1.0], [2.0, 0.5, 0.0]]))
    assert tri.tolist() == [0, 1, 0]
    assert np.allclose(bary, [[0.2, 0.7, 0.1], [0.2, 0.1, 0.7], [0.0, 0.5, 0.5]])
    tri, _ = mk.snap_to_surface(Sheet, np.array([[0.8, 0.1, 2.0]]), faces=[1, 2])
    assert tri.tolist() == [1]


def test_centre_of_gravity_next_to_a_dark_region():
    # a marker 5 px from a dark red band (like a lip): the background the coverage weights use is
    # the ring round the region, not the whole window
    uv = np.array([[120.3, 100.6]])
    img = draw_discs(uv)
    img[107:, :] = (120, 40, 40)
    det = mk.detect_in_windows(img, uv + 0.8, half=10)
    assert det.status[0] == mk.FOUND and np.abs(det.uv[0] - uv[0]).max() < 0.05
