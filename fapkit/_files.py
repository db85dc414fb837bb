"""File plumbing every layer may use: atomic output files, output checks, path-or-file input.

This is the ground floor (it imports only the standard library and ``fapkit.errors``), so that
face, speech, video, render and plot write files without importing the codec registry.

Writes to a path go to a temporary file in the same folder that is renamed into place, so a
failed write never leaves a half-written file behind. Readers and writers take a path or a
file object, as mido's ``MidiFile(file=)`` does.
"""
from __future__ import annotations

import contextlib
import errno
import io
import os
import tempfile
from pathlib import Path

__all__ = ["AtomicFile", "open_output", "atomic_output", "check_output", "open_source", "peek",
           "source_name", "OutputWriter", "SNIFF_BYTES"]

#: How many leading bytes a sniffer sees.
SNIFF_BYTES = 4096

#: errno values of a failed write (rather than of something the block was reading).
_WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EIO,
                 getattr(errno, "EDQUOT", errno.ENOSPC)}


def source_name(path_or_file) -> str:
    """The name to use in messages for a path, bytes or file object."""
    if isinstance(path_or_file, (bytes, bytearray, memoryview)):
        return "<bytes>"
    if isinstance(path_or_file, (str, os.PathLike)):
        return str(path_or_file)
    return str(getattr(path_or_file, "name", "<stream>"))


@contextlib.contextmanager
def open_source(path_or_file):
    """Yield a binary file object for a path, bytes, or an open file (text or binary)."""
    if isinstance(path_or_file, (bytes, bytearray, memoryview)):
        yield io.BytesIO(bytes(path_or_file))
    elif isinstance(path_or_file, (str, os.PathLike)):
        with open(path_or_file, "rb") as f:
            yield f
    elif isinstance(path_or_file, io.TextIOBase):
        yield io.BytesIO(path_or_file.read().encode("utf-8"))
    else:
        yield path_or_file


def peek(f, n: int = SNIFF_BYTES) -> tuple:
    """Read the first ``n`` bytes and give back ``(head, f)`` where ``f`` still starts at 0."""
    if f.seekable():
        pos = f.tell()
        head = f.read(n)
        f.seek(pos)
        return head, f
    head = f.read(n)
    return head, _Prepend(head, f)


class _Prepend(io.RawIOBase):
    """A non-seekable stream with some already-read bytes put back in front."""

    def __init__(self, head: bytes, rest):
        self._head, self._rest = head, rest

    def readable(self):
        return True

    def readinto(self, b):
        if self._head:
            n = min(len(b), len(self._head))
            b[:n], self._head = self._head[:n], self._head[n:]
            return n
        data = self._rest.read(len(b))
        b[:len(data)] = data
        return len(data)


def check_output(path) -> None:
    """Raise the ``OSError`` a write to ``path`` would meet, before any work is done: the
    path is a folder, or its folder does not exist or is not a folder. The error names
    ``path`` (``exc.filename``), so a command can report it before spending time on output
    that could not be written."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file name to write", str(path))
    parent = path.parent
    if not parent.exists():
        raise FileNotFoundError(errno.ENOENT, f"cannot write: the folder {str(parent)!r} does not "
                                "exist", str(path))
    if not parent.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"cannot write: {str(parent)!r} is not a folder",
                                 str(path))


def _name_the_output(exc: OSError, path: Path) -> OSError:
    """The error to raise for a failed write to ``path``: a full disk says only "No space left
    on device", so say which file did not fit; any other error as it is."""
    if exc.filename is None and exc.errno in _WRITE_ERRNOS:
        return type(exc)(exc.errno, f"cannot write: {(exc.strerror or '').lower()} (nothing "
                         "was written)", str(path))
    return exc


