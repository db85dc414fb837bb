"""The format registry: reader/writer pairs, chosen by content first, then by extension.

Readers and writers take a path or a file object (binary), as mido's ``MidiFile(file=)`` does.
Writes to a path go to a temporary file in the same folder that is renamed into place, so a
failed write never leaves a half-written file behind.
"""
from __future__ import annotations

import contextlib
import errno
import importlib
import io
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import EncodeError, UnknownFormatError

#: How many leading bytes a sniffer sees.
SNIFF_BYTES = 4096


@dataclass(frozen=True)
class Format:
    """A registered format.

    name : short name ("fap", "fba")
    extensions : lower-case extensions with the dot (".fap",)
    sniff : callable(head: bytes) -> bool, True when the bytes look like this format
    reader : callable(fileobj, *, source: str, **kw) -> FapSequence (fileobj is binary)
    writer : callable(seq, fileobj, **kw) -> None (fileobj is binary)
    description : one line for ``--help`` and ``fapkit info``
    inspect : optional callable(fileobj, *, source: str) -> (FapSequence, dict): read, and also
        describe how the stream is encoded (``fapkit info``), in one pass over the input (which
        may be a pipe that cannot be read twice)
    """

    name: str
    extensions: tuple
    sniff: Callable
    reader: Callable
    writer: Callable
    description: str = ""
    inspect: Callable | None = None


_FORMATS: dict = {}
#: Files fapkit knows but that are not FAP streams: (sniff, what it is), so that reading one
#: says what it is and where it belongs instead of only "not a FAP stream".
_NOT_STREAMS: list = []
#: Modules that register on import: the two codecs, and fdp for the face files it knows.
_BUILTIN = ("fapkit.io.fap_text", "fapkit.io.fba", "fapkit.io.fdp")


def register_format(fmt: Format) -> None:
    """Add (or replace) a format in the registry."""
    _FORMATS[fmt.name] = fmt


def register_not_a_stream(sniff: Callable, what: str) -> None:
    """Name a kind of file that is not a FAP stream. ``sniff(head: bytes) -> bool`` as for a
    Format; ``what`` completes "FILE: ..." in the error ``detect_format`` raises for it."""
    _NOT_STREAMS.append((sniff, what))


def _media_kind(head: bytes):
    if head[:4] == b"RIFF" and head[8:12] == b"WAVE":
        return "WAV audio"
    if head[4:8] == b"ftyp":
        return "an MP4/MOV video"
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        return "a PNG image"
    if head[:6] in (b"GIF87a", b"GIF89a"):
        return "a GIF image"
    return None


register_not_a_stream(lambda head: _media_kind(head) is not None, "")


def formats() -> tuple:
    """The registered formats: the built-in ones in the order of ``_BUILTIN`` (whichever module
    happened to be imported first), then the others in the order they were registered."""
    _load_builtin()
    rank = {m: i for i, m in enumerate(_BUILTIN)}
    return tuple(sorted(_FORMATS.values(),
                        key=lambda f: rank.get(getattr(f.reader, "__module__", ""), len(rank))))


def get_format(name: str) -> Format:
    _load_builtin()
    try:
        return _FORMATS[name]
    except KeyError:
        raise UnknownFormatError(f"unknown format {name!r}: one of {', '.join(_FORMATS)}") from None


def _load_builtin() -> None:
    # The built-in codecs register themselves on import; importing here (not at module load)
    # keeps the registry free of import cycles.
    for module in _BUILTIN:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:  # a codec that fails to import for another reason is a bug
                raise


def source_name(path_or_file) -> str:
    """The name to use in messages for a path, bytes or file object."""
    if isinstance(path_or_file, (bytes, bytearray, memoryview)):
        return "<bytes>"
    if isinstance(path_or_file, (str, os.PathLike)):
        return str(path_or_file)
    return str(getattr(path_or_file, "name", "<stream>"))


