"""SIGTERM and SIGHUP unwind like Ctrl-C: no temporary file or frame survives (issue 12 item 6)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fapkit
import fapkit.io
from fapkit.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[2]


def leftovers(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_signal_in_a_write_removes_the_temporary_file(tmp_path, talk, monkeypatch, capsys,
                                                        signum, status):
    out = tmp_path / "out.fap"
    out.write_text("old")
    real_write = fapkit.io.write

    def write_then_signal(seq, path, *a, **kw):
        from fapkit._files import atomic_output
        with atomic_output(path) as f:
            f.write(b"partial")
            assert leftovers(tmp_path)                 # the temporary file exists ...
            # (without main's handler the signal would end the test run itself)
            assert signal.getsignal(signum) not in (signal.SIG_DFL, signal.SIG_IGN, None)
            os.kill(os.getpid(), signum)               # ... when the signal comes
            time.sleep(5)                              # (the handler raises before this ends)
        return real_write(seq, path, *a, **kw)

    monkeypatch.setattr(fapkit.io, "write", write_then_signal)
    before = signal.getsignal(signum)
    assert cli_main.main(["convert", str(talk), str(out), "--format", "fap"]) == status
    assert capsys.readouterr().err == "fapkit: terminated\n"
    assert out.read_text() == "old" and leftovers(tmp_path) == []
    assert signal.getsignal(signum) == before          # main put the handler back


def _long_stream(tmp_path):
    t = np.arange(3000)
    seq = fapkit.FapSequence.from_tracks({"open_jaw": 400 + 300 * np.sin(t / 4)}, fps=25)
    path = tmp_path / "long.fap"
    fapkit.write(seq, path)
    return path


@pytest.mark.parametrize("output", ["out.gif", "frames"])
def test_sigterm_during_a_render_leaves_nothing_behind(tmp_path, output):
    src = _long_stream(tmp_path)
    target = tmp_path / output
    if output.endswith(".gif"):
        target.write_bytes(b"old gif")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "fapkit.cli.main", "render", str(src), "-o",
                             str(target), "--size", "32x24", "--supersample", "1", "--quiet"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        # Wait until the render has started writing (its temporary file or folder exists).
        while not leftovers(tmp_path) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        if output == "frames":                          # and has written a few frames
            while (time.monotonic() < deadline and proc.poll() is None
                   and not any(next(iter((tmp_path / n).iterdir()), None) for n in
                               leftovers(tmp_path))):
                time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert err.decode().strip().endswith("fapkit: terminated")
    assert leftovers(tmp_path) == []
    if output.endswith(".gif"):
        assert target.read_bytes() == b"old gif"
    else:
        assert not target.exists()


def test_an_interrupted_png_folder_render_leaves_no_frames(tmp_path):
    from fapkit.render.writers import PngFolderWriter
    img = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(KeyboardInterrupt):
        with PngFolderWriter(tmp_path / "new") as w:
            w.write(img)
            w.write(img)
            raise KeyboardInterrupt
    assert not (tmp_path / "new").exists() and leftovers(tmp_path) == []
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "notes.txt").write_text("mine")
    with pytest.raises(RuntimeError):
        with PngFolderWriter(tmp_path / "old") as w:
            w.write(img)
            raise RuntimeError("stop")
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["notes.txt"]
    with PngFolderWriter(tmp_path / "old") as w:
        w.write(img)
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["frame_000000.png",
                                                                   "notes.txt"]
    assert leftovers(tmp_path) == []


def test_a_swallowed_signal_still_stops_the_commit(tmp_path, monkeypatch):
    # numba's cache notifier (a ctypes callback) prints and drops the handler's exception; the
    # flag the handler sets stops the next commit and the render loop instead.
    from fapkit import _files
    from fapkit.errors import Terminated
    out = tmp_path / "x.fap"
    out.write_text("old")
    f = _files.AtomicFile(out)
    f.file.write(b"new")
    monkeypatch.setattr(_files, "terminated_by", signal.SIGTERM)
    with pytest.raises(Terminated):
        f.commit()
    assert out.read_text() == "old" and leftovers(tmp_path) == []
    from fapkit.render.writers import PngFolderWriter
    w = PngFolderWriter(tmp_path / "frames")
    with pytest.raises(Terminated):
        w.close()
    assert not (tmp_path / "frames").exists() and leftovers(tmp_path) == []
