"""render_sequence: timing (held frames, --fps), deformation inputs, outputs, markers."""
import numpy as np
import pytest
from PIL import Image

from fapkit import FapSequence, spec
from fapkit.render import Renderer, render_sequence
from fapkit.errors import FapkitError
from fapkit.render.sequence import output_frame_count, output_rows

from render_fakehead import FakeHead


def _seq(n=6, fps=10.0, start=0):
    return FapSequence.from_tracks({"open_jaw": np.arange(n) * 100}, fps, start=start)


def test_output_rows_hold_frames_when_resampling():
    seq = _seq(10, fps=10)
    np.testing.assert_array_equal(output_rows(seq), np.arange(10))
    rows = output_rows(seq, fps=25)
    assert len(rows) == 25
    np.testing.assert_array_equal(rows, np.floor(np.arange(25) * 10 / 25).astype(int))
    np.testing.assert_array_equal(output_rows(seq, fps=5), [0, 2, 4, 6, 8])


def test_output_frame_count_is_the_number_of_output_rows():
    seq = FapSequence.from_tracks({"open_jaw": [0, 10, 20]}, 10, frame_numbers=[5, 6, 9])
    for fps in (None, 3.0, 10.0, 25.0, 0.01):
        assert output_frame_count(seq, fps) == len(output_rows(seq, fps))
    assert output_frame_count(seq, 25.0) == 12
    with pytest.raises(FapkitError, match="frame rate 0 is not positive"):
        output_frame_count(seq, 0)
    with pytest.raises(FapkitError, match="no frames to render"):
        output_frame_count(FapSequence.empty(), 25.0)


def test_output_rows_start_at_the_first_frame_and_hold_over_gaps():
    seq = FapSequence.from_tracks({"open_jaw": [0, 10, 20]}, 10, frame_numbers=[5, 6, 9])
    np.testing.assert_array_equal(output_rows(seq), [0, 1, 1, 1, 2])


def test_png_folder_one_image_per_output_frame(tmp_path):
    head = FakeHead()
    out = render_sequence(_seq(4), tmp_path / "frames", head=head, size=(40, 32), progress=False,
                          supersample=1)
    files = sorted((tmp_path / "frames").iterdir())
    assert [f.name for f in files] == [f"frame_{k:06d}.png" for k in range(4)]
    imgs = [np.asarray(Image.open(f)) for f in files]
    assert imgs[0].shape == (32, 40, 4)
    assert not np.array_equal(imgs[0], imgs[3])   # the jaw moved
    assert out == tmp_path / "frames"


def test_held_frames_are_drawn_once_and_values_are_held(tmp_path):
    head = FakeHead()
    # open_jaw sent in frames 0 and 2 only: frame 1 holds 100 (a player's behaviour).
    mask = np.zeros((3, 68), bool)
    mask[[0, 2], spec.fap("open_jaw").index] = True
    values = np.zeros((3, 68), int)
    values[:, spec.fap("open_jaw").index] = [100, 0, 300]
    viseme = np.array([[0, 0, 0, 0], [3, 4, 40, 0], [0, 0, 0, 0]])
    mask[1, 0] = True
    seq = FapSequence(10, [0, 1, 2], mask, values, viseme=viseme)
    render_sequence(seq, tmp_path / "f/", head=head, size=(16, 16), fps=20, progress=False)
    assert len(list((tmp_path / "f").iterdir())) == 6
    assert len(head.calls) == 3
    jaw = [c[0][spec.fap("open_jaw").index] for c in head.calls]
    assert jaw == [100, 100, 300]
    assert head.calls[0][1] is None
    np.testing.assert_array_equal(head.calls[1][1], [3, 4, 40, 0])
    np.testing.assert_array_equal(head.calls[2][1], [3, 4, 40, 0])   # held


def test_rows_that_repeat_the_face_before_are_drawn_once(tmp_path):
    head = FakeHead()
    jaw = spec.fap("open_jaw").index
    values = np.zeros((7, 68), int)
    values[:, jaw] = [0, 0, 0, 200, 200, 200, 200]
    mask = np.ones((7, 68), bool)
    mask[:, 1] = False
    mask[:5, jaw + 1] = False         # first sent (as 0) in row 5: the mask alone changes
    viseme = np.zeros((7, 4), int)
    viseme[4:] = [3, 4, 40, 0]        # from row 4 the viseme alone changes
    seq = FapSequence(10, np.arange(7), mask, values, viseme=viseme)
    render_sequence(seq, tmp_path / "f/", head=head, size=(16, 16), progress=False)
    # rows 0-2 one face, 3 the opened jaw, 4 its viseme, 5 its mask, 6 = 5
    assert len(head.calls) == 4
    np.testing.assert_array_equal(head.calls[2][1], [3, 4, 40, 0])
    files = sorted((tmp_path / "f").iterdir())
    assert len(files) == 7
    imgs = [np.asarray(Image.open(f)) for f in files]
    assert all(np.array_equal(imgs[0], imgs[k]) for k in (1, 2))
    assert not np.array_equal(imgs[2], imgs[3])


