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
    raster.vertex_normals(np.ascontiguousarray(v), np.ascontiguousarray(faces, np.int32), np.eye(3), n)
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
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
