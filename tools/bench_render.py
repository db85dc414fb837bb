#!/usr/bin/env python
"""Rendering speed: fapkit's rasterizer against moderngl on Mesa llvmpipe, side by side.

Frames per second at 352x288 (CIF, the paper's resolution) and 640x480 for the generic head
(``fapkit.face.generic_head``; a head-sized ellipsoid of similar triangle count stands in when the
head model is not available), with deformation and rasterization timed apart:

* ``deform``: ``head.deform(values)`` for random FAP values (the head model's code)
* ``fapkit draw``: ``Renderer.draw`` = projection, vertex normals, Gouraud lighting,
  rasterization, RGBA resolve; on 1 thread and on 2 threads (two horizontal bands)
* ``llvmpipe``: moderngl on EGL + Mesa llvmpipe drawing the same mesh with the same camera and
  lighting (Gouraud, one directional light + ambient, back-face culling, depth test) and
  reading the RGBA pixels back; "upload" also sends new vertex positions and normals every
  frame (as an animation must), "static" does not. LP_NUM_THREADS=1 and the driver's default.
* ``end to end``: deform + draw at CIF on one core, the real-time target (>= 100 frames/s).
* ``pipeline`` (``--pipeline``): the whole of ``fapkit render talk.fap -o talk.mp4`` (default
  quality: supersample 2, Phong, H.264) on one core, for this tree and a ``--baseline`` git
  revision side by side: ``render_sequence`` with the time per stage (read, deform, draw,
  resolve, composite = flattening RGBA for the encoder or converting to its pixel format,
  encode, other) in frames from a warm
  start, and the command itself, start-up included, as a multiple of real time (and whether
  the kernels ran ahead of time, from fapkit._aot, or through numba's JIT). The baseline
  tree is a ``git archive`` copy in a temporary folder; both run in turn, ``--repeats`` times,
  best run counts. The MP4s of both trees are compared (byte-identical, or the largest and
  mean difference of the decoded frames; the encoder can turn a 1-level change of its input
  into a different choice for a block, so ``--rgb-views`` also compares the RGB frames both
  trees hand the encoder).

Every configuration runs in its own worker process (fapkit 1 thread with NUMBA/OMP/BLAS
threads = 1; fapkit 2 threads; llvmpipe with LP_NUM_THREADS=1; llvmpipe default), started once.
The timed blocks of ``--frames`` frames are then run in turn, one block per worker per round,
for ``--repeats`` rounds, and each figure is the best block: on a machine shared with other jobs a
block can only be slowed down, and interleaving spreads bursts of load over both renderers. The
two renderers' images are compared too (mean absolute difference, 8-bit levels) to show that
they draw the same picture.

Needs for the comparison (benchmark only, not a fapkit dependency):
    apt-get install -y libegl1 libgl1-mesa-dri && pip install moderngl

    python tools/bench_render.py [--frames 100] [--repeats 5] [--no-gl]
    python tools/bench_render.py --pipeline [--baseline HEAD~1] [--fap talk.fap] [--cpu 0]
                                 [--rgb-views [VIEW ...]]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIZES = ("352x288", "640x480")
BACKGROUND = (0.8, 0.84, 0.88)


# ---------------------------------------------------------------------------------------- scene

def load_scene(seed=0):
    """The head (or a stand-in), K deformed vertex sets, and a description string."""
    rng = np.random.default_rng(seed)
    try:
        from fapkit.face import generic_head
        head = generic_head()
        label = f"generic head ({len(head.vertices)} vertices, {len(head.faces)} triangles)"
    except ImportError:
        head = StandIn()
        label = (f"stand-in ellipsoid ({len(head.vertices)} vertices, {len(head.faces)} triangles; "
                 "fapkit.face.generic_head not available)")
    values = random_values(rng, 10)
    return head, values, label


def random_values(rng, k):
    """k random FAP vectors (68,) within a third of each FAP's typical range, float64 FAPU."""
    from fapkit import spec
    lo = spec.bound_column("typical_min").astype(np.float64)
    hi = spec.bound_column("typical_max").astype(np.float64)
    v = rng.uniform(lo / 3, hi / 3, (k, 68))
    v[:, :2] = 0
    return v