class AtomicFile:
    """An output file that appears at ``path`` only when it is complete.

    The bytes go to a temporary file in the target's folder (``.file``); ``commit()`` renames it
    into place, ``discard()`` removes it. As a context manager it commits when the block ends
    normally and discards when it raises.

    Parameters
    ----------
    path : str or path-like, the file to write (checked with ``check_output`` first)
    mode : str, the mode of the open file (``"wb"`` or ``"w"``)

    Raises
    ------
    OSError naming ``path`` (not the temporary file) when the file cannot be created, and when a
    write, the commit or the block fails for lack of space or a read-only disk.
    """

    def __init__(self, path, mode: str = "wb"):
        self.path = Path(path)
        check_output(self.path)
        try:
            fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp",
                                             dir=self.path.parent or ".")
        except OSError as exc:
            # Name the file asked for, not the temporary file nobody asked for.
            raise type(exc)(exc.errno, f"cannot create a file in {str(self.path.parent)!r}: "
                            f"{(exc.strerror or '').lower()}", str(self.path)) from None
        # mkstemp makes the file private (0600); give it the permissions an ordinary open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self._tmp, 0o666 & ~umask)
        self.file = os.fdopen(fd, mode)
        self.done = False

    def commit(self) -> None:
        """Close the temporary file and rename it into place (once; later calls do nothing)."""
        if self.done:
            return
        self.done = True
        try:
            self.file.close()
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._remove()
            named = _name_the_output(exc, self.path)
            if named is exc:
                raise
            raise named from exc
        except BaseException:
            self._remove()
            raise

    def discard(self) -> None:
        """Close and remove the temporary file; nothing appears at ``path``. Never raises."""
        if self.done:
            return
        self.done = True
        with contextlib.suppress(Exception):
            self.file.close()
        self._remove()

    def _remove(self) -> None:
        with contextlib.suppress(OSError):
            os.unlink(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
            return False
        self.discard()
        if isinstance(exc, OSError):
            named = _name_the_output(exc, self.path)
            if named is not exc:
                raise named from exc
        return False


class _CallerFile:
    """``open_output`` for a file object the caller owns: nothing is closed or renamed.

    A text file asked for binary output gets a buffer whose bytes are decoded (UTF-8) into it on
    commit, so binary writers can write to ``sys.stdout`` or a ``StringIO``.
    """

    def __init__(self, target, mode: str = "wb"):
        self._target = target
        self._decode = isinstance(target, io.TextIOBase) and "b" in mode
        self.file = io.BytesIO() if self._decode else target
        self.done = False

    def commit(self) -> None:
        if self.done:
            return
        self.done = True
        if self._decode:
            self._target.write(self.file.getvalue().decode("utf-8"))
        flush = getattr(self._target, "flush", None)
        if flush is not None and not getattr(self._target, "closed", False):
            flush()

    def discard(self) -> None:
        self.done = True

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False


def open_output(path_or_file, mode: str = "wb"):
    """An output with ``.file``, ``.commit()`` and ``.discard()`` for a path or a file object.

    For a path: an ``AtomicFile``. For a file object: ``.file`` is that object (or, for a text
    file and a binary ``mode``, a buffer decoded into it on commit); ``commit()`` flushes it and
    ``discard()`` leaves it open (the caller owns it). Both are context managers (commit on
    success, discard on exception).
    """
    if isinstance(path_or_file, (str, os.PathLike)):
        return AtomicFile(path_or_file, mode)
    return _CallerFile(path_or_file, mode)


@contextlib.contextmanager
def atomic_output(path_or_file, mode: str = "wb"):
    """Yield a file to write to: ``open_output`` as a ``with`` block. For a path, a temporary
    file in the same folder, renamed into place only when the block ends without an exception
    (otherwise removed)."""
    with open_output(path_or_file, mode) as out:
        yield out.file


class OutputWriter:
    """Base of writers that produce their output bit by bit (streaming encoders, video files).

    Used as a context manager, a writer is closed (output finished and, for a path, renamed
    into place) when the block ends normally and aborted (nothing left behind) when it raises.
    Subclasses implement ``close``; ``abort`` by default only marks the writer done.
    """

    def close(self) -> None:  # pragma: no cover - every subclass has its own
        raise NotImplementedError

    def abort(self) -> None:
        """Give up without finishing the output."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False
