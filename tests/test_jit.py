"""numba's first-run compilation: detected (compiled here, or cached on disk), and cached where a
user can write when the install's own folder is not writable.

Each case runs in a fresh interpreter on a tiny module of its own, with its own cache folders,
so that nothing depends on what this test process or an earlier run compiled."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

KERNEL = """
from numba import njit


@njit(cache=True)
def twice(x):
    return 2 * x
"""

PROBE = """
import json, sys
if {read_only}:
    # As on an install the user cannot write to: numba's test write into __pycache__ fails.
    from numba.core import caching

    def refuse(self):
        raise PermissionError(13, "read-only install", self.get_cache_path())
    caching.InTreeCacheLocator.ensure_cache_path = refuse
import kernel
from fapkit._jit import needs_compiling
before = needs_compiling(kernel)
kernel.twice(3)
print(json.dumps([before, needs_compiling(kernel)]))
"""


def _run(src: Path, cache_home: Path, read_only: bool):
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=f"{src}{os.pathsep}{ROOT}", XDG_CACHE_HOME=str(cache_home))
    out = subprocess.run([sys.executable, "-c", PROBE.format(read_only=read_only)], env=env,
                         cwd=src, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _setup(tmp_path):
    src = tmp_path / "install"
    src.mkdir()
    (src / "kernel.py").write_text(KERNEL)
    return src, tmp_path / "user-cache"


def test_first_run_compiles_and_the_next_run_finds_the_cache_beside_the_source(tmp_path):
    src, cache_home = _setup(tmp_path)
    assert _run(src, cache_home, read_only=False) == [True, False]
    assert list((src / "__pycache__").glob("kernel.twice-*.nbi"))
    assert _run(src, cache_home, read_only=False) == [False, False]


def test_a_read_only_install_caches_in_the_users_cache_folder(tmp_path):
    src, cache_home = _setup(tmp_path)
    assert _run(src, cache_home, read_only=True) == [True, False]
    assert not list(src.rglob("*.nbi"))
    assert list((cache_home / "numba").rglob("kernel.twice-*.nbi"))
    assert _run(src, cache_home, read_only=True) == [False, False]


def test_the_render_bar_says_compiling_instead_of_an_estimate(tmp_path, monkeypatch, capsys):
    import numpy as np

    import fapkit._jit
    from fapkit import FapSequence
    from fapkit.render import render_sequence

    n = 3
    seq = FapSequence(25.0, np.arange(n), np.zeros((n, 68), bool), np.zeros((n, 68), np.int32))
    for compiling in (True, False):
        monkeypatch.setattr(fapkit._jit, "needs_compiling", lambda *modules: compiling)
        render_sequence(seq, tmp_path / f"{compiling}.gif", size=(32, 32), progress=True)
        err = capsys.readouterr().err
        assert ("render: compiling (first run only)" in err) is compiling
        assert f"render: 100%" in err and f"{n}/{n}" in err
