"""Optional dependencies: imported inside the function that needs them (DESIGN.md)."""
from __future__ import annotations

import importlib

from .errors import MissingDependencyError


def import_optional(module: str, extra: str, purpose: str, package: str | None = None):
    """Import ``module`` or raise MissingDependencyError naming the pip extra that brings it.

    ``package`` is the name to install when it differs from the module (``av`` for PyAV is the
    same; ``PIL`` is ``Pillow``).
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependencyError(package or module, extra, purpose) from None
