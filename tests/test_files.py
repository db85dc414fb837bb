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
