"""The kernels built ahead of time (fapkit._aot) against numba's JIT of the same source, the
guard that keeps other argument types off the built code, and the fallback to the JIT.

Where the install built no fapkit._aot (no C compiler) the comparisons skip; the fallback and
the guard are tested either way."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fapkit import _jit
from fapkit.face import _kernels
from fapkit.render import raster

ROOT = Path(__file__).resolve().parents[2]
MODULES = (raster, _kernels)
BUILT, WHY = _jit.aot_module()[0] is not None, _jit.aot_module()[1]
needs_build = pytest.mark.skipif(not BUILT, reason=f"no ahead-of-time build: {WHY}")


def _signed():
    return [(m.__name__, name, k) for m in MODULES for name, k in _jit.kernels(m).items()
            if k.signature]


def test_every_kernel_is_a_kernel_and_the_render_kernels_have_signatures():
    for m in MODULES:
        assert not [n for n, v in vars(m).items() if type(v).__name__ == "CPUDispatcher"]
    names = {name for _, name, _ in _signed()}
    assert {"project", "vertex_normals", "shade_vertices", "rasterize", "rasterize_rows",
            "resolve", "resolve_yuv420", "rgb_to_yuv420", "draw_discs", "blend_rotate",
            "keep_in_front", "csr_matvec"} <= names
    for _, _, k in _signed():
        assert len(_jit.parse_signature(k.signature)) == k.py_func.__code__.co_argcount


@needs_build
def test_the_build_has_every_signed_kernel_and_serves_them():
    for mod, name, k in _signed():
        assert k.aot is not None, f"{mod}.{name}"


# ---------------------------------------------------------------------------- same numbers
def _record_calls(monkeypatch):
    """Every signed kernel call a render makes: (kernel, copies of its arguments, whether the
    arguments were of the signature's types)."""
    calls = []
    orig = _jit.Kernel.__call__

    def record(self, *args, **kw):
        if self.signature and len(calls) < 400:
            calls.append((self, [np.array(a) if isinstance(a, np.ndarray) else a for a in args],
                          not kw and _jit._matches(args, self._spec)))
        return orig(self, *args, **kw)
    monkeypatch.setattr(_jit.Kernel, "__call__", record)
    return calls


def _small_renders(tmp_path):
    """A head through the render paths: default (supersample 2, Phong, yuv planes), Gouraud,
    no supersampling, markers, RGBA, two threads, planes converted apart; with jaw and head
    turns (the deformation's kernels)."""
    from fapkit import FapSequence, spec
    from fapkit.render import Renderer, render_sequence
    n = 3
    mask = np.zeros((n, 68), bool)
    values = np.zeros((n, 68), np.int32)
    for name, v in (("open_jaw", 400), ("head_yaw", 20000), ("head_pitch", 9000),
                    ("stretch_l_cornerlip", -300), ("stretch_r_cornerlip", -300)):
        i = spec.fap(name).index
        mask[:, i] = True
        values[:, i] = np.arange(n) * v // (n - 1)
    seq = FapSequence(25.0, np.arange(n), mask, values)
    points = (np.arange(0, 2000, 100), np.full((20, 3), 1 / 3))
    kw = dict(progress=False)
    render_sequence(seq, tmp_path / "a.mp4", size=(64, 48), **kw)
    render_sequence(seq, tmp_path / "b.gif", size=(64, 48), shading="gouraud", supersample=1, **kw)
    render_sequence(seq, tmp_path / "c", size=(48, 64), background=None, extra_points=points, **kw)
    render_sequence(seq, tmp_path / "d.gif", renderer=Renderer(64, 48, threads=2), **kw)
    # no supersampling into an encoder's planes (padded rows at this width)
    render_sequence(seq, tmp_path / "e.mp4", size=(70, 48), supersample=1, **kw)


@needs_build
def test_the_built_kernels_give_the_jits_numbers(tmp_path, monkeypatch):
    calls = _record_calls(monkeypatch)
    _small_renders(tmp_path)
    monkeypatch.undo()
    # every call of these render paths is served by the build (none needs numba)
    assert [k.__name__ for k, _, served in calls if not served] == []
    seen = set()
    for k, args, _ in calls:
        seen.add(k.__name__)
        a_args = [np.array(a) if isinstance(a, np.ndarray) else a for a in args]
        j_args = [np.array(a) if isinstance(a, np.ndarray) else a for a in args]
        k.aot(*a_args)
        k.jit(*j_args)
        for x, y in zip(a_args, j_args):
            if isinstance(x, np.ndarray):
                # bit for bit (NaN payloads included: compare the bytes)
                assert x.tobytes() == y.tobytes(), k.__name__
    assert {"project", "vertex_normals", "shade_vertices", "rasterize", "rasterize_rows",
            "resolve", "resolve_yuv420", "rgb_to_yuv420", "draw_discs", "blend_rotate",
            "keep_in_front", "csr_matvec"} <= seen


def test_csr_matvec_gives_scipys_numbers():
    import scipy.sparse as sp
    rng = np.random.default_rng(3)
    m = sp.random(300, 68, density=0.1, random_state=4, format="csr")
    m.data = rng.normal(size=m.nnz) * 1e3
    x = rng.normal(size=68) * 1e2
    y = np.empty(300)
    _kernels.csr_matvec(m.indptr, m.indices, m.data, x, y)
    # scipy's CSR and, the indices sorted, CSC products: the same sums in the same order
    assert (m @ x).tobytes() == y.tobytes()
    assert (m.tocsc() @ x).tobytes() == y.tobytes()


# ---------------------------------------------------------------------------- the guard
def _project_args():
    v = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    return [v, np.eye(3), np.array([0.0, 0.0, -10.0]), 100.0, 100.0, 32.0, 24.0,
            np.empty((2, 2)), np.empty(2)]


def test_the_guard_passes_exactly_the_signatures_types():
    spec = raster.project._spec
    args = _project_args()
    assert _jit._matches(args, spec)
    assert _jit._matches([np.float64(a) if isinstance(a, float) else a for a in args], spec)
    bad = {
        "float32 array": (0, args[0].astype(np.float32)),
        "int for a float": (3, 100),
        "strided": (0, np.zeros((2, 6))[:, ::2]),
        "rank": (2, np.zeros((1, 3))),
        "read-only": (7, np.empty((2, 2))),
        "subclass": (0, args[0].view(type("Sub", (np.ndarray,), {}))),
        "big-endian": (0, args[0].astype(">f8")),
    }
    for why, (i, a) in bad.items():
        if why == "read-only":
            a.flags.writeable = False
        b = list(args)
        b[i] = a
        assert not _jit._matches(b, spec), why
    assert not _jit._matches(args[:-1], spec)
    # an int64 scalar where a bool is asked, a bool where an int64 is asked
    assert not _jit._matches([True], _jit.parse_signature("void(i8)"))
    assert not _jit._matches([1], _jit.parse_signature("void(b1)"))
    assert _jit._matches([np.int64(1), False], _jit.parse_signature("void(i8, b1)"))


def test_strided_planes_are_in_the_signature():
    # an encoder's picture rows may be padded: the planes are any-strides arrays
    rgb = np.random.default_rng(0).integers(0, 256, (4, 6, 3), dtype=np.uint8)
    base = np.zeros((4, 8), np.uint8)
    y, u, v = base[:, :6], np.zeros((2, 4), np.uint8)[:, :3], np.zeros((2, 4), np.uint8)[:, :3]
    assert _jit._matches([rgb, y, u, v], raster.rgb_to_yuv420._spec)


def test_other_types_go_to_the_jit_with_its_answer():
    v = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    want = v.copy()
    _kernels.blend_rotate.jit(want, np.array([1]), np.array([1.0]), np.eye(3), np.zeros(3))
    got = v.copy()
    # int32 indices: the built code would read them as int64; the guard sends them to the JIT
    _kernels.blend_rotate(got, np.array([1], np.int32), np.array([1.0]), np.eye(3), np.zeros(3))
    assert got.tobytes() == want.tobytes()
    got = v.copy()
    _kernels.blend_rotate(v=got, idx=np.array([1]), w=np.array([1.0]), M=np.eye(3),
                          pivot=np.zeros(3))
    assert got.tobytes() == want.tobytes()


# ---------------------------------------------------------------------------- the fallback
@needs_build
def test_an_edited_source_is_not_served_by_the_build(monkeypatch):
    mod, _ = _jit.aot_module()
    monkeypatch.setitem(mod._fapkit_sources, raster.__name__, "0:00000000")
    fresh = _jit.Kernel(raster.project.py_func, raster.project.signature)
    assert fresh.aot is None
    out = np.empty((2, 2)), np.empty(2)
    args = _project_args()
    fresh(*args[:7], *out)
    raster.project.jit(*args)
    assert out[0].tobytes() == args[7].tobytes() and out[1].tobytes() == args[8].tobytes()


@needs_build
def test_a_build_for_another_cpu_is_not_loaded(monkeypatch):
    monkeypatch.setattr(_jit, "_aot_state", None)
    monkeypatch.setattr(_jit, "_cpu_flags", lambda: {"fpu"})
    mod, why = _jit.aot_module()
    assert mod is None and "another CPU" in why


PROBE = """
import json, sys
from fapkit import FapSequence, _jit
from fapkit.render import raster, render_sequence
import numpy as np
n = 2
seq = FapSequence(25.0, np.arange(n), np.zeros((n, 68), bool), np.zeros((n, 68), np.int32))
render_sequence(seq, sys.argv[1], size=(64, 48), progress=False)
print(json.dumps({"numba": "numba" in sys.modules, "scipy": "scipy" in sys.modules,
                  "compiling": _jit.needs_compiling(raster), "aot": _jit.aot_module()[1]}))
"""


def _probe(tmp_path, name, **env):
    out = tmp_path / f"{name}.mp4"
    e = dict(os.environ, PYTHONPATH=str(ROOT), **env)
    res = subprocess.run([sys.executable, "-P", "-c", PROBE, str(out)], env=e, check=True,
                         capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1]), out.read_bytes()


def test_without_the_build_the_jit_renders_the_same_video(tmp_path):
    jit, jit_mp4 = _probe(tmp_path, "jit", FAPKIT_AOT="0")
    assert jit["numba"] and jit["aot"] == "FAPKIT_AOT=0" and not jit["compiling"]
    if BUILT:
        aot, aot_mp4 = _probe(tmp_path, "aot")
        # the render path's start-up: neither numba nor scipy is imported
        assert aot == {"numba": False, "scipy": False, "compiling": False, "aot": ""}
        assert aot_mp4 == jit_mp4
