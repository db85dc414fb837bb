"""Readers and writers, one module per format, behind one registry (``fapkit.read``/``write``,
``registry.open_writer`` for streaming).

``io`` imports none of ``face``, ``render``, ``speech``, ``video`` (DESIGN.md).
"""
import importlib

__all__ = ["Format", "detect_format", "formats", "get_format", "open_writer", "read",
           "register_format", "write"]


def __getattr__(name):
    # The registry needs numpy (FapSequence); load it on first use, so that the ``fapkit``
    # command's parser, which names ``fapkit.io`` only in its commands, does not.
    if name in __all__ or name == "registry":
        registry = importlib.import_module(f"{__name__}.registry")
        value = registry if name == "registry" else getattr(registry, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__) | {"registry"})
