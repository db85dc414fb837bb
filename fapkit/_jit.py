"""fapkit's compiled loops: machine code built ahead of time when the install built it, numba's
JIT otherwise; and whether numba still has to compile (the first run's long pause).

A loop is a plain Python function decorated with ``@kernel(*argtypes)`` (numba's type of each
argument, e.g. ``@kernel("f8[:, ::1]", "i8")``). The install builds the functions of
``AOT_MODULES`` that have argument types into one extension module, ``fapkit._aot``
(``setup.py``, numba's ahead-of-time compiler ``pycc``): a call whose arguments are of exactly
those types runs that code, and the process never imports numba, whose start-up (its import,
its typing tables, loading each function from its cache: about 0.6 s) was most of a short
render's. Any other call, a kernel without types (a helper, which its callers' machine code
contains), or a tree without a fresh build (no compiler at install, a source edited since,
another CPU) goes to ``numba.njit(cache=True, nogil=True)`` of the same function, as before:
the same source either way, and the same pixels (tests/render/test_aot.py).

The JIT's machine code is cached on disk: numba writes it to ``__pycache__`` beside the source,
or, when that folder is not writable (an install owned by another user, a read-only file
system), to the user's cache folder (``$NUMBA_CACHE_DIR`` when set, else
``$XDG_CACHE_HOME/numba``, by default ``~/.cache/numba``). Only the very first run compiles; a
progress bar says so instead of showing an estimate made from that pause.

``FAPKIT_AOT=0`` in the environment turns the ahead-of-time code off (everything JIT), and so
does numba's ``NUMBA_DISABLE_JIT=1`` (everything Python, for a debugger).
"""
from __future__ import annotations

import functools
import json
import os
import sys
import zlib

#: The modules whose signed kernels the install compiles ahead of time (``setup.py``).
AOT_MODULES = ("fapkit.render.raster", "fapkit.face._kernels")
#: The extension module the install builds.
AOT_EXTENSION = "fapkit._aot"

# Argument types in numba's notation, as the kernels' decorators name them: dtype (f8 float64,
# f4 float32, i8 int64, i4 int32, u1 uint8), rank, "::1" C-contiguous (what the renderer passes),
# else any strides (a video encoder's picture planes may have padded rows).
F8_1, F8_2, F4_2, F4_3 = "f8[::1]", "f8[:, ::1]", "f4[:, ::1]", "f4[:, :, ::1]"
I8_1, I4_1, I4_2 = "i8[::1]", "i4[::1]", "i4[:, ::1]"
U1_3, PLANE = "u1[:, :, ::1]", "u1[:, :]"

# numba's names of the types a signature may use -> numpy's
_DTYPES = {"f8": "float64", "f4": "float32", "i8": "int64", "i4": "int32", "u1": "uint8",
           "b1": "bool"}


def parse_signature(signature: str):
    """``"void(f8[:, ::1], f8, ...)"`` -> one entry per argument: ``(dtype, ndim, contiguous)``
    for an array (contiguous: C order, ``::1`` last; else any strides), or the set of Python and
    numpy scalar types that numba would type as the scalar. Only what the guard can check
    exactly is accepted (numba's own parser reads the string at build time)."""
    import numpy as np
    head, sep, rest = signature.partition("(")
    if head.strip() != "void" or not sep or not rest.endswith(")"):
        raise ValueError(f"kernel signature {signature!r}: expected 'void(arg, ...)'")
    scalars = {"f8": frozenset((float, np.float64)), "i8": frozenset((int, np.int64)),
               "b1": frozenset((bool, np.bool_))}
    args, depth, cur = [], 0, ""
    for ch in rest[:-1] + ",":
        if ch == "," and depth == 0:
            args.append(cur.strip())
            cur = ""
            continue
        depth += ch == "["
        depth -= ch == "]"
        cur += ch
    spec = []
    for a in args:
        code, bracket, dims = a.partition("[")
        code = code.strip()
        if not bracket:
            if code not in scalars:
                raise ValueError(f"kernel signature {signature!r}: scalar {a!r} is not one of "
                                 f"{', '.join(scalars)}")
            spec.append(scalars[code])
            continue
        parts = [p.strip() for p in dims.rstrip("]").split(",")]
        if code not in _DTYPES or not all(p in (":", "::1") for p in parts) or \
                "::1" in parts[:-1]:
            raise ValueError(f"kernel signature {signature!r}: array {a!r} is not "
                             "dtype[:, ..., :] or dtype[:, ..., ::1]")
        spec.append((np.dtype(_DTYPES[code]), len(parts), parts[-1] == "::1"))
    return tuple(spec)


def _matches(args, spec) -> bool:
    """Whether ``args`` are exactly of the types of ``spec``: the ahead-of-time code does not
    check its arguments (an int32 array where it expects int64 would be read as garbage)."""
    if len(args) != len(spec):
        return False
    for a, s in zip(args, spec):
        if type(s) is tuple:
            # arrays: exact ndarray, dtype, rank; aligned and writeable (numba types a read-only
            # array differently), and C-contiguous when the signature says so
            if type(a) is not _ndarray or a.dtype != s[0] or a.ndim != s[1]:
                return False
            f = a.flags
            if not (f.carray if s[2] else f.behaved):
                return False
        elif type(a) not in s:
            return False
    return True


_ndarray = None          # numpy.ndarray, set when the first kernel is made
_UNSET = object()
_aot_state = None        # (module or None, reason) once looked at


