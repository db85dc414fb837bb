"""The format registry: reader/writer pairs, chosen by content first, then by extension.

Readers and writers take a path or a file object (binary), as mido's ``MidiFile(file=)`` does.
Writes to a path go to a temporary file in the same folder that is renamed into place, so a
failed write never leaves a half-written file behind.
"""
from __future__ import annotations

import contextlib
import importlib
import io
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import UnknownFormatError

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
    """

    name: str
    extensions: tuple
    sniff: Callable
    reader: Callable
    writer: Callable
    description: str = ""


_FORMATS: dict = {}
_BUILTIN = ("fapkit.io.fap_text", "fapkit.io.fba")


def register_format(fmt: Format) -> None:
    """Add (or replace) a format in the registry."""
    _FORMATS[fmt.name] = fmt


def formats() -> tuple:
    _load_builtin()
    return tuple(_FORMATS.values())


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
    _load_builtin()
    for fmt in _FORMATS.values():
        if fmt.sniff(head):
            return fmt
    ext = Path(name).suffix.lower()
    for fmt in _FORMATS.values():
        if ext in fmt.extensions:
            return fmt
    known = ", ".join(f"{f.name} ({'/'.join(f.extensions)})" for f in _FORMATS.values())
    raise UnknownFormatError(f"{name or '<stream>'}: not a FAP stream fapkit can read (formats: {known})")


def format_for_output(name: str, format: str | None = None) -> Format:
    """The format to write: the one named, else the one whose extension ``name`` has."""
    if format:
        return get_format(format)
    _load_builtin()
    ext = Path(name).suffix.lower()
    for fmt in _FORMATS.values():
        if ext in fmt.extensions:
            return fmt
    raise UnknownFormatError(f"{name}: cannot tell the output format from the extension {ext!r}; "
                             f"use one of {', '.join(e for f in _FORMATS.values() for e in f.extensions)} "
                             "or pass format=")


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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    # mkstemp makes the file private (0600); give it the permissions an ordinary open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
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
    fmt = format_for_output(source_name(path_or_file), format)
    with atomic_output(path_or_file) as f:
        fmt.writer(seq, f, **kw)
