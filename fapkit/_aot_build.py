"""Build ``fapkit._aot``: the signed kernels of ``fapkit._jit.AOT_MODULES`` compiled ahead of
time by numba's ``numba.pycc`` into an extension module that imports without numba.

``setup.py`` runs this at install (``pip install .`` or ``pip install -e .``); in a source tree
``python -m fapkit._aot_build`` builds the module in place. A build that cannot happen (numba
without ``pycc``, no C compiler or Python headers) leaves the JIT to do the work, as before.

Needs numba and numpy only: the kernel modules are loaded without their packages' ``__init__``
(which import the head model, scipy and the rest, absent from pip's isolated build environment).
"""
from __future__ import annotations

import importlib.util
import json
import os
import sys
import types
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def _load_kernel_modules():
    """{module name: module} for ``AOT_MODULES``, imported from this source tree with empty
    stand-ins for their parent packages."""
    saved = {k: v for k, v in sys.modules.items() if k == "fapkit" or k.startswith("fapkit.")}
    try:
        for k in saved:
            del sys.modules[k]
        root = types.ModuleType("fapkit")
        root.__path__ = [str(PACKAGE)]
        sys.modules["fapkit"] = root
        spec = importlib.util.spec_from_file_location("fapkit._jit", PACKAGE / "_jit.py")
        jit = importlib.util.module_from_spec(spec)
        sys.modules["fapkit._jit"] = jit
        spec.loader.exec_module(jit)
        mods = {}
        for name in jit.AOT_MODULES:
            parts = name.split(".")
            for i in range(2, len(parts)):
                pkg = ".".join(parts[:i])
                if pkg not in sys.modules:
                    m = types.ModuleType(pkg)
                    m.__path__ = [str(PACKAGE.joinpath(*parts[1:i]))]
                    sys.modules[pkg] = m
            path = PACKAGE.joinpath(*parts[1:-1], parts[-1] + ".py")
            spec = importlib.util.spec_from_file_location(name, path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod
            spec.loader.exec_module(mod)
            mods[name] = mod
        return jit, mods
    finally:
        for k in [k for k in sys.modules if k == "fapkit" or k.startswith("fapkit.")]:
            del sys.modules[k]
        sys.modules.update(saved)


def _cpu_flags():
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return sorted(set(line.partition(":")[2].split()))
    except OSError:
        pass
    return None


def build(output_dir: str | os.PathLike, output_file: str | None = None, verbose=False) -> Path:
    """Compile the extension into ``output_dir`` (file name: this Python's extension name of
    ``_aot``, or ``output_file``); returns its path. Raises when numba or the C toolchain
    cannot."""
    from numba.pycc import CC
    import numba.pycc.compiler as pycc_compiler

    jit, mods = _load_kernel_modules()
    jit._numba()     # kernels called by kernels are typed as numba dispatchers
    cc = CC("_aot", source_module=__name__)
    cc.output_dir = str(output_dir)
    if output_file:
        cc.output_file = output_file
    cc.verbose = verbose
    # numba's JIT compiles for this CPU; so does the build (it runs on the machine it installs
    # on). The loader checks that the CPU it runs on has the features this one has.
    flags = _cpu_flags()
    cc.target_cpu = "host" if flags else ""
    sources = {}
    for name, mod in mods.items():
        sources[name] = jit.source_digest(mod.__file__)
        for attr, k in jit.kernels(mod).items():
            if k.signature:
                cc.export(jit.aot_symbol(name, attr), k.signature)(k.py_func)
    info = json.dumps({"sources": sources, "cpu_flags": flags if cc.target_cpu else None,
                       "numba": __import__("numba").__version__})
    ns = {}
    exec(f"def build_info():\n    return {info!r}\n", ns)
    cc.export("build_info", "unicode_type()")(ns["build_info"])

    # The kernels release the GIL as the JIT's nogil=True does (the renderer's bands run in
    # threads): pycc has no option for it, so its compile flags get numba's own flag.
    base = pycc_compiler.Flags

    class Flags(base):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.release_gil = True

    pycc_compiler.Flags = Flags
    try:
        cc.compile()
    finally:
        pycc_compiler.Flags = base
    return Path(cc.output_dir) / cc.output_file


def main(argv=None):
    out = build(PACKAGE)
    print(f"built {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