def detect_format(head: bytes, name: str = "") -> Format:
    """The format of some leading bytes: by content, then by the extension of ``name``."""
    known_formats = formats()
    for fmt in known_formats:
        if fmt.sniff(head):
            return fmt
    ext = Path(name).suffix.lower()
    for fmt in known_formats:
        if ext in fmt.extensions:
            return fmt
    known = ", ".join(f"{f.name} ({'/'.join(f.extensions)})" for f in known_formats)
    for sniff, what in _NOT_STREAMS:
        if sniff(head):
            what = what or f"this is {_media_kind(head)}, not a FAP stream"
            raise UnknownFormatError(f"{name or '<stream>'}: {what} (FAP stream formats: {known})")
    if not head:
        raise UnknownFormatError(f"{name or '<stream>'}: the file is empty, expected a FAP stream "
                                 f"({known})")
    raise UnknownFormatError(f"{name or '<stream>'}: not a FAP stream fapkit can read (formats: {known})")


def format_for_output(name: str, format: str | None = None) -> Format:
    """The format to write: the one named, else the one whose extension ``name`` has."""
    if format:
        return get_format(format)
    ext = Path(name).suffix.lower()
    for fmt in formats():
        if ext in fmt.extensions:
            return fmt
    raise UnknownFormatError(f"{name}: cannot tell the output format from the extension {ext!r}; "
                             f"use one of {', '.join(e for f in formats() for e in f.extensions)} "
                             "or name the format explicitly")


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


#: errno values of a failed write (rather than of something the block was reading).
_WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EIO,
                 getattr(errno, "EDQUOT", errno.ENOSPC)}


@contextlib.contextmanager
def atomic_output(path_or_file, mode: str = "wb"):
    """Yield a file to write to. For a path: a temporary file in the same folder, renamed into
    place only when the block ends without an exception (otherwise removed)."""
    if not isinstance(path_or_file, (str, os.PathLike)):
        if isinstance(path_or_file, io.TextIOBase) and "b" in mode:
            buf = io.BytesIO()
            yield buf
            path_or_file.write(buf.getvalue().decode("utf-8"))
        else:
            yield path_or_file
        return
    path = Path(path_or_file)
    check_output(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    except OSError as exc:
        # Name the file asked for, not the temporary file nobody asked for.
        raise type(exc)(exc.errno, f"cannot create a file in {str(path.parent)!r}: "
                        f"{(exc.strerror or '').lower()}", str(path)) from None
    # mkstemp makes the file private (0600); give it the permissions an ordinary open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if exc.filename is None and exc.errno in _WRITE_ERRNOS:
            # A full disk says only "No space left on device": say which file did not fit.
            raise type(exc)(exc.errno, f"cannot write: {(exc.strerror or '').lower()} (nothing "
                            "was written)", str(path)) from exc
        raise
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def read(path_or_file, format: str | None = None, **kw):
    """Read a FAP stream from a path or file object; the format is detected by content, then
    by extension, unless ``format`` names it. Returns a FapSequence."""
    with open_source(path_or_file) as f0:
        name = source_name(path_or_file)
        if format:
            fmt = get_format(format)
            f = f0
        else:
            head, f = peek(f0)
            fmt = detect_format(head, name)
        return fmt.reader(f, source=name, **kw)


def write(seq, path_or_file, format: str | None = None, **kw) -> None:
    """Write a FapSequence to a path (atomically) or a file object. The format comes from
    ``format`` or the path's extension (``.fap`` text, ``.fba`` binary)."""
    name = source_name(path_or_file)
    fmt = format_for_output(name, format)
    try:
        with atomic_output(path_or_file) as f:
            fmt.writer(seq, f, **kw)
    except EncodeError as exc:
        # The encoders name FAP, frame and value; the file being written is known only here.
        if str(exc).startswith(f"{name}: "):
            raise
        try:
            named = type(exc)(f"{name}: {exc}")
        except TypeError:   # a subclass with its own constructor: leave it as it is
            raise exc from None
        raise named from exc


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

