"""What a FAP stream file holds: format, frame rate, frames, duration, the FAPs it uses with
their min/max, the warnings reading it gave and, for a format that can describe its encoding
(the bitstream's planes and quantisers), that description. ``fapkit info`` prints it.
"""
from __future__ import annotations

import os
import warnings

from . import spec
from .errors import FapkitWarning
from .io import registry


def read_noting_warnings(path_or_file, *, describe: bool = False, **kw):
    """Read a stream as ``registry.read_described`` does, collecting fapkit's warnings instead
    of showing them: ``(FapSequence, Format, [warning messages], facts)``.

    Warnings of other classes (numpy's, say) go on as usual. ``facts`` is the format's
    description of the encoding when ``describe`` is true and the format has one, else None.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FapkitWarning)
        seq, fmt, facts = registry.read_described(path_or_file, describe=describe, **kw)
    messages = [str(w.message) for w in caught if issubclass(w.category, FapkitWarning)]
    for w in caught:  # anything else goes on as usual
        if not issubclass(w.category, FapkitWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return seq, fmt, messages, facts


def summarise(seq, fmt: str, warnings_: list, path=None, bitstream=None) -> dict:
    """The summary of a stream, as a dict (JSON-ready; numbers are Python ints and floats).

    Parameters
    ----------
    seq : FapSequence
    fmt : str, the format's name ("fap", "fba")
    warnings_ : list of str, the warnings reading it gave
    path : str or None, the file it came from
    bitstream : dict or None, the format's description of the encoding (``Format.inspect``);
        when it is not given for a ``path`` in a format that has one, the file is read again
        to get it.

    Returns
    -------
    dict
        file, format, name, fps, frames, first_frame, last_frame, duration_s, faps (one dict per
        FAP used: fap, name, unit, frames, and min/max for a low-level FAP or the selected
        visemes/expressions for a high-level one), warnings and, when known, bitstream.
    """
    faps = []
    for k in seq.faps_used():
        f = spec.fap(k)
        col = seq.mask[:, f.index]
        entry = {"fap": k, "name": f.name, "unit": f.unit or None, "frames": int(col.sum())}
        if not f.is_high_level:
            vals = seq.values[col, f.index]
            entry.update(min=int(vals.min()), max=int(vals.max()))
        else:
            arr = seq.viseme if k == 1 else seq.expression
            used = sorted({int(v) for v in arr[col, 0]} | {int(v) for v in arr[col, 2 if k == 2 else 1]})
            entry["selected"] = used
        faps.append(entry)
    fn = seq.frame_numbers
    info = {"file": str(path) if path else None, "format": fmt, "name": seq.name, "fps": seq.fps,
            "frames": len(seq), "first_frame": int(fn[0]) if len(fn) else None,
            "last_frame": int(fn[-1]) if len(fn) else None, "duration_s": round(seq.duration, 6),
            "faps": faps, "warnings": warnings_}
    if bitstream is not None:
        info["bitstream"] = bitstream
    elif path is not None and registry.get_format(fmt).inspect is not None:
        # Reading again gives the warnings the first read gave, already in ``warnings_``;
        # shown twice they would look like two problems.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FapkitWarning)
            info["bitstream"] = registry.read_described(path, fmt, describe=True)[2]
    return info


def describe_file(path_or_file) -> dict:
    """``summarise`` of a stream file from one read of it (the file may be a pipe:
    ``cat x.fba | fapkit info /dev/stdin``); the format is detected from the content."""
    seq, fmt, messages, facts = read_noting_warnings(path_or_file, describe=True)
    path = path_or_file if isinstance(path_or_file, (str, os.PathLike)) else None
    return summarise(seq, fmt.name, messages, path, bitstream=facts)


__all__ = ["describe_file", "read_noting_warnings", "summarise"]