def _cpu_flags():
    """The CPU's feature flags (Linux ``/proc/cpuinfo``), or None where there is none."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.partition(":")[2].split())
    except OSError:
        pass
    return None


def source_digest(path) -> str:
    """What the build records of a kernel module's source: its size and CRC-32 (an edit shows;
    zlib, unlike hashlib's OpenSSL, costs nothing to import)."""
    with open(path, "rb") as f:
        data = f.read()
    return f"{len(data)}:{zlib.crc32(data):08x}"


def aot_module():
    """(the built extension module or None, why not). Looked at once per process."""
    global _aot_state
    if _aot_state is None:
        _aot_state = _load_aot()
    return _aot_state


def _load_aot():
    if os.environ.get("FAPKIT_AOT", "1") == "0":
        return None, "FAPKIT_AOT=0"
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return None, "NUMBA_DISABLE_JIT is set: the kernels run as Python"
    try:
        import importlib
        mod = importlib.import_module(AOT_EXTENSION)
        info = json.loads(mod.build_info())
    except Exception as e:  # not built (a source tree), or a build for another numpy / Python
        return None, f"{AOT_EXTENSION} not loaded ({type(e).__name__}: {e})"
    need = set(info.get("cpu_flags") or ())
    if need:
        have = _cpu_flags()
        if have is None or not need <= have:
            # Built for the host CPU (as numba's JIT compiles): another CPU may lack an
            # instruction the code uses.
            missing = sorted(need - (have or set()))[:5]
            return None, f"{AOT_EXTENSION} was built for another CPU (missing {missing})"
    mod._fapkit_sources = info.get("sources", {})
    return mod, ""


def aot_symbol(module: str, name: str) -> str:
    """The exported name of ``module.name`` in the extension: ``render_raster__project``."""
    return module.removeprefix("fapkit.").replace(".", "_") + "__" + name


class Kernel:
    """A compiled loop (see the module's docstring). Call it like the function; ``.jit`` is
    numba's dispatcher of it, ``.py_func`` the Python function, ``.aot`` the ahead-of-time
    function or None."""

    def __init__(self, py_func, signature=None):
        global _ndarray
        if _ndarray is None:
            import numpy as np
            _ndarray = np.ndarray
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self.signature = signature
        self._spec = parse_signature(signature) if signature else None
        self._aot = _UNSET if signature else None
        self._dispatcher = None

    def __call__(self, *args, **kwargs):
        aot = self._aot
        if aot is _UNSET:
            aot = self.aot
        if aot is not None and not kwargs and _matches(args, self._spec):
            return aot(*args)
        return self.jit(*args, **kwargs)

    @property
    def aot(self):
        """The ahead-of-time function, or None (not built, stale, or no signature)."""
        if self._aot is _UNSET:
            self._aot = None
            mod, _ = aot_module()
            if mod is not None:
                path = sys.modules[self.py_func.__module__].__file__
                if mod._fapkit_sources.get(self.py_func.__module__) == source_digest(path):
                    self._aot = getattr(mod, aot_symbol(self.py_func.__module__, self.__name__),
                                        None)
        return self._aot

    @property
    def jit(self):
        """numba's ``njit(cache=True, nogil=True)`` dispatcher of the function (imports numba)."""
        if self._dispatcher is None:
            numba = _numba()
            self._dispatcher = numba.njit(cache=True, nogil=True)(self.py_func)
        return self._dispatcher

    def __repr__(self):
        return f"<fapkit kernel {self.py_func.__module__}.{self.__name__}>"


def kernel(*argtypes: str):
    """Decorator: ``@kernel("f8[:, ::1]", "i8", ...)`` (numba's notation for each argument;
    the function returns nothing) for a loop the install compiles ahead of time with those
    types, ``@kernel()`` for one left to numba's JIT (a helper that its callers' code contains,
    or a loop off the render path)."""
    signature = f"void({', '.join(argtypes)})" if argtypes else None

    def wrap(py_func):
        return Kernel(py_func, signature)
    return wrap


def _numba():
    """numba, imported, with kernels known to its typing: a kernel named in another kernel's
    body is compiled as a call to its dispatcher."""
    import numba
    if not getattr(_numba, "done", False):
        from numba.core import types
        from numba.extending import typeof_impl

        @typeof_impl.register(Kernel)
        def _typeof_kernel(val, c):
            return types.Dispatcher(val.jit)
        _numba.done = True
    return numba


def kernels(module):
    """The ``Kernel`` objects defined in ``module`` (by name)."""
    return {k: v for k, v in vars(module).items()
            if isinstance(v, Kernel) and v.py_func.__module__ == module.__name__}


def _dispatchers(module):
    if "numba" not in sys.modules:      # no numba, no dispatcher
        return []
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


def _ready(k: Kernel) -> bool:
    if k.aot is not None:
        return True
    d = k.jit
    return bool(d.signatures) or _cached(d)


def needs_compiling(*modules) -> bool:
    """True when one of ``modules`` has compiled loops and none of them is ready: built ahead of
    time, compiled in this process, or in numba's cache on disk; a first run, whose first call
    compiles for seconds to minutes.

    A module counts as ready as soon as one of its functions is: which functions a job calls
    depends on its options (markers, shading), and one function first needed later compiles in
    about a second, not minutes."""
    for m in modules:
        ks = [k for k in kernels(m).values() if k.signature]
        ds = _dispatchers(m)
        if not ks and not ds:
            continue
        if any(k.aot is not None for k in ks):
            continue
        if not any(_ready(k) for k in ks) and not any(d.signatures or _cached(d) for d in ds):
            return True
    return False


__all__ = ["AOT_MODULES", "Kernel", "aot_module", "kernel", "kernels", "needs_compiling"]
