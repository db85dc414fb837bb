"""The one build step pyproject.toml cannot declare: fapkit's compiled loops ahead of time.

``fapkit._aot`` is the render path's kernels compiled by numba's ``pycc`` (fapkit/_aot_build.py;
about 15 s at install), so that ``fapkit render`` starts without importing numba. When it cannot
be built (no C compiler or Python headers, a numba without ``pycc``) the install goes on without
it and says so: the same kernels then run through numba's JIT, as in a source checkout.
"""
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent


class BuildKernels(build_ext):
    def build_extension(self, ext):
        if ext.name != "fapkit._aot":
            return super().build_extension(ext)
        out = Path(self.get_ext_fullpath(ext.name))
        try:
            sys.path.insert(0, str(ROOT))
            from fapkit._aot_build import build
            out.parent.mkdir(parents=True, exist_ok=True)
            build(out.parent, out.name)
        except Exception as e:  # noqa: BLE001 - any failure: the JIT does the work instead
            why = (str(e).strip().splitlines() or [""])[0]
            print(f"fapkit: the ahead-of-time kernels were not built ({type(e).__name__}: {why}); "
                  "fapkit will compile them with numba's JIT on first use instead",
                  file=sys.stderr)
            out.unlink(missing_ok=True)
        finally:
            sys.path.remove(str(ROOT))

    def get_outputs(self):
        # A kernel build that failed has no file: list only what exists (wheel and editable
        # installs copy the outputs).
        return [p for p in super().get_outputs() if Path(p).exists()]


setup(ext_modules=[Extension("fapkit._aot", sources=[])], cmdclass={"build_ext": BuildKernels})
