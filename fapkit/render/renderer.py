"""``Renderer``: a camera, a light and buffers around the compiled rasterizer (``raster.py``).

The camera is the paper's pinhole (eq. 6, ``fapkit/face/camera.py``). With no camera given, one
is fitted to the first mesh drawn (or to ``fit(vertices)``): the mesh, seen from the named view,
fills the frame with a margin, and the camera then stays put so that a sequence does not jitter
as the face deforms. Lighting is one directional light plus ambient, at the vertices (Gouraud)
or per pixel.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ArgumentError
from ..face.camera import Camera
from . import raster
from .views import VIEWS

#: Default light: from above, to the viewer's left and in front, in camera coordinates
#: (x right, y up, z towards the viewer), so every view is lit the same way.
DEFAULT_LIGHT = (-0.35, 0.45, 0.82)

_FLAG_CULL, _FLAG_PERSPECTIVE, _FLAG_TEXTURE, _FLAG_PER_PIXEL, _FLAG_TO_IMAGE = 1, 2, 4, 8, 16


def _unit(v, what) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    n = np.linalg.norm(v) if v.shape == (3,) else 0.0
    if not (n > 0 and np.isfinite(n)):
        raise ArgumentError(f"{what} must be a non-zero 3-vector, got {v.tolist()}")
    return v / n


class Renderer:
    """Draws triangle meshes into RGBA images.

    Parameters
    ----------
    width, height : int, pixels of the output image
    camera : fapkit.face.camera.Camera, optional
        Pinhole camera (model units, eq. 6). None: fitted to the first mesh drawn, from ``view``.
    view : {"front", "three-quarter", "profile"}
        Direction of the fitted camera (yaw 0, 30, 90 degrees towards the face's left).
    supersample : int
        Draw at ``supersample`` times the size and average blocks (anti-aliasing); 1 = off.
    background : (r, g, b) in [0, 1], or None
        Solid background colour; None gives a transparent background (alpha = coverage).
    light_dir : 3-vector
        Direction towards the light in camera coordinates (x right, y up, z towards the viewer).
    ambient, diffuse : float
        Light intensities; colour = vertex colour x (ambient + diffuse x max(0, n.l)).
    shading : {"gouraud", "phong"}
        Light at the vertices and interpolate (fast), or interpolate normals and light per pixel.
    cull_back_faces : bool
        Skip triangles facing away from the camera (meshes must be counter-clockwise outside).
    perspective_correct : bool
        Interpolate attributes perspective-correctly (True) or in screen space.
    fov_y_deg : float
        Vertical field of view of the fitted camera.
    margin : float
        Fraction of the half-frame the fitted mesh may fill (0.9 leaves a 10 % border).
    threads : int
        Horizontal bands drawn at once in that many threads (the compiled loops release the
        GIL); 1 = single-threaded (the default: on a loaded machine more threads can be slower).
    """

    def __init__(self, width, height, camera=None, view="front", supersample=1,
                 background=(1.0, 1.0, 1.0), light_dir=DEFAULT_LIGHT, ambient=0.35, diffuse=0.65,
                 shading="gouraud", cull_back_faces=True, perspective_correct=True, fov_y_deg=20.0,
                 margin=0.9, threads=1):
        self.width, self.height = int(width), int(height)
        if self.width < 1 or self.height < 1:
            raise ArgumentError(f"image size must be positive, got {width}x{height}")
        if view not in VIEWS:
            raise ArgumentError(f"unknown view {view!r}: one of {', '.join(VIEWS)}")
        self.supersample = int(supersample)
        if self.supersample < 1:
            raise ArgumentError(f"supersample must be >= 1, got {supersample}")
        if shading not in ("gouraud", "phong"):
            raise ArgumentError(f"shading must be 'gouraud' or 'phong', got {shading!r}")
        if camera is not None and (camera.width, camera.height) != (self.width, self.height):
            raise ArgumentError(f"camera is {camera.width}x{camera.height} but the renderer is "
                              f"{self.width}x{self.height}")
        self.view = view
        self.camera = camera
        self.background = None if background is None else np.clip(
            np.asarray(background, dtype=np.float64).reshape(3), 0.0, 1.0)
        self.light_dir = _unit(light_dir, "light_dir")
        self.ambient, self.diffuse = float(ambient), float(diffuse)
        self.shading = shading
        self.cull_back_faces = bool(cull_back_faces)
        self.perspective_correct = bool(perspective_correct)
        self.fov_y_deg = float(fov_y_deg)
        self.margin = float(margin)
        self.threads = max(1, int(threads))
        s = self.supersample
        self._color = np.empty((self.height * s, self.width * s, 3), np.float32)
        self._zbuf = np.zeros((self.height * s, self.width * s), np.float32)
        # Sample box (x0, x1, y0, y1, inclusive) where the z-buffer may be non-zero: only that
        # is cleared for the next image (a head covers a quarter of the frame or so).
        self._dirty = (0, self.width * s - 1, 0, self.height * s - 1)
        self._depth_kept = True
        self._dummy_color = np.zeros((1, 1, 3), np.float32)
        self._dummy_image = np.zeros((1, 1, 4), np.uint8)
        self._pool = None
        self._empty_uv = np.zeros((1, 2), np.float32)
        self._empty_tex = np.full((1, 1, 3), 255, np.uint8)
        self._per_vertex = None

    def _vertex_buffers(self, nv):
        """(screen, inv_depth, n_cam, acc) for ``nv`` vertices, kept from the last draw of a mesh
        of that size: arrays of a few hundred kB made anew for each frame are fresh pages for
        the system to map and zero each time (the C library hands such blocks back to it when
        freed), which costs more per frame than filling them."""
        bufs = self._per_vertex
        if bufs is None or len(bufs[1]) != nv:
            bufs = (np.empty((nv, 2), np.float64), np.empty(nv, np.float64),
                    np.empty((nv, 3), np.float32), np.empty((nv, 3), np.float64))
            self._per_vertex = bufs
        return bufs

    # ------------------------------------------------------------------ camera
    def fit(self, vertices) -> Camera:
        """Fit the camera of ``view`` to a mesh and keep it; returns the camera.

        The mesh's bounding box, seen from the view direction, is centred and the camera moved
        back until every vertex projects within ``margin`` of the half-frame (eq. 6).

        Parameters
        ----------
        vertices : float64 (V, 3), model units
        """
        p = np.asarray(vertices, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or not np.all(np.isfinite(p)):
            raise ArgumentError(f"vertices must be a finite (V, 3) array, got shape {p.shape}")
        probe = Camera.looking_at(np.zeros(3), 1.0, self.width, self.height, self.fov_y_deg,
                                  VIEWS[self.view])
        R = probe.R
        q = p @ R.T
        lo, hi = q.min(axis=0), q.max(axis=0)
        mid = 0.5 * (lo + hi)
        q = q - mid
        center = R.T @ mid
        # Smallest distance d with f |x| / (d - z) <= margin * half-size for every vertex.
        half_w = self.margin * 0.5 * self.width
        half_h = self.margin * 0.5 * self.height
        d = np.max(np.maximum(q[:, 2] + probe.fx * np.abs(q[:, 0]) / half_w,
                              q[:, 2] + probe.fy * np.abs(q[:, 1]) / half_h))
        d = max(float(d), float(q[:, 2].max()) + 1e-6 * (1 + float(np.ptp(q))))
        self.camera = Camera.looking_at(center, d, self.width, self.height, self.fov_y_deg,
                                        VIEWS[self.view])
        return self.camera

    def _sample_camera(self):
        # The supersampled camera: pixel centres of the big image map onto the small one's.
        c, s = self.camera, self.supersample
        return (c.fx * s, c.fy * s, (c.cx + 0.5) * s - 0.5, (c.cy + 0.5) * s - 0.5)

    # ------------------------------------------------------------------ drawing
    def draw(self, vertices, faces, colors=None, uv=None, texture=None, normals=None,
             markers=None, marker_color=(0.0, 0.8, 0.0), marker_radius=2.0, out=None,
             planes=None) -> np.ndarray:
        """Draw one mesh; returns the image.

        Parameters
        ----------
        vertices : float (V, 3), model units
        faces : int (F, 3), vertex indices, counter-clockwise seen from outside
        colors : float (V, 3) RGB in [0, 1], or None for light grey
        uv : float (V, 2) texture coordinates in [0, 1] (v up), with ``texture``; optional
        texture : uint8 (H_t, W_t, 3) RGB, multiplied with the vertex colour; optional
        normals : float (V, 3) model-space vertex normals; None computes area-weighted ones
        markers : float (P, 3) model units, optional
            Points drawn as flat discs where visible (e.g. the paper's coloured markers, fig. 4).
        marker_color : (r, g, b) in [0, 1]
        marker_radius : float, disc radius in output pixels
        out : uint8 (height, width, 4) RGBA or, with a solid background, (height, width, 3) RGB,
            C-contiguous, optional: the image is written there (no new array per frame, and RGB
            needs no flattening for a video encoder)
        planes : (Y, Cb, Cr) uint8 arrays (height, width), (height / 2, width / 2) x 2, optional,
            with an RGB ``out``: the image converted to yuv420p there as well
            (``raster.rgb_to_yuv420``, e.g. into ``Mp4Writer.planes()``). Supersampled and
            single-threaded, the conversion runs inside the resolve pass, which also empties the
            z-buffer as it reads it: ``depth`` is then not available for this image.

        Returns
        -------
        uint8 (height, width, 4) RGBA, or ``out``
        """
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int32)
        nv = len(v)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ArgumentError(f"vertices must have shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ArgumentError(f"faces must have shape (F, 3), got {f.shape}")
        if len(f) and (f.min() < 0 or f.max() >= nv):
            raise ArgumentError(f"faces index vertices 0..{nv - 1}, found {f.min()}..{f.max()}")
        if not np.all(np.isfinite(v)):
            raise ArgumentError("vertices contain NaN or infinity")
        if colors is None:
            # Untextured meshes default to light grey; a texture alone shows its own colours.
            c = np.full((nv, 3), 1.0 if texture is not None else 0.8, np.float32)
        else:
            c = np.ascontiguousarray(colors, dtype=np.float32)
            if c.shape != (nv, 3):
                raise ArgumentError(f"colors must have shape ({nv}, 3), got {c.shape}")
        flags = _FLAG_PERSPECTIVE if self.perspective_correct else 0
        if self.cull_back_faces:
            flags |= _FLAG_CULL
        uvs, tex = self._empty_uv, self._empty_tex
        if texture is not None:
            if uv is None:
                raise ArgumentError("a texture needs uv coordinates")
            uvs = np.ascontiguousarray(uv, dtype=np.float32)
            tex = np.ascontiguousarray(texture, dtype=np.uint8)
            if uvs.shape != (nv, 2):
                raise ArgumentError(f"uv must have shape ({nv}, 2), got {uvs.shape}")
            if tex.ndim != 3 or tex.shape[2] != 3 or tex.shape[0] < 1 or tex.shape[1] < 1:
                raise ArgumentError(f"texture must be uint8 (H, W, 3), got {tex.shape}")
            flags |= _FLAG_TEXTURE
        if self.camera is None:
            self.fit(v)
        cam = self.camera
        R = np.ascontiguousarray(cam.R, dtype=np.float64)
        t = np.ascontiguousarray(cam.t, dtype=np.float64)
        fx, fy, cx, cy = self._sample_camera()

        screen, inv_depth, n_cam, acc = self._vertex_buffers(nv)
        raster.project(v, R, t, fx, fy, cx, cy, screen, inv_depth)
        if normals is None:
            raster.vertex_normals(v, f, R, n_cam, acc)
        else:
            n = np.asarray(normals, dtype=np.float64)
            if n.shape != (nv, 3):
                raise ArgumentError(f"normals must have shape ({nv}, 3), got {n.shape}")
            n = n @ R.T
            n_cam[:] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
        if self.shading == "gouraud":
            lit = np.empty((nv, 3), np.float32)
            raster.shade_vertices(n_cam, c, self.light_dir, self.ambient, self.diffuse, lit)
        else:
            lit = c
            flags |= _FLAG_PER_PIXEL

        s = self.supersample
        opaque = self.background is not None
        bg = self.background if opaque else np.zeros(3)
        out = self._output(out, opaque)
        if planes is not None and out.shape[2] != 3:
            raise ArgumentError("planes need an RGB out array (height, width, 3)")
        if planes is not None and (self.width % 2 or self.height % 2):
            raise ArgumentError(f"yuv420p planes need an even width and height, got "
                                f"{self.width}x{self.height}")
        # Without supersampling or markers the rasterizer writes the 8-bit image directly over
        # a background fill, skipping the float buffer and the resolve pass.
        direct = s == 1 and markers is None
        if direct:
            flags |= _FLAG_TO_IMAGE
            self._fill(out, bg, opaque)
        # The z-buffer is zero except where the last image drew: clear that box only. The
        # colour buffer is read only where the z-buffer is set, so it needs no clearing.
        x0, x1, y0, y1 = self._dirty
        if x0 <= x1 and y0 <= y1:
            self._zbuf[y0:y1 + 1, x0:x1 + 1] = 0.0
        box = self._drawn_box(screen) if markers is None else self._full_box()
        self._dirty = box
        self._depth_kept = True
        color = self._dummy_color if direct else self._color
        image = out if direct else self._dummy_image
        args = (screen, inv_depth, f, lit, uvs, tex, n_cam, self.light_dir, self.ambient,
                self.diffuse, flags)
        if self.threads > 1:
            self._in_bands(lambda r0, r1: raster.rasterize_rows(*args, r0, r1, color, self._zbuf,
                                                                image),
                           self._zbuf.shape[0], s)
        else:
            raster.rasterize(*args, color, self._zbuf, image)
        if direct:
            if planes is not None:
                raster.rgb_to_yuv420(out, *planes)
            return out
        if markers is not None:
            m = np.ascontiguousarray(markers, dtype=np.float64).reshape(-1, 3)
            m_screen = np.empty((len(m), 2), np.float64)
            m_q = np.empty(len(m), np.float64)
            raster.project(m, R, t, fx, fy, cx, cy, m_screen, m_q)
            raster.draw_discs(m_screen, m_q, float(marker_radius) * s,
                              np.asarray(marker_color, np.float64).reshape(3), 5e-3, self._color,
                              self._zbuf)
        # The output pixels that can hold a drawn sample.
        x0, x1, y0, y1 = box
        pix = np.array([x0 // s, x1 // s, y0 // s, y1 // s], np.int64)
        if planes is not None and s == 2 and self.threads == 1:
            # One pass: resolve, convert, and empty the z-buffer as it is read (every sample of
            # the box is), so the next image has nothing to clear.
            raster.resolve_yuv420(self._color, self._zbuf, bg, pix, True, out, *planes)
            self._dirty = (self._zbuf.shape[1], -1, self._zbuf.shape[0], -1)
            self._depth_kept = False
            return out
        if self.threads > 1:
            def band(j0, j1):
                raster.resolve(self._color[j0 * s:j1 * s], self._zbuf[j0 * s:j1 * s], s, bg,
                               opaque, pix - np.array([0, 0, j0, j0]), out[j0:j1])
            self._in_bands(band, self.height, 1)
        else:
            raster.resolve(self._color, self._zbuf, s, bg, opaque, pix, out)
        if planes is not None:
            raster.rgb_to_yuv420(out, *planes)
        return out

    def _full_box(self):
        h, w = self._zbuf.shape
        return (0, w - 1, 0, h - 1)

    def _drawn_box(self, screen):
        """Sample box (x0, x1, y0, y1, inclusive) holding every pixel a triangle can cover:
        the projected vertices' box, a pixel wider each way, clipped to the image. (A vertex
        behind the camera projects to (0, 0): the box grows, it never misses a pixel.)"""
        h, w = self._zbuf.shape
        if len(screen) == 0:
            return (w, -1, h, -1)   # empty: nothing can be drawn
        # Column by column: numpy's axis-0 reduction of an (n, 2) array is 30 times slower.
        u, v = screen[:, 0], screen[:, 1]
        lo, hi = (u.min(), v.min()), (u.max(), v.max())
        x0 = min(max(int(math.floor(lo[0])) - 1, 0), w)
        y0 = min(max(int(math.floor(lo[1])) - 1, 0), h)
        x1 = min(max(int(math.ceil(hi[0])) + 1, -1), w - 1)
        y1 = min(max(int(math.ceil(hi[1])) + 1, -1), h - 1)
        return (x0, x1, y0, y1)

    def _fill(self, out, bg, opaque):
        """Fill the image with the empty pixel (the background, or transparent)."""
        px = np.zeros(4, np.uint8)
        if opaque:
            px = np.append(np.floor(np.clip(bg, 0, 1) * 255 + 0.5), 255).astype(np.uint8)
        if out.shape[2] == 4:
            # One 32-bit word per pixel: a plain fill, far faster than broadcasting (4,) bytes.
            out.view(np.uint32).fill(px.view(np.uint32)[0])
        else:
            out[:] = px[:3]

    def _output(self, out, opaque) -> np.ndarray:
        """The image array to draw into: ``out`` checked, or a new RGBA array."""
        shape = (self.height, self.width)
        if out is None:
            return np.empty(shape + (4,), np.uint8)
        if not (isinstance(out, np.ndarray) and out.dtype == np.uint8 and out.shape[:2] == shape
                and out.ndim == 3 and out.shape[2] in (3, 4) and out.flags.c_contiguous
                and out.flags.writeable):
            raise ArgumentError(f"out must be a writable C-contiguous uint8 ({self.height}, "
                                f"{self.width}, 3 or 4) array, got "
                                f"{getattr(out, 'dtype', type(out).__name__)} "
                                f"{getattr(out, 'shape', '')}")
        if out.shape[2] == 3 and not opaque:
            raise ArgumentError("an RGB out array needs a solid background (alpha is dropped)")
        return out

    def _in_bands(self, fn, rows, align):
        """Run ``fn(row0, row1)`` on ``threads`` horizontal bands at once (the compiled functions
        release the GIL); band edges are multiples of ``align`` rows."""
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="fapkit-render")
        n = self.threads
        edges = [((rows // align) * k // n) * align for k in range(n)] + [rows]
        futures = [self._pool.submit(fn, edges[k], edges[k + 1]) for k in range(1, n)]
        fn(edges[0], edges[1])
        for fut in futures:
            fut.result()

    def draw_head(self, head, vertices=None, **kw) -> np.ndarray:
        """Draw a ``fapkit.face.HeadModel``; ``vertices`` (V, 3) mm replaces its neutral ones
        (e.g. ``head.deform(values)``); ``kw`` as for ``draw`` (markers). The camera, when not
        given, is fitted to the neutral head. Returns uint8 (height, width, 4) RGBA."""
        if self.camera is None:
            self.fit(head.vertices)
        v = head.vertices if vertices is None else vertices
        return self.draw(v, head.faces, getattr(head, "colors", None), getattr(head, "uv", None),
                         getattr(head, "texture", None), **kw)

    @property
    def depth(self) -> np.ndarray:
        """Depth of the last image, float64 (H*s, W*s), model units in front of the camera
        (inf where nothing was drawn), at the supersampled resolution. Not kept by a draw
        with ``planes`` that converted in the resolve pass (it empties the z-buffer)."""
        if not self._depth_kept:
            raise ArgumentError("the last image was drawn with planes=..., which does not keep "
                                "its depth: draw it without planes to read depth")
        with np.errstate(divide="ignore"):
            return np.where(self._zbuf > 0, 1.0 / self._zbuf.astype(np.float64), np.inf)
