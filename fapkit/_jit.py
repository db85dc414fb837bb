"""Whether numba still has to compile a module's functions (the first run's long pause).

fapkit's compiled loops are ``@njit(cache=True)``: numba writes the machine code to
``__pycache__`` beside the source, or, when that folder is not writable (an install owned by
another user, a read-only file system), to the user's cache folder (``$NUMBA_CACHE_DIR`` when
set, else ``$XDG_CACHE_HOME/numba``, by default ``~/.cache/numba``). Only the very first run
compiles; a progress bar says so instead of showing an estimate made from that pause.
"""
from __future__ import annotations


def _dispatchers(module):
    from numba.core.dispatcher import Dispatcher
    return [v for v in vars(module).values() if isinstance(v, Dispatcher)]


def _cached(dispatcher) -> bool:
    """A fresh on-disk cache index (this numba version, this source) lists compiled code."""
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(cache, "_cache_file", None)
    if index is None:
        return False
    try:
        return bool(index._load_index())   # numba's own test: version and source stamp
    except Exception:  # an unreadable or foreign index: numba would recompile too
        return False


def needs_compiling(*modules) -> bool:
    """True when one of ``modules`` has numba functions and none of them is compiled in this
    process or in numba's cache on disk: a first run, whose first call compiles for seconds to
    minutes.

    A module counts as ready as soon as one of its functions is: which functions a job calls
    depends on its options (markers, shading), and one function first needed later compiles in
    about a second, not minutes."""
    return any(ds and not any(d.signatures or _cached(d) for d in ds)
               for ds in (_dispatchers(m) for m in modules))


__all__ = ["needs_compiling"]
