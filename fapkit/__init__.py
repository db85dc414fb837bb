"""fapkit: MPEG-4 facial animation toolkit.

FAP streams (``FapSequence``), the standard's tables (``fapkit.spec``), text ``.fap`` and binary
``.fba`` codecs (``fapkit.read``/``fapkit.write``), validation, a head model and software
renderer, and producers of streams from speech and from marker video.
"""
import importlib
import types

from .errors import FapkitError, FapkitWarning

__version__ = "0.1.0"

# The names below load on first use (PEP 562), so that ``import fapkit`` and the ``fapkit``
# command's parser do not pay for numpy: ``fapkit --help`` stays a few times ``python -c pass``.
#: public name -> (module, attribute in it; None: the module itself)
_LAZY = {
    "FapFrame": ("fapkit.stream", "FapFrame"),
    "FapSequence": ("fapkit.stream", "FapSequence"),
    "FapuValues": ("fapkit.fapu", "FapuValues"),
    "Finding": ("fapkit.validate", "Finding"),
    "read": ("fapkit.io.registry", "read"),
    "write": ("fapkit.io.registry", "write"),
    "validate": ("fapkit.validate", "validate"),
}
#: Submodules ``import fapkit`` used to load eagerly: still reachable as attributes.
_SUBMODULES = ("spec", "stream", "fapu", "io", "validate", "_files", "_tables")


def __getattr__(name):
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))


class _Package(types.ModuleType):
    # Importing the submodule ``fapkit.validate`` binds it as this package's attribute; the
    # name stays the function ``validate`` (as ``from fapkit import validate`` has always given).
    def __setattr__(self, name, value):
        if name == "validate" and isinstance(value, types.ModuleType):
            value = value.validate
        super().__setattr__(name, value)


import sys as _sys  # noqa: E402

_sys.modules[__name__].__class__ = _Package
del _sys

__all__ = ["FapFrame", "FapSequence", "FapkitError", "FapkitWarning", "FapuValues", "read",
           "spec", "validate", "Finding", "write", "__version__"]