class StandIn:
    """A head-sized ellipsoid (230 x 160 x 190 mm, ~14k triangles) with a toy linear deformation
    (a dense basis, like eq. 5's T for every vertex), used only when the head model is missing."""

    def __init__(self):
        import trimesh
        m = trimesh.creation.uv_sphere(radius=1.0, count=[60, 120])
        self.vertices = np.asarray(m.vertices) * [80.0, 115.0, 95.0]
        self.faces = np.asarray(m.faces, np.int32)
        y = self.vertices[:, 1]
        self.colors = np.tile(np.float32([0.85, 0.66, 0.55]), (len(y), 1))
        self.colors[(y < -30) & (y > -40) & (self.vertices[:, 2] > 50)] = [0.6, 0.25, 0.25]
        self.uv = self.texture = None
        from fapkit import spec
        rng = np.random.default_rng(1)
        # About 1 mm of motion per FAP at its typical extreme, for ~30 % of the FAPs.
        typical = np.maximum(np.abs(spec.bound_column("typical_min")),
                             np.abs(spec.bound_column("typical_max"))).astype(np.float64)
        scale = np.where(typical > 0, 1.0 / np.maximum(typical, 1), 0.0)
        self._basis = rng.normal(0, 1, (len(y) * 3, 68)) * scale * (rng.random((1, 68)) < 0.3)

    def deform(self, values, viseme=None, expression=None):
        return self.vertices + (self._basis @ np.asarray(values, np.float64)).reshape(-1, 3)


def block_fps(fn, frames):
    t = time.perf_counter()
    for i in range(frames):
        fn(i)
    return frames / (time.perf_counter() - t)


def camera_dict(c):
    return {"w": c.width, "h": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
            "R": np.asarray(c.R).tolist(), "t": np.asarray(c.t).tolist()}


def wh(size):
    w, h = size.split("x")
    return int(w), int(h)


# ---------------------------------------------------------------------------------------- workers
# A worker sets itself up, answers "ready <json>", then for each line "<task> <frames>" times one
# block and answers the frames per second; "image <size> <path>" saves a picture; "quit" ends.

def fapkit_worker(threads, out_dir):
    from fapkit.render import Renderer
    head, values, label = load_scene()
    verts = [head.deform(v) for v in values]
    renderers = {}
    for size in SIZES:
        w, h = wh(size)
        r = Renderer(w, h, view="front", threads=threads, background=BACKGROUND)
        r.fit(head.vertices)
        r.draw(verts[0], head.faces, head.colors)  # compile / warm up
        renderers[size] = r
    head.deform(values[0])
    tasks = {f"draw:{s}": (lambda r: lambda i: r.draw(verts[i % len(verts)], head.faces,
                                                        head.colors))(renderers[s]) for s in SIZES}
    tasks["deform"] = lambda i: head.deform(values[i % len(values)])
    cif = renderers[SIZES[0]]
    tasks["end_to_end"] = lambda i: cif.draw(head.deform(values[i % len(values)]), head.faces,
                                             head.colors)
    cams = {s: camera_dict(r.camera) for s, r in renderers.items()}
    np.savez(Path(out_dir) / "scene.npz", faces=head.faces, colors=head.colors,
             verts=np.stack(verts), normals=np.stack([model_normals(v, head.faces) for v in verts]))
    serve(tasks, {"label": label, "cameras": cams},
          lambda size, path: np.save(path, renderers[size].draw(verts[0], head.faces, head.colors)))


def model_normals(v, faces):
    from fapkit.render import raster
    n = np.empty((len(v), 3), np.float32)
    raster.vertex_normals(np.ascontiguousarray(v), np.ascontiguousarray(faces, np.int32), np.eye(3), n,
                          np.empty((len(v), 3)))
    return n


def serve(tasks, info, save_image):
    print("ready " + json.dumps(info), flush=True)
    for line in sys.stdin:
        parts = line.split()
        if not parts or parts[0] == "quit":
            break
        if parts[0] == "image":
            save_image(parts[1], parts[2])
            print("ok", flush=True)
        else:
            print(json.dumps(block_fps(tasks[parts[0]], int(parts[1]))), flush=True)


