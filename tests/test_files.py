"""fapkit._files: the atomic output file, outputs to a caller's file object, sniffing."""
import errno
import io

import pytest

from fapkit import _files


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_atomic_file_appears_only_on_commit(tmp_path):
    out = tmp_path / "x.bin"
    f = _files.AtomicFile(out)
    f.file.write(b"abc")
    assert not out.exists() and len(leftovers(tmp_path)) == 1
    f.commit()
    assert out.read_bytes() == b"abc" and leftovers(tmp_path) == []
    f.commit()                                  # a second commit does nothing
    f.discard()                                 # nor does a discard after it
    assert out.read_bytes() == b"abc"


def test_atomic_file_discard_leaves_the_old_file(tmp_path):
    out = tmp_path / "x.bin"
    out.write_bytes(b"old")
    f = _files.AtomicFile(out)
    f.file.write(b"new")
    f.discard()
    assert out.read_bytes() == b"old" and leftovers(tmp_path) == []


def test_atomic_file_context_commits_or_discards(tmp_path):
    with _files.AtomicFile(tmp_path / "a.txt", "w") as f:
        f.file.write("text")
    assert (tmp_path / "a.txt").read_text() == "text"
    with pytest.raises(RuntimeError, match="half-way"):
        with _files.AtomicFile(tmp_path / "b.txt", "w") as f:
            f.file.write("part")
            raise RuntimeError("half-way")
    assert not (tmp_path / "b.txt").exists() and leftovers(tmp_path) == []


def test_atomic_file_names_the_output_of_a_full_disk(tmp_path):
    out = tmp_path / "full.bin"
    with pytest.raises(OSError, match="cannot write: no space left") as info:
        with _files.AtomicFile(out):
            raise OSError(errno.ENOSPC, "No space left on device")
    assert info.value.filename == str(out) and leftovers(tmp_path) == []


def test_atomic_file_checks_the_output_first(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        _files.AtomicFile(tmp_path / "nodir" / "x.bin")


def test_open_output_on_a_caller_file_leaves_it_open():
    buf = io.BytesIO()
    with _files.open_output(buf) as out:
        out.file.write(b"abc")
    assert not buf.closed and buf.getvalue() == b"abc"
    out = _files.open_output(buf)
    out.discard()
    assert not buf.closed


def test_open_output_decodes_binary_output_into_a_text_file():
    text = io.StringIO()
    out = _files.open_output(text)
    out.file.write("é\n".encode())
    assert text.getvalue() == ""
    out.commit()
    assert text.getvalue() == "é\n"
    text2 = io.StringIO()
    with pytest.raises(RuntimeError):
        with _files.atomic_output(text2) as f:
            f.write(b"partial")
            raise RuntimeError("stop")
    assert text2.getvalue() == ""


def test_peek_keeps_non_seekable_streams_whole():
    class OneWay(io.RawIOBase):
        def __init__(self, data):
            self._b = io.BytesIO(data)

        def readable(self):
            return True

        def seekable(self):
            return False

        def readinto(self, b):
            chunk = self._b.read(len(b))
            b[:len(chunk)] = chunk
            return len(chunk)

    head, f = _files.peek(OneWay(b"0123456789"), 4)
    assert head == b"0123" and f.read() == b"0123456789"


# ------------------------------------------------------------ devices, FIFOs and links (issue 12)

def test_a_symlink_is_followed_and_its_target_replaced_in_its_folder(tmp_path):
    real_dir = tmp_path / "real"
    real_dir.mkdir()
    real = real_dir / "x.fap"
    real.write_bytes(b"old")
    link = tmp_path / "link.fap"
    link.symlink_to(real)
    with _files.atomic_output(link) as f:
        f.write(b"new")
    assert link.is_symlink() and real.read_bytes() == b"new"
    assert leftovers(tmp_path) == [] and leftovers(real_dir) == []


def test_a_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.fap"
    link.symlink_to(tmp_path / "later.fap")
    with _files.atomic_output(link) as f:
        f.write(b"x")
    assert link.is_symlink() and (tmp_path / "later.fap").read_bytes() == b"x"


def test_a_fifo_is_written_in_place(tmp_path):
    import os
    import threading
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()))
    reader.start()
    with _files.atomic_output(fifo) as f:
        f.write(b"through the pipe")
    reader.join(10)
    assert got == [b"through the pipe"]
    assert fifo.is_fifo() and leftovers(tmp_path) == []


def device(tmp_path, name, minor):
    """A character device node in ``tmp_path`` (1, minor: 3 = null, 7 = full), so that a
    regression replaces a node of the test's own and never the real ``/dev`` ones."""
    import os
    import stat
    path = tmp_path / name
    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
    except OSError:
        pytest.skip("cannot make a device node here")
    return path


def test_a_character_device_stays_a_device(tmp_path):
    import os
    import stat
    dev = device(tmp_path, "null", 3)
    _files.check_output(dev)
    with _files.atomic_output(dev) as f:
        f.write(b"gone")
    with _files.atomic_output(dev, "w") as f:
        f.write("gone")
    assert stat.S_ISCHR(os.stat(dev).st_mode) and leftovers(tmp_path) == []


def test_a_full_device_reports_no_space_left(tmp_path):
    import os
    import stat
    full = device(tmp_path, "full", 7)
    with pytest.raises(OSError, match="cannot write: no space left on device:") as info:
        with _files.atomic_output(full) as f:
            f.write(b"x" * 100)
    assert info.value.filename == str(full)
    assert stat.S_ISCHR(os.stat(full).st_mode) and leftovers(tmp_path) == []


def test_a_socket_is_refused_with_one_line(tmp_path):
    import os
    import socket
    path = tmp_path / "s.sock"
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(path))
        with pytest.raises(OSError, match="is a socket, not a regular file") as info:
            _files.check_output(path)
        assert info.value.filename == str(path)
        with pytest.raises(OSError, match="is a socket"):
            _files.AtomicFile(path)
        assert os.path.exists(path) and not path.is_file()
    finally:
        sock.close()


def test_a_failed_rename_names_the_target_not_the_temporary_file(tmp_path, monkeypatch):
    import os
    out = tmp_path / "x.fba"

    def busy(src, dst):
        raise OSError(errno.EBUSY, "Device or resource busy", src, dst)
    monkeypatch.setattr(os, "replace", busy)
    with pytest.raises(OSError) as info:
        with _files.atomic_output(out) as f:
            f.write(b"x")
    assert info.value.filename == str(out) and info.value.filename2 is None
    assert ".tmp" not in str(info.value) and leftovers(tmp_path) == []


def test_convert_onto_a_full_device_is_one_line_and_a_link_keeps_pointing(tmp_path, capsys):
    import os
    import stat

    import fapkit
    from fapkit.cli.main import main
    seq = fapkit.FapSequence.from_tracks({"open_jaw": [1, 2, 3]}, fps=25)
    src = tmp_path / "in.fap"
    fapkit.write(seq, src)
    full = device(tmp_path, "full.fap", 7)
    assert main(["convert", str(src), str(full)]) == 2
    assert capsys.readouterr().err == (f"fapkit: error: {full}: cannot write: no space left on "
                                       "device\n")
    assert stat.S_ISCHR(os.stat(full).st_mode)
    os.unlink(full)
    (tmp_path / "sub").mkdir()
    link = tmp_path / "out.fap"
    link.symlink_to(tmp_path / "sub" / "real.fap")
    assert main(["convert", str(src), str(link)]) == 0
    assert link.is_symlink() and (tmp_path / "sub" / "real.fap").read_bytes() == src.read_bytes()
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "sub") == []