def test_gif_frame_count(tmp_path):
    render_sequence(_seq(5), tmp_path / "a.gif", head=FakeHead(), size=(24, 20), progress=False)
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 5 and im.size == (24, 20)


def test_mp4_with_audio_in_sync(tmp_path):
    av = pytest.importorskip("av")
    sr = 16000
    audio = (0.2 * np.sin(np.arange(sr) * 2 * np.pi * 300 / sr)).astype(np.float32)
    # 8 frames at 10 fps starting at frame 2: 0.8 s of video from t = 0.2 s; the audio's first
    # 0.2 s are skipped, and 1 - 0.2 - 0.8 = 0 s remain, so no cut warning.
    seq = _seq(8, fps=10, start=2)
    render_sequence(seq, tmp_path / "a.mp4", head=FakeHead(), size=(48, 32), audio=(audio, sr),
                    fps=25, progress=False)
    with av.open(str(tmp_path / "a.mp4")) as c:
        v = c.streams.video[0]
        assert (v.width, v.height, v.average_rate) == (48, 32, 25)
        assert len(c.streams.audio) == 1
        n = sum(1 for _ in c.decode(video=0))
    with av.open(str(tmp_path / "a.mp4")) as c:
        samples = sum(f.samples for f in c.decode(audio=0))
    assert n == 20
    assert int(0.8 * sr) <= samples <= int(0.8 * sr) + 2 * 1024


def test_markers_follow_the_deformation(tmp_path):
    head = FakeHead()
    lower = np.flatnonzero(head.vertices[head.faces].mean(axis=1)[:, 1] < -60)
    front = lower[np.argmax(head.vertices[head.faces[lower]].mean(axis=1)[:, 2])]
    points = {"tri_ids": [front], "bary": [[1 / 3, 1 / 3, 1 / 3]], "color": (0, 1, 0), "radius": 1.5}
    r = Renderer(64, 64, background=(0, 0, 0))
    render_sequence(_seq(3), tmp_path / "f/", head=head, renderer=r, extra_points=points,
                    progress=False)
    rows = []
    for k in range(3):
        img = np.asarray(Image.open(tmp_path / "f" / f"frame_{k:06d}.png"))
        green = (img[..., 1] > 200) & (img[..., 0] < 60) & (img[..., 2] < 60)
        assert green.any()
        rows.append(np.flatnonzero(green.any(axis=1)).mean())
    assert rows[0] < rows[1] < rows[2]   # the marker moves down with the jaw


def test_empty_stream_is_an_error(tmp_path):
    from fapkit.errors import FapkitError
    with pytest.raises(FapkitError, match="no frames"):
        render_sequence(FapSequence.empty(), tmp_path / "f/", head=FakeHead(), progress=False)


def test_generic_head_opens_its_mouth(tmp_path):
    face = pytest.importorskip("fapkit.face")
    head = face.generic_head()
    r = Renderer(96, 80, view="front", supersample=1, background=(1, 1, 1))
    r.fit(head.vertices)
    seq = FapSequence.from_tracks({"open_jaw": [0, 800]}, 25)
    render_sequence(seq, tmp_path / "f/", head=head, renderer=r, progress=False)
    closed, opened = (np.asarray(Image.open(tmp_path / "f" / f"frame_{k:06d}.png")) for k in range(2))
    # The mouth: between the lip corners 8.3/8.4, around the inner lip midpoints 2.2/2.3.
    fp = head.feature_points
    u, v = r.camera.project(np.array([fp["8.4"], fp["8.3"], fp["2.2"], fp["2.3"]])).T
    box = (slice(int(v[2:].min()) - 3, int(v[2:].max()) + 6), slice(int(u[0]), int(u[1]) + 1))
    dark = lambda img: (img[box][..., :3].astype(int).sum(-1) < 200).sum()
    assert dark(opened) > dark(closed) + 5
    assert (closed[..., 3] == 255).all()