VERTEX_SHADER = """
#version 330
uniform mat4 mvp;        // model -> clip, from the pinhole camera (eq. 6)
uniform mat3 rot;        // model -> camera rotation, for the normals
uniform vec3 light;      // towards the light, camera coordinates
uniform float ambient;
uniform float diffuse;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
out vec3 v_color;
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    float lam = max(dot(normalize(rot * in_normal), light), 0.0);
    v_color = in_color * (ambient + diffuse * lam);   // Gouraud, as fapkit's renderer
}
"""
FRAGMENT_SHADER = """
#version 330
in vec3 v_color;
out vec4 f_color;
void main() { f_color = vec4(clamp(v_color, 0.0, 1.0), 1.0); }
"""


def gl_matrix(cam, near, far):
    """Model -> clip matrix reproducing u = cx + fx x/d, v = cy - fy y/d (d = -z, eq. 6)."""
    W, H = cam["w"], cam["h"]
    fx, fy, cx, cy = cam["fx"], cam["fy"], cam["cx"], cam["cy"]
    # NDC x = 2 (u + 0.5) / W - 1, NDC y = 1 - 2 (v + 0.5) / H (rows go down, NDC y goes up).
    P = np.zeros((4, 4))
    P[0, 0] = 2 * fx / W
    P[0, 2] = -((2 * cx + 1) / W - 1)
    P[1, 1] = 2 * fy / H
    P[1, 2] = -(1 - (2 * cy + 1) / H)
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    M = np.eye(4)
    M[:3, :3] = np.asarray(cam["R"])
    M[:3, 3] = np.asarray(cam["t"])
    return P @ M


def gl_worker(job_path):
    """Runs in its own process (LP_NUM_THREADS must be set before the driver loads)."""
    import moderngl
    from fapkit.render.renderer import DEFAULT_LIGHT
    job = json.loads(Path(job_path).read_text())
    data = np.load(job["scene"])
    faces = data["faces"].astype(np.int32)
    verts = data["verts"].astype(np.float32)      # (K, V, 3) deformed frames, model units
    normals = data["normals"].astype(np.float32)  # (K, V, 3) their model-space normals
    ctx = moderngl.create_context(standalone=True, backend="egl")
    prog = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
    vbo_pos = ctx.buffer(verts[0].tobytes())
    vbo_nrm = ctx.buffer(normals[0].tobytes())
    vbo_col = ctx.buffer(data["colors"].astype(np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(vbo_pos, "3f", "in_pos"), (vbo_nrm, "3f", "in_normal"),
                                  (vbo_col, "3f", "in_color")], index_buffer=ctx.buffer(faces.tobytes()))
    light = np.asarray(DEFAULT_LIGHT, float)
    prog["light"].value = tuple(light / np.linalg.norm(light))
    prog["ambient"].value = 0.35     # fapkit's Renderer defaults
    prog["diffuse"].value = 0.65
    ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
    fbos, mvps = {}, {}
    for size, cam in job["cameras"].items():
        w, h = cam["w"], cam["h"]
        d = -(np.asarray(cam["R"]) @ verts[0].T.astype(np.float64) + np.asarray(cam["t"])[:, None])[2]
        mvps[size] = gl_matrix(cam, max(1e-3, d.min() * 0.5), d.max() * 2.0)
        fbos[size] = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4)],
                                     depth_attachment=ctx.depth_renderbuffer((w, h)))

    def draw(size, i, upload):
        if upload:
            k = i % len(verts)
            vbo_pos.write(verts[k].tobytes())
            vbo_nrm.write(normals[k].tobytes())
        fbo = fbos[size]
        fbo.use()
        prog["mvp"].write(mvps[size].T.astype("f4").tobytes())  # column-major
        prog["rot"].write(np.asarray(job["cameras"][size]["R"]).T.astype("f4").tobytes())
        fbo.clear(*BACKGROUND, 1.0, depth=1.0)
        vao.render(moderngl.TRIANGLES)
        return fbo.read(components=4)

    tasks = {}
    for size in SIZES:
        for upload in (False, True):
            tasks[f"{'upload' if upload else 'static'}:{size}"] = (
                lambda s, u: lambda i: draw(s, i, u))(size, upload)
    for t in tasks.values():
        t(0)

    def save(size, path):
        vbo_pos.write(verts[0].tobytes())
        vbo_nrm.write(normals[0].tobytes())
        h = job["cameras"][size]["h"]
        img = np.frombuffer(draw(size, 0, False), np.uint8).reshape(h, -1, 4)[::-1]
        np.save(path, img)

    serve(tasks, {"renderer": ctx.info.get("GL_RENDERER", "?")}, save)


