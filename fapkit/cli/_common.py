"""Helpers shared by the subcommands: reading with captured warnings, JSON output."""
from __future__ import annotations

import json
import sys
import warnings

from .. import io as fio
from ..errors import FapkitWarning


def read_with_warnings(path, **kw):
    """Read a stream; return ``(seq, format name, [warning messages])``.

    The warnings are collected rather than printed, so a command can show them in its report.
    """
    with fio.registry.open_source(path) as f0:
        head, f = fio.registry.peek(f0)
        fmt = fio.detect_format(head, str(path))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FapkitWarning)
            seq = fmt.reader(f, source=str(path), **kw)
    messages = [str(w.message) for w in caught if issubclass(w.category, FapkitWarning)]
    for w in caught:  # anything else goes on as usual
        if not issubclass(w.category, FapkitWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return seq, fmt.name, messages


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, default=_json_default)
    sys.stdout.write("\n")


def _json_default(o):
    import numpy as np
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
