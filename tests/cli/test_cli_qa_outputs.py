"""QA of outputs: a write that cannot happen fails first, names the file asked for (not the
temporary file), and leaves nothing behind."""
import errno
import warnings

import numpy as np
import pytest

import fapkit
from fapkit.cli.main import main
from fapkit.errors import EncodeError, UnknownFormatError
from fapkit import _files
from fapkit.plot import plot_sequences


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("cmd", [
    ["convert", "{talk}", "{out}/nodir/x.fba"],
    ["plot", "{talk}", "-o", "{out}/nodir/x.png"],
    ["render", "{talk}", "-o", "{out}/nodir/x.gif", "--quiet"],
    ["face", "export", "-o", "{out}/nodir/x.obj"],
])
def test_output_into_missing_folder(tmp_path, talk, capsys, cmd, one_error_line):
    if cmd[0] == "face":
        pytest.importorskip("fapkit.face")
    argv = [a.format(talk=talk, out=tmp_path) for a in cmd]
    assert main(argv) == 2
    err = one_error_line()
    assert f"{tmp_path}/nodir/x." in err and "the folder" in err and "does not exist" in err


def test_output_onto_a_folder(tmp_path, talk, capsys, one_error_line):
    (tmp_path / "out.fap").mkdir()
    assert main(["convert", str(talk), str(tmp_path / "out.fap")]) == 2
    assert "out.fap: is a folder, expected a file name to write" in one_error_line()
    assert leftovers(tmp_path) == []


def test_output_under_a_file(tmp_path, talk, capsys, one_error_line):
    assert main(["convert", str(talk), f"{talk}/x.fba"]) == 2
    assert f"'{talk}' is not a folder" in one_error_line()


def test_read_only_folder_names_the_output(tmp_path, talk, capsys, monkeypatch, one_error_line):
    # Tests may run as root, for whom chmod does not stop a write: fail mkstemp as the OS would.
    def refuse(prefix="", suffix="", dir=None):
        raise PermissionError(errno.EACCES, "Permission denied", f"{dir}/{prefix}abc{suffix}")
    monkeypatch.setattr(_files.tempfile, "mkstemp", refuse)
    out = tmp_path / "ro.fba"
    assert main(["convert", str(talk), str(out)]) == 2
    err = one_error_line()
    assert err == f"fapkit: error: {out}: cannot create a file in '{tmp_path}': permission denied\n"
    assert not out.exists()


@pytest.mark.parametrize("name", ["x.jpg", "x", "x.unknown"])
def test_plot_refuses_an_extension_it_cannot_write(tmp_path, talk, capsys, name, one_error_line):
    assert main(["plot", str(talk), "-o", str(tmp_path / name)]) == 2
    assert f"{name}: cannot tell the image format from the extension" in one_error_line()
    assert not (tmp_path / name).exists()


def test_plot_api_refuses_jpg_before_drawing(tmp_path, talk):
    with pytest.raises(UnknownFormatError, match=r"use one of \.png, \.pdf, \.svg"):
        plot_sequences(fapkit.read(talk), tmp_path / "x.jpg")


def test_plot_nothing_to_plot(tmp_path, capsys, one_error_line):
    empty = tmp_path / "none.fap"
    fapkit.write(fapkit.FapSequence.empty(25), empty)
    assert main(["plot", str(empty), "-o", str(tmp_path / "x.png")]) == 2
    assert "nothing to plot: no FAP is set in any frame of" in one_error_line()
    assert not (tmp_path / "x.png").exists()
    with pytest.raises(EncodeError, match="nothing to plot"):
        plot_sequences(fapkit.FapSequence.empty(25), tmp_path / "x.png")


