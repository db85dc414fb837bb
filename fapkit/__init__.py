"""fapkit: MPEG-4 facial animation toolkit.

FAP streams (``FapSequence``), the standard's tables (``fapkit.spec``), text ``.fap`` and binary
``.fba`` codecs (``fapkit.read``/``fapkit.write``), validation, a head model and software
renderer, and producers of streams from speech and from marker video.
"""
from . import spec
from .errors import FapkitError, FapkitWarning
from .fapu import FapuValues
from .io import read, write
from .stream import FapFrame, FapSequence

__version__ = "0.1.0"
# Imported eagerly so that the name ``fapkit.validate`` stays the function, not the module.
from .validate import Finding, validate  # noqa: E402


__all__ = ["FapFrame", "FapSequence", "FapkitError", "FapkitWarning", "FapuValues", "read",
           "spec", "validate", "Finding", "write", "__version__"]
