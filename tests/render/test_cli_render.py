"""``fapkit render`` on a small stream (the head stand-in keeps it fast)."""
import numpy as np
import pytest
from PIL import Image

import fapkit
from fapkit import FapSequence
from fapkit.cli.main import main
from fapkit.render import sequence

from render_fakehead import FakeHead


@pytest.fixture
def stream(tmp_path, monkeypatch):
    monkeypatch.setattr(sequence, "default_head", FakeHead)
    seq = FapSequence.from_tracks({"open_jaw": [0, 200, 400, 200, 0]}, 25)
    path = tmp_path / "x.fap"
    fapkit.write(seq, path)
    return path


def test_render_png_folder(stream, tmp_path, capsys):
    out = tmp_path / "frames"
    assert main(["render", str(stream), "-o", f"{out}/", "--size", "40x30", "--quiet"]) == 0
    files = sorted(out.iterdir())
    assert len(files) == 5
    assert np.asarray(Image.open(files[0])).shape == (30, 40, 4)


def test_render_gif_from_fba_with_fps_and_view(stream, tmp_path):
    fba = tmp_path / "x.fba"
    fapkit.write(fapkit.read(stream), fba)
    out = tmp_path / "a.gif"
    assert main(["render", str(fba), "-o", str(out), "--size", "32x24", "--fps", "50",
                 "--view", "three-quarter", "--quiet"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 10


def test_render_mp4_with_audio(stream, tmp_path):
    av = pytest.importorskip("av")
    import soundfile
    wav = tmp_path / "s.wav"
    soundfile.write(wav, np.zeros(3200, np.float32), 16000)   # 0.2 s = 5 frames at 25 fps
    out = tmp_path / "a.mp4"
    assert main(["render", str(stream), "-o", str(out), "--audio", str(wav), "--size", "32x24",
                 "--supersample", "1", "--quiet"]) == 0
    with av.open(str(out)) as c:
        assert len(c.streams.audio) == 1
        assert sum(1 for _ in c.decode(video=0)) == 5


def test_bad_arguments_are_one_line_errors(stream, tmp_path, capsys):
    assert main(["render", str(stream), "-o", str(tmp_path / "a.avi"), "--quiet"]) == 2
    assert "cannot tell the output" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "missing.fap"), "-o", str(tmp_path / "a.gif")]) == 2
    with pytest.raises(SystemExit):
        main(["render", str(stream), "-o", "a.gif", "--size", "big"])
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


def test_render_a_users_mesh_with_its_feature_points(tmp_path):
    face = pytest.importorskip("fapkit.face")
    head = face.generic_head()
    files = face.export_head(head, tmp_path / "me.obj")
    seq = FapSequence.from_tracks({"open_jaw": [0, 500]}, 25)
    fapkit.write(seq, tmp_path / "x.fap")
    out = tmp_path / "frames"
    assert main(["render", str(tmp_path / "x.fap"), "-o", f"{out}/", "--face", str(files[0]),
                 "--size", "48x40", "--supersample", "1", "--quiet"]) == 0
    a, b = (np.asarray(Image.open(p)) for p in sorted(out.iterdir()))
    assert not np.array_equal(a, b)