def test_plot_visemes_only_stream_plots_fap_1(tmp_path, capsys):
    n = 4
    mask = np.zeros((n, 68), bool)
    mask[:, 0] = True
    seq = fapkit.FapSequence(25, np.arange(n), mask, np.zeros((n, 68), np.int32),
                             np.tile([1, 2, 30, 0], (n, 1)), None, name="vis")
    path = tmp_path / "vis.fap"
    fapkit.write(seq, path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # no matplotlib "No artists with labels" warning either
        assert main(["plot", str(path), "-o", str(tmp_path / "v.png")]) == 0
    assert "(1 FAPs: 1)" in capsys.readouterr().out


def test_plot_repeated_fap_once(tmp_path, talk, capsys):
    assert main(["plot", str(talk), "--fap", "3", "--fap", "open_jaw", "-o", str(tmp_path / "x.svg")]) == 0
    assert "(1 FAPs: 3)" in capsys.readouterr().out
    assert (tmp_path / "x.svg").read_bytes().startswith(b"<?xml")


def test_plot_unnamed_streams_no_legend_warning(tmp_path):
    a = fapkit.FapSequence.from_tracks({"open_jaw": [0, 100]}, fps=25, name="")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert plot_sequences([a, a], tmp_path / "x.png") == [3]


def test_render_zero_frames_names_the_file(tmp_path, capsys, one_error_line):
    empty = tmp_path / "none.fap"
    fapkit.write(fapkit.FapSequence.empty(25), empty)
    assert main(["render", str(empty), "-o", str(tmp_path / "x.gif"), "--quiet"]) == 2
    assert f"{empty}: the stream has no frames to render" in one_error_line()


def test_video2fap_checks_outputs_before_tracking(tmp_path, capsys, one_error_line):
    pytest.importorskip("fapkit.video")
    missing = tmp_path / "never-opened.mp4"   # would fail later, if the output were not checked first
    assert main(["video2fap", str(missing), "-o", str(tmp_path / "x.xyz"), "--quiet"]) == 2
    assert "x.xyz: cannot tell the output format" in one_error_line()
    assert main(["video2fap", str(missing), "-o", str(tmp_path / "x.fap"),
                 "--side", str(tmp_path / "nodir" / "s.csv"), "--quiet"]) == 2
    assert "s.csv: cannot write: the folder" in one_error_line()


def test_check_output_leaves_good_paths_alone(tmp_path):
    _files.check_output(tmp_path / "new.fap")
    (tmp_path / "old.fap").write_text("x")
    _files.check_output(tmp_path / "old.fap")      # replacing a file is fine


def test_full_disk_names_the_output_and_leaves_nothing(tmp_path, talk, capsys, monkeypatch, one_error_line):
    from fapkit.io import fap_text

    def full(seq):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(fap_text, "encode_fap_text", full)
    out = tmp_path / "x.fap"
    assert main(["convert", str(talk), str(out)]) == 2
    assert one_error_line() == (f"fapkit: error: {out}: cannot write: no space left on device "
                                      "(nothing was written)\n")
    assert not out.exists() and leftovers(tmp_path) == []


def test_encode_error_names_the_output(tmp_path, capsys, one_error_line):
    src = tmp_path / "loud.fap"
    fapkit.write(fapkit.FapSequence.from_tracks({"open_jaw": [0, 2_000_000]}, fps=25), src)
    out = tmp_path / "loud.fba"
    assert main(["convert", str(src), str(out)]) == 2
    assert one_error_line().startswith(f"fapkit: error: {out}: FAP 3 (open_jaw) at frame 1: value 2000000")
    assert not out.exists()


def test_plot_says_when_it_leaves_faps_out(tmp_path, capsys):
    seq = fapkit.FapSequence.from_tracks({k: [0, 10 * k] for k in range(3, 17)}, fps=25)
    path = tmp_path / "many.fap"
    fapkit.write(seq, path)
    assert main(["plot", str(path), "-o", str(tmp_path / "m.png")]) == 0
    assert "(12 FAPs: 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14; 2 more used, choose with --fap)" in \
        capsys.readouterr().out


@pytest.mark.parametrize("name", ["dbg.gif", "dbg"])
def test_video2fap_debug_video_name_checked_before_tracking(tmp_path, capsys, name, one_error_line):
    pytest.importorskip("fapkit.video")
    missing = tmp_path / "never-opened.mp4"
    out = tmp_path / "x.fap"
    assert main(["video2fap", str(missing), "-o", str(out), "--debug-video", str(tmp_path / name),
                 "--quiet"]) == 2
    assert f"{name}: the debug video is H.264 in an MP4 container; name it .mp4 or .m4v or .mov" in \
        one_error_line()
    assert not out.exists()
