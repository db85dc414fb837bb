"""Readers and writers, one module per format, behind one registry (``fapkit.read``/``write``,
``registry.open_writer`` for streaming).

``io`` imports none of ``face``, ``render``, ``speech``, ``video`` (DESIGN.md).
"""
from .registry import (Format, detect_format, formats, get_format, open_writer, read,
                       register_format, write)

__all__ = ["Format", "detect_format", "formats", "get_format", "open_writer", "read",
           "register_format", "write"]
