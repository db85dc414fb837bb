"""Readers and writers, one module per format, behind one registry (``fapkit.read``/``write``).

``io`` imports none of ``face``, ``render``, ``speech``, ``video`` (DESIGN.md).
"""
from .registry import (Format, atomic_output, detect_format, formats, get_format, read,
                       register_format, write)

__all__ = ["Format", "atomic_output", "detect_format", "formats", "get_format", "read",
           "register_format", "write"]