class Worker:
    def __init__(self, args, env_threads=None, lp_threads=None):
        env = dict(os.environ)
        if env_threads is not None:
            for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                env[var] = str(env_threads)
        if lp_threads is not None:
            env["LP_NUM_THREADS"] = str(lp_threads)
        self.p = subprocess.Popen([sys.executable, __file__] + args, env=env, text=True,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        line = self.p.stdout.readline()
        if not line.startswith("ready "):
            self.p.kill()
            err = self.p.stderr.read().strip().splitlines()
            raise RuntimeError(err[-1] if err else "worker failed to start")
        self.info = json.loads(line[6:])

    def ask(self, text):
        self.p.stdin.write(text + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().strip()

    def close(self):
        with contextlib_suppress():
            self.p.stdin.write("quit\n")
            self.p.stdin.close()
        self.p.wait(timeout=30)


def contextlib_suppress():
    import contextlib
    return contextlib.suppress(OSError, ValueError)


# ---------------------------------------------------------------------------------------- main

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100, help="frames per timed block")
    ap.add_argument("--repeats", type=int, default=5, help="rounds of blocks (the best block counts)")
    ap.add_argument("--no-gl", action="store_true", help="skip the moderngl comparison")
    ap.add_argument("--pipeline", action="store_true",
                    help="time the whole fapkit render pipeline instead (see above)")
    ap.add_argument("--baseline", metavar="GITREF",
                    help="with --pipeline: also run this git revision's fapkit, side by side")
    ap.add_argument("--fap", help="with --pipeline: the stream (default: the bundled speech "
                    "sample through fapkit speech2fap)")
    ap.add_argument("--sizes", nargs="+", default=["640x480", "352x288"], metavar="WxH",
                    help="with --pipeline: image sizes")
    ap.add_argument("--view", default="three-quarter", help="with --pipeline: camera view")
    ap.add_argument("--cpu", type=int, default=0,
                    help="with --pipeline: the one CPU to pin to (taskset; -1 = no pinning)")
    ap.add_argument("--rgb-views", nargs="*", metavar="VIEW",
                    help="with --pipeline --baseline: also compare the RGB frames both trees hand "
                         "the encoder (every 8th frame, at each size, for these views; no VIEW: "
                         "front, three-quarter, profile)")
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.pipeline:
        if args.cpu is not None and args.cpu < 0:
            args.cpu = None
        return pipeline(args)
    if args.worker:
        kind, arg = args.worker
        if kind == "gl":
            gl_worker(arg)
        else:
            fapkit_worker(int(kind), arg)
        return 0

    tmp = tempfile.TemporaryDirectory()
    workers = {"fapkit1": Worker(["--worker", "1", tmp.name], env_threads=1),
               "fapkit2": Worker(["--worker", "2", tmp.name], env_threads=2)}
    info = workers["fapkit1"].info
    gl_renderer = None
    if not args.no_gl:
        job = Path(tmp.name) / "job.json"
        job.write_text(json.dumps({"scene": str(Path(tmp.name) / "scene.npz"), "cameras": info["cameras"]}))
        for name, lp in (("gl1", 1), ("gldefault", None)):
            try:
                workers[name] = Worker(["--worker", "gl", str(job)], lp_threads=lp)
                gl_renderer = workers[name].info["renderer"]
            except Exception as exc:  # noqa: BLE001 - report and go on without the comparison
                print(f"moderngl (LP_NUM_THREADS={lp or 'default'}) unavailable: {exc}")
    tasks = {"fapkit1": [f"draw:{s}" for s in SIZES] + ["deform", "end_to_end"],
             "fapkit2": [f"draw:{s}" for s in SIZES] + ["end_to_end"],
             "gl1": [f"upload:{s}" for s in SIZES],
             "gldefault": [f"{m}:{s}" for s in SIZES for m in ("upload", "static")]}
    best = {}
    for _ in range(args.repeats):
        for name, w in workers.items():
            for task in tasks[name]:
                fps = float(w.ask(f"{task} {args.frames}"))
                best[(name, task)] = max(best.get((name, task), 0.0), fps)
    diffs = {}
    if "gl1" in workers:
        for s in SIZES:
            a, b = Path(tmp.name) / f"f_{s}.npy", Path(tmp.name) / f"g_{s}.npy"
            workers["fapkit1"].ask(f"image {s} {a}")
            workers["gl1"].ask(f"image {s} {b}")
            diffs[s] = float(np.abs(np.load(a)[..., :3].astype(int) - np.load(b)[..., :3].astype(int)).mean())
    for w in workers.values():
        w.close()

    print(f"scene: {info['label']}; {os.cpu_count()} CPUs; best of {args.repeats} interleaved "
          f"blocks of {args.frames} frames")
    if gl_renderer:
        print(f"OpenGL: {gl_renderer}")
    g = lambda name, task: best.get((name, task))  # noqa: E731

    def col(x):
        return f"{x:9.1f}" if x else f"{'-':>9}"

    def ratio(a, b):
        return f"{a / b:7.2f}" if a and b else f"{'-':>7}"

    print()
    print(f"{'size':>8} | {'fapkit':>9} {'fapkit':>9} | {'llvmpipe':>9} {'llvmpipe':>9} {'llvmpipe':>9} | "
          f"{'ratio':>7} {'ratio':>7} | {'diff':>5}")
    print(f"{'':>8} | {'1 thread':>9} {'2 threads':>9} | {'1t upload':>9} {'upload':>9} {'static':>9} | "
          f"{'1t/1t':>7} {'best':>7} | {'lvls':>5}")
    for s in SIZES:
        f1, f2 = g("fapkit1", f"draw:{s}"), g("fapkit2", f"draw:{s}")
        l1, lu, ls = g("gl1", f"upload:{s}"), g("gldefault", f"upload:{s}"), g("gldefault", f"static:{s}")
        lbest = max([x for x in (l1, lu, ls) if x] or [0])
        diff = f"{diffs[s]:5.2f}" if s in diffs else f"{'-':>5}"
        print(f"{s:>8} | {col(f1)} {col(f2)} | {col(l1)} {col(lu)} {col(ls)} | {ratio(f1, l1)} "
              f"{ratio(max(f1, f2 or 0), lbest)} | {diff}")
    print()
    print(f"deform ({info['label'].split(' (')[0]}) on one core: {g('fapkit1', 'deform'):.1f} frames/s")
    print(f"end to end (deform + draw) at 352x288 on one core: {g('fapkit1', 'end_to_end'):.1f} "
          f"frames/s (target >= 100); with 2 render threads: {g('fapkit2', 'end_to_end'):.1f}")
    print("llvmpipe columns without '1t' use the driver's default thread count (one per CPU). "
          "ratio 1t/1t = fapkit 1 thread / llvmpipe 1 thread with upload; best = fastest fapkit / "
          "fastest llvmpipe (any column). diff = mean |fapkit - llvmpipe| over the image, 8-bit levels.")
    return 0


# ---------------------------------------------------------------------------------------- pipeline
# One run of the real pipeline in a fresh interpreter whose fapkit comes from PYTHONPATH (this
# tree or the baseline copy). Stages are timed by wrapping the functions each stage calls, by
# name, where the tree has them (a stage a tree does not have counts 0). Stage times are CPU
# time of the process (on one core that is the time the stage would take on an unshared core;
# on a machine shared with other jobs wall time measures the other jobs too).

STAGE_PROBE = r"""
import json, sys, time
t_start = time.process_time()
fap, out, size, view = sys.argv[1:5]
import fapkit
from fapkit import _mp4
from fapkit.cli.main import main
from fapkit.face.model import HeadModel
from fapkit.render import raster, sequence
T = {}
def timed(name, fn):
    def wrapper(*a, **kw):
        t = time.process_time()
        try:
            return fn(*a, **kw)
        finally:
            T[name] = T.get(name, 0.0) + time.process_time() - t
    wrapper.__wrapped__ = fn
    return wrapper
for mod, attr, stage in ((raster, "rasterize", "draw"), (raster, "rasterize_rows", "draw"),
                         (raster, "draw_rows", "draw"), (raster, "resolve", "resolve"),
                         (raster, "resolve_yuv420", "resolve"),
                         (_mp4, "flatten", "flatten"), (raster, "rgb_to_yuv420", "convert"),
                         (fapkit, "read", "read"),
                         (sequence, "render_sequence", "frames")):
    if hasattr(mod, attr):
        setattr(mod, attr, timed(stage, getattr(mod, attr)))
_mp4.Mp4Writer.write = timed("write", _mp4.Mp4Writer.write)
if hasattr(_mp4.Mp4Writer, "write_planes"):
    _mp4.Mp4Writer.write_planes = timed("write", _mp4.Mp4Writer.write_planes)
HeadModel.deform = timed("deform", HeadModel.deform)
# The command itself, as the CLI runs it (its imports done above).
main(["render", fap, "-o", out, "--size", size, "--view", view, "--quiet"])
total = time.process_time() - t_start
frames = T.pop("frames")
# flatten runs inside the writer's write, the conversion before it.
T["encode"] = T.pop("write", 0.0) - T.get("flatten", 0.0)
T["composite"] = T.pop("flatten", 0.0) + T.pop("convert", 0.0)
T["other"] = frames - sum(v for k, v in T.items() if k != "read")
seq = fapkit.read.__wrapped__(fap) if hasattr(fapkit.read, "__wrapped__") else None
n = sequence.output_frame_count(seq)
from fapkit import _jit
aot = getattr(_jit, "aot_module", lambda: (None, "a tree without fapkit._aot"))()
if getattr(getattr(raster.rasterize, "__wrapped__", None), "aot", None) is not None:
    kernels = "ahead of time (fapkit._aot)"
elif aot[0] is not None:
    kernels = "numba JIT (fapkit._aot is stale: rebuild with python -m fapkit._aot_build)"
else:
    kernels = "numba JIT (" + aot[1].split(" (")[0] + ")"
imported = [m for m in ("numba", "scipy", "tqdm") if m in sys.modules]
print(json.dumps({"frames": n, "seconds": n / seq.fps, "total": frames, "process": total,
                  "stages": T, "imported": imported, "kernels": kernels}))
"""

FRAME_PROBE = r"""
import sys
import numpy as np
fap, out, size, view, every, dest = sys.argv[1:7]
every = int(every)
from fapkit import _mp4
from fapkit.cli.main import main
from fapkit.render.renderer import Renderer
# Frames are taken as the writer gets them (every ``every``-th written frame: the last image
# drawn), not per draw: a tree may draw a frame once for several written ones.
kept, last, written = [], [None], [0]
draw = Renderer.draw
def keep_image(self, *a, **kw):
    last[0] = draw(self, *a, **kw)
    return last[0]
Renderer.draw = keep_image
def counted(write):
    def wrapper(self, *a, **kw):
        if written[0] % every == 0:
            kept.append(np.array(last[0][..., :3]))
        written[0] += 1
        return write(self, *a, **kw)
    return wrapper
for name in ("write", "write_planes"):
    if hasattr(_mp4.Mp4Writer, name):
        setattr(_mp4.Mp4Writer, name, counted(getattr(_mp4.Mp4Writer, name)))
main(["render", fap, "-o", out, "--size", size, "--view", view, "--quiet"])
np.save(dest, np.stack(kept))
"""


def frame_run(tree, fap, out, size, view, every, dest, cpu):
    """Every ``every``-th RGB frame ``fapkit render`` hands the MP4 writer (before encoding)."""
    subprocess.run(pinned([sys.executable, "-P", "-c", FRAME_PROBE, str(fap), str(out), size, view,
                           str(every), str(dest)], cpu),
                   env=tree_env(tree, cpu), check=True, capture_output=True, text=True)
    return np.load(dest)


#: The fapkit command, run by a fresh interpreter (fapkit from its PYTHONPATH).
CLI = "import sys; from fapkit.cli.main import main; sys.exit(main())"

STAGES = ("deform", "draw", "resolve", "composite", "encode", "other")


def tree_env(tree, cpu):
    env = dict(os.environ, PYTHONPATH=str(tree))
    # An installed fapkit has its bytecode compiled (pip does it); a tree run with
    # PYTHONDONTWRITEBYTECODE would compile every fapkit module from source at each start
    # (~0.1 s), which no user sees. The untimed warm-up run writes the .pyc files.
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    return env


def pinned(cmd, cpu):
    return (["taskset", "-c", str(cpu)] if cpu is not None else []) + cmd


def export_tree(ref, dest):
    """``git archive REF fapkit`` unpacked into ``dest``; returns the short commit."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", ref], check=True,
                            capture_output=True, text=True).stdout.strip()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "fapkit"], check=True,
                             capture_output=True).stdout
    import io
    import tarfile
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(dest, filter="data")
    return commit


def default_fap(tmp):
    """talk.fap: the bundled speech sample through ``fapkit speech2fap`` (this tree)."""
    path = Path(tmp) / "talk.fap"
    subprocess.run([sys.executable, "-P", "-c", CLI, "speech2fap",
                    str(ROOT / "fapkit" / "data" / "sample.wav"), "-o", str(path)],
                   env=dict(os.environ, PYTHONPATH=str(ROOT)), check=True, capture_output=True)
    return path


def cli_run(tree, fap, out, size, view, cpu):
    """Wall and CPU seconds of ``fapkit render FAP -o OUT --size --view`` (a fresh process)."""
    before = os.times()
    t = time.perf_counter()
    # -P: no current folder on sys.path, so the tree on PYTHONPATH is the fapkit that runs.
    subprocess.run(pinned([sys.executable, "-P", "-c", CLI, "render", str(fap), "-o", str(out),
                           "--size", size, "--view", view, "--quiet"], cpu),
                   env=tree_env(tree, cpu), check=True, capture_output=True)
    wall = time.perf_counter() - t
    after = os.times()
    return wall, (after.children_user - before.children_user) + (after.children_system
                                                                 - before.children_system)


def stage_run(tree, fap, out, size, view, cpu):
    res = subprocess.run(pinned([sys.executable, "-P", "-c", STAGE_PROBE, str(fap), str(out), size,
                                 view], cpu),
                         env=tree_env(tree, cpu), check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def decoded_difference(a, b):
    """(identical bytes, max |a - b|, mean |a - b|) over the decoded RGB frames of two MP4s."""
    if Path(a).read_bytes() == Path(b).read_bytes():
        return True, 0, 0.0
    import av
    worst, total, count = 0, 0.0, 0
    with av.open(str(a)) as ca, av.open(str(b)) as cb:
        for fa, fb in zip(ca.decode(video=0), cb.decode(video=0)):
            d = np.abs(fa.to_ndarray(format="rgb24").astype(np.int16)
                       - fb.to_ndarray(format="rgb24").astype(np.int16))
            worst = max(worst, int(d.max()))
            total += float(d.mean())
            count += 1
    return False, worst, total / max(count, 1)


def pipeline(args):
    tmp = tempfile.TemporaryDirectory()
    fap = Path(args.fap) if args.fap else default_fap(tmp.name)
    trees = {"this tree": ROOT}
    if args.baseline:
        base = Path(tmp.name) / "baseline"
        commit = export_tree(args.baseline, base)
        trees = {f"baseline {commit}": base, "this tree": ROOT}
    rows = {}
    for size in args.sizes:
        for name, tree in trees.items():   # untimed: compiles a fresh tree's numba cache
            stage_run(tree, fap, Path(tmp.name) / "warm.mp4", size, args.view, args.cpu)
        for _ in range(args.repeats):
            for k, (name, tree) in enumerate(trees.items()):
                out = Path(tmp.name) / f"{size}_{k}.mp4"
                st = stage_run(tree, fap, out, size, args.view, args.cpu)
                wall, cpu_s = cli_run(tree, fap, out, size, args.view, args.cpu)
                best = rows.get((size, name))
                if best is None or st["total"] < best["total"]:
                    best = dict(st, wall=min(wall, best["wall"]) if best else wall,
                                cpu=min(cpu_s, best["cpu"]) if best else cpu_s)
                else:
                    best["wall"], best["cpu"] = min(wall, best["wall"]), min(cpu_s, best["cpu"])
                rows[(size, name)] = best
        if len(trees) == 2:
            rows[(size, "diff")] = decoded_difference(Path(tmp.name) / f"{size}_0.mp4",
                                                      Path(tmp.name) / f"{size}_1.mp4")
    rgb = {}
    if len(trees) == 2 and args.rgb_views is not None:
        views = args.rgb_views or ["front", "three-quarter", "profile"]
        for size in args.sizes:
            for view in views:
                a, b = (frame_run(tree, fap, Path(tmp.name) / "rgb.mp4", size, view, 8,
                                  Path(tmp.name) / f"rgb_{k}.npy", args.cpu)
                        for k, tree in enumerate(trees.values()))
                d = np.abs(a.astype(np.int16) - b.astype(np.int16))
                rgb[(size, view)] = (len(a), int(d.max()), float(d.mean()), int(np.count_nonzero(d)),
                                     d.size)
    load = os.getloadavg()
    first = next(iter(rows.values()))
    print(f"pipeline: fapkit render {fap.name} ({first['frames']} frames, {first['seconds']:.2f} s) "
          f"-> MP4, --view {args.view}, default quality (supersample 2, phong, H.264); "
          f"{'CPU ' + str(args.cpu) if args.cpu is not None else 'any CPU'}, best of "
          f"{args.repeats}; load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    print()
    head = " ".join(f"{s:>9}" for s in STAGES)
    print(f"{'size':>8} {'tree':>17} | ms/frame: {head} {'frame':>7} | {'start s':>7} | "
          f"{'CLI s':>6} {'x real':>6} | {'CPU s':>6} {'x real':>6}")

    def ratio(x, y):
        if x < 1e-9 or y < 1e-9:
            return f"{'-':>9}"
        return f"{x / y:9.2f}" if x / y < 1000 else f"{'>1000':>9}"

    for size in args.sizes:
        for name in trees:
            r = rows[(size, name)]
            n = r["frames"]
            per = " ".join(f"{r['stages'].get(s, 0.0) / n * 1e3:9.2f}" for s in STAGES)
            print(f"{size:>8} {name:>17} | {'':>9} {per} {r['total'] / n * 1e3:7.2f} | "
                  f"{r['process'] - r['total']:7.2f} | {r['wall']:6.2f} "
                  f"{r['seconds'] / r['wall']:6.2f} | {r['cpu']:6.2f} {r['seconds'] / r['cpu']:6.2f}")
        if len(trees) == 2:
            a, b = (rows[(size, name)] for name in trees)
            per = " ".join(ratio(a["stages"].get(s, 0.0), b["stages"].get(s, 0.0)) for s in STAGES)
            same, worst, mean = rows[(size, "diff")]
            print(f"{size:>8} {'old / new':>17} | {'':>9} {per} {a['total'] / b['total']:7.2f} | "
                  f"{(a['process'] - a['total']) / (b['process'] - b['total']):7.2f} | "
                  f"{a['wall'] / b['wall']:6.2f} {'':>6} | {a['cpu'] / b['cpu']:6.2f}")
            print(f"{'':>8} {'MP4':>17} | " + ("byte-identical" if same else
                                            f"decoded frames differ: max {worst}, mean {mean:.4f} levels"))
    for name in trees:
        r = rows[(args.sizes[0], name)]
        print(f"{name}: kernels {r.get('kernels', 'numba JIT')}; of numba, scipy and tqdm the "
              f"render imported {', '.join(r.get('imported', [])) or 'none'}")
    for (size, view), (n, worst, mean, count, total) in rgb.items():
        print(f"RGB frames before encoding, {size} {view}: {n} frames, max |old - new| {worst}, "
              f"mean {mean:.2e} levels, {count} of {total} channel values differ")
    print()
    print("ms/frame: CPU time of the render_sequence loop per frame, by stage ('composite' = "
          "flattening RGBA for the encoder, or converting to its pixel format, 'other' = projection, normals, Python; the first frame's loading of "
          "numba's cached code is in it). start s = the rest of the process' CPU time (imports, "
          "numba, head, writer). CLI s = wall time of the command itself, x real = stream duration / "
          "CLI s (targets: >= 2 at 640x480, >= 5 at 352x288); CPU s = its user + system time "
          "(the wall time of an unshared core), x real the same from it.")
    return 0

if __name__ == "__main__":
    sys.exit(main())
