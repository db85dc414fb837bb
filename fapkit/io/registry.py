"""The format registry: reader/writer pairs, chosen by content first, then by extension.

Readers and writers take a path or a file object (binary), as mido's ``MidiFile(file=)`` does.
Writes to a path are atomic (``fapkit._files``, where the file plumbing lives).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .._files import atomic_output, open_source, peek, source_name
# io/fba.py imports OutputWriter (and the three above) from here until its split into a
# package lands; new code imports them from fapkit._files.
from .._files import OutputWriter  # noqa: F401
from ..errors import EncodeError, UnknownFormatError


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
