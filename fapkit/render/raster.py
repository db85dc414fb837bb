"""The rasterizer's compiled inner loops, and nothing else (the last of them turns its frames
into the video encoder's own pixel format). Compiled ahead of time at install with the argument
types their decorators name (the renderer's), or by numba's JIT for any other call and in a tree
without the build (``fapkit/_jit.py``).

Everything per pixel or per triangle that Python cannot run fast lives here (DESIGN.md, "one hot
loop, one place"); ``renderer.py`` prepares arrays with numpy and calls these functions.

Conventions
-----------
* Screen coordinates are the camera's pixel coordinates (``fapkit/face/camera.py``, paper eq. 6):
  ``u = cx - fx x/z``, ``v = cy + fy y/z``, column ``u`` to the right, row ``v`` down, pixel
  ``(row j, column i)`` sampled at its centre ``(u, v) = (i, j)``.
* Depth is the distance in front of the camera, ``d = -z_cam > 0``. The z-buffer stores
  ``1/d``, which is affine in screen space (so it interpolates exactly with screen-space
  barycentrics); larger is nearer, 0 means empty.
* Attributes (colour, camera-space normal, UV) are interpolated perspective-correctly:
  ``a = sum(b_i a_i / d_i) / sum(b_i / d_i)`` with screen-space barycentrics ``b_i``, or in
  screen space (``a = sum(b_i a_i)``) when ``perspective`` is False.
* Faces are counter-clockwise seen from outside (the head-model contract); since eq. 6 mirrors
  the image's vertical axis, a front face is clockwise in (u, v) and its signed area
  ``(u1-u0)(v2-v0) - (u2-u0)(v1-v0)`` is negative.
* Vertex positions are snapped to 1/256 pixel and the edge functions evaluated in exact integer
  arithmetic, so a pixel centre on an edge shared by two triangles belongs to exactly one of
  them (a fixed rule on the sign of the edge's gradient): nothing is drawn twice or left as a
  crack.
"""
from __future__ import annotations

import numpy as np

from .._jit import F4_2, F4_3, F8_1, F8_2, I4_2, I8_1, PLANE, U1_3, kernel

#: Nearest depth (model units in front of the camera) a vertex may have; triangles with a
#: vertex nearer than this are dropped rather than clipped (a head is never that close).
NEAR = 1e-3

#: Sub-pixel precision of the rasterizer: vertex positions are rounded to 1/256 pixel.
SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
#: Triangles with a vertex farther than this many pixels off the image are dropped: beyond it
#: the fixed-point edge functions could overflow 64 bits (only vertices almost in the camera's
#: plane project that far).
MAX_COORD = float(1 << 21)


@kernel(F8_2, F8_2, F8_1, "f8", "f8", "f8", "f8", F8_2, F8_1)
def project(vertices, R, t, fx, fy, cx, cy, screen, inv_depth):
    """Model points -> pixel coordinates and inverse depth (eq. 6).

    Parameters
    ----------
    vertices : float64 (V, 3), model units
    R : float64 (3, 3), model-to-camera rotation; t : float64 (3,), model units
    fx, fy, cx, cy : float, pixels
    screen : float64 (V, 2), output: (u, v) pixels
    inv_depth : float64 (V,), output: 1 / (distance in front of the camera), 1 / model units;
        -1 for a vertex nearer than ``NEAR`` (its triangles are not drawn)
    """
    for i in range(vertices.shape[0]):
        x = R[0, 0] * vertices[i, 0] + R[0, 1] * vertices[i, 1] + R[0, 2] * vertices[i, 2] + t[0]
        y = R[1, 0] * vertices[i, 0] + R[1, 1] * vertices[i, 1] + R[1, 2] * vertices[i, 2] + t[1]
        z = R[2, 0] * vertices[i, 0] + R[2, 1] * vertices[i, 1] + R[2, 2] * vertices[i, 2] + t[2]
        d = -z
        if d < NEAR:
            screen[i, 0] = 0.0
            screen[i, 1] = 0.0
            inv_depth[i] = -1.0
        else:
            screen[i, 0] = cx + fx * x / d      # = cx - fx x/z
            screen[i, 1] = cy - fy * y / d      # = cy + fy y/z
            inv_depth[i] = 1.0 / d


@kernel(F8_2, I4_2, F8_2, F4_2, F8_2)
def vertex_normals(vertices, faces, R, normals, acc):
    """Area-weighted vertex normals, rotated into camera coordinates.

    Parameters
    ----------
    vertices : float64 (V, 3), model units
    faces : int32 (F, 3), counter-clockwise seen from outside
    R : float64 (3, 3), model-to-camera rotation (identity for model-space normals)
    normals : float32 (V, 3), output: unit normals in camera coordinates (0 for unused vertices)
    acc : float64 (V, 3), scratch (overwritten): the sums of the face normals. The caller's,
        so that a sequence reuses one array: a fresh one per frame is fresh memory pages for
        the system to map and zero, which cost more than this loop's arithmetic.
    """
    nv = vertices.shape[0]
    if acc.shape[0] != nv or normals.shape[0] != nv:
        raise ValueError("vertex_normals: normals and acc need one row per vertex")
    acc[:] = 0.0
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x = vertices[b, 0] - vertices[a, 0]
        e1y = vertices[b, 1] - vertices[a, 1]
        e1z = vertices[b, 2] - vertices[a, 2]
        e2x = vertices[c, 0] - vertices[a, 0]
        e2y = vertices[c, 1] - vertices[a, 1]
        e2z = vertices[c, 2] - vertices[a, 2]
        # The cross product's length is twice the area: area weighting comes for free.
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        for k in (a, b, c):
            acc[k, 0] += nx
            acc[k, 1] += ny
            acc[k, 2] += nz
    for i in range(nv):
        x = R[0, 0] * acc[i, 0] + R[0, 1] * acc[i, 1] + R[0, 2] * acc[i, 2]
        y = R[1, 0] * acc[i, 0] + R[1, 1] * acc[i, 1] + R[1, 2] * acc[i, 2]
        z = R[2, 0] * acc[i, 0] + R[2, 1] * acc[i, 1] + R[2, 2] * acc[i, 2]
        n = np.sqrt(x * x + y * y + z * z)
        if n > 0.0:
            normals[i, 0] = x / n
            normals[i, 1] = y / n
            normals[i, 2] = z / n
        else:
            normals[i, 0] = 0.0
            normals[i, 1] = 0.0
            normals[i, 2] = 0.0


@kernel(F4_2, F4_2, F8_1, "f8", "f8", F4_2)
def shade_vertices(normals, colors, light, ambient, diffuse, out):
    """Gouraud lighting at the vertices: ``out = colour * (ambient + diffuse * max(0, n . l))``.

    Parameters
    ----------
    normals : float32 (V, 3), unit normals, camera coordinates
    colors : float32 (V, 3), RGB in [0, 1]
    light : float64 (3,), unit vector towards the light, camera coordinates
    ambient, diffuse : float, light intensities (their sum 1 keeps a lit white surface white)
    out : float32 (V, 3), output: lit RGB (not clipped; the resolve step clips)
    """
    for i in range(normals.shape[0]):
        lam = normals[i, 0] * light[0] + normals[i, 1] * light[1] + normals[i, 2] * light[2]
        if lam < 0.0:
            lam = 0.0
        s = ambient + diffuse * lam
        out[i, 0] = colors[i, 0] * s
        out[i, 1] = colors[i, 1] * s
        out[i, 2] = colors[i, 2] * s


@kernel()
def _edge_owns(a, b):
    # Tie-break for pixels exactly on an edge with gradient (a, b): of two triangles sharing an
    # edge the gradients are opposite, so exactly one of them owns the edge's pixels.
    return a > 0 or (a == 0 and b > 0)


@kernel()
def _raster_band(screen, inv_depth, faces, colors, uvs, texture, normals, light, ambient, diffuse,
                 flags, row0, row1, color_buf, zbuf, image):
    cull = (flags & 1) != 0
    perspective = (flags & 2) != 0
    use_texture = (flags & 4) != 0
    per_pixel = (flags & 8) != 0
    to_image = (flags & 16) != 0
    width = zbuf.shape[1]
    th = texture.shape[0]
    tw = texture.shape[1]
    lx, ly, lz = light[0], light[1], light[2]
    # Snap every vertex to fixed point once (SUBPIXEL_BITS fraction bits): the edge functions
    # are then exact integers, so a pixel centre on an edge shared by two triangles is tested
    # identically by both, and culling by the sign of the integer area is exact too.
    nv = screen.shape[0]
    fixed = np.empty((nv, 2), np.int64)
    ok = np.empty(nv, np.bool_)
    for i in range(nv):
        x, y = screen[i, 0], screen[i, 1]
        good = inv_depth[i] > 0.0 and abs(x) <= MAX_COORD and abs(y) <= MAX_COORD
        ok[i] = good
        if good:
            fixed[i, 0] = np.int64(np.floor(x * SUBPIXEL + 0.5))
            fixed[i, 1] = np.int64(np.floor(y * SUBPIXEL + 0.5))
        else:
            fixed[i, 0] = 0
            fixed[i, 1] = 0
    xlim = np.int64(width - 1)
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        if not (ok[i0] and ok[i1] and ok[i2]):
            continue
        X0, Y0 = fixed[i0, 0], fixed[i0, 1]
        X1, Y1 = fixed[i1, 0], fixed[i1, 1]
        X2, Y2 = fixed[i2, 0], fixed[i2, 1]
        # Negative signed area in (u, v) = counter-clockwise in the world = front face.
        iarea = -((X1 - X0) * (Y2 - Y0) - (X2 - X0) * (Y1 - Y0))
        if iarea <= 0:
            if iarea == 0 or cull:
                continue
        # Pixel bounding box (ceil / floor by arithmetic shifts), clipped to the band.
        xmin = max(-((-min(X0, min(X1, X2))) >> SUBPIXEL_BITS), 0)
        xmax = min(max(X0, max(X1, X2)) >> SUBPIXEL_BITS, xlim)
        if xmin > xmax:
            continue
        ymin = max(-((-min(Y0, min(Y1, Y2))) >> SUBPIXEL_BITS), row0)
        ymax = min(max(Y0, max(Y1, Y2)) >> SUBPIXEL_BITS, row1 - 1)
        if ymin > ymax:
            continue
        q0, q1, q2 = inv_depth[i0], inv_depth[i1], inv_depth[i2]
        if iarea < 0:
            # Drawing a back face: swap two corners so that the edge functions stay positive.
            i1, i2 = i2, i1
            q1, q2 = q2, q1
            X1, Y1, X2, Y2 = X2, Y2, X1, Y1
            iarea = -iarea
        # Edge function E_k(p) for the edge opposite corner k: E(p) = A (px - ax) + B (py - ay).
        a0, b0 = Y2 - Y1, -(X2 - X1)
        a1, b1 = Y0 - Y2, -(X0 - X2)
        a2, b2 = Y1 - Y0, -(X1 - X0)
        # The edge rule on integers: an owned edge includes e == 0, i.e. e >= 0; another only
        # e > 0, i.e. e - 1 >= 0. With c = e - k (k = 0 owned, 1 not), a pixel is inside when all
        # three c are >= 0, i.e. when their bitwise OR has a clear sign bit: one test per pixel.
        k0 = 0 if _edge_owns(a0, b0) else 1
        k1 = 0 if _edge_owns(a1, b1) else 1
        k2 = 0 if _edge_owns(a2, b2) else 1
        sa0, sa1, sa2 = a0 * SUBPIXEL, a1 * SUBPIXEL, a2 * SUBPIXEL
        inv_area = 1.0 / iarea
        # Per-corner attribute weights: with perspective, a_i / d_i (= a_i q_i); else a_i.
        if perspective:
            s0, s1, s2 = q0, q1, q2
        else:
            s0, s1, s2 = 1.0, 1.0, 1.0
        # The corners' attributes, read once per triangle (the compiler cannot keep them in
        # registers itself: the colour buffer written below might alias them).
        cr0, cg0, cb0 = colors[i0, 0], colors[i0, 1], colors[i0, 2]
        cr1, cg1, cb1 = colors[i1, 0], colors[i1, 1], colors[i1, 2]
        cr2, cg2, cb2 = colors[i2, 0], colors[i2, 1], colors[i2, 2]
        if per_pixel:
            nx0, ny0, nz0 = normals[i0, 0], normals[i0, 1], normals[i0, 2]
            nx1, ny1, nz1 = normals[i1, 0], normals[i1, 1], normals[i1, 2]
            nx2, ny2, nz2 = normals[i2, 0], normals[i2, 1], normals[i2, 2]
        else:
            nx0 = ny0 = nz0 = nx1 = ny1 = nz1 = nx2 = ny2 = nz2 = np.float32(0.0)
        if perspective and per_pixel and not use_texture and not to_image:
            # The files' default (perspective, per-pixel light, untextured, float buffer), without
            # the general loop's per-pixel tests of the flags. With perspective, c0 + c1 + c2 is q.
            # The light term is (n . l) / |n| of the interpolated normal n = sum c_k n_k, which
            # the scale of the c_k does not change: it is taken from the unnormalised c_k (n . l
            # as sum c_k (n_k . l), the n_k . l once per triangle), and the colour's
            # normalisation 1 / q and the light's 1 / |n| share one division. Off the path to the
            # z-test, so depths and coverage are exactly the general loop's; the colours differ
            # from it by rounding only. The shading after the z-test is float32 (the colour buffer's
            # type): measured over 24 images (3 views, 2 sizes, 4 faces) 12 of 14.7 M channel
            # values of the resolved image move by 1 level, none by more; about 6 % of the draw.
            # (The weights are of the order of q = 1 / depth, at most 1 / NEAR: float32's range holds
            # them and their squares for any depth up to 1e15 model units.)
            d0 = np.float32(nx0 * lx + ny0 * ly + nz0 * lz)
            d1 = np.float32(nx1 * lx + ny1 * ly + nz1 * lz)
            d2 = np.float32(nx2 * lx + ny2 * ly + nz2 * lz)
            amb32 = np.float32(ambient)
            dif32 = np.float32(diffuse)
            for py in range(ymin, ymax + 1):
                PY = np.int64(py) * SUBPIXEL
                PX = np.int64(xmin) * SUBPIXEL
                e0 = a0 * (PX - X1) + b0 * (PY - Y1) - k0
                e1 = a1 * (PX - X2) + b1 * (PY - Y2) - k1
                e2 = a2 * (PX - X0) + b2 * (PY - Y0) - k2
                entered = False
                for px in range(xmin, xmax + 1):
                    if (e0 | e1 | e2) >= 0:
                        entered = True
                        w0 = (e0 + k0) * inv_area
                        w1 = (e1 + k1) * inv_area
                        w2 = 1.0 - w0 - w1
                        c0 = w0 * q0
                        c1 = w1 * q1
                        c2 = w2 * q2
                        q = c0 + c1 + c2
                        if q > zbuf[py, px]:
                            zbuf[py, px] = q
                            f0 = np.float32(c0)
                            f1 = np.float32(c1)
                            f2 = np.float32(c2)
                            dot = f0 * d0 + f1 * d1 + f2 * d2
                            nn = np.float32(0.0)
                            if dot > 0.0:
                                nx = f0 * nx0 + f1 * nx1 + f2 * nx2
                                ny = f0 * ny0 + f1 * ny1 + f2 * ny2
                                nz = f0 * nz0 + f1 * nz1 + f2 * nz2
                                nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                            if nn > 0.0:
                                sc = (amb32 * nn + dif32 * dot) / (np.float32(q) * nn)
                            else:
                                sc = amb32 / np.float32(q)
                            color_buf[py, px, 0] = (f0 * cr0 + f1 * cr1 + f2 * cr2) * sc
                            color_buf[py, px, 1] = (f0 * cg0 + f1 * cg1 + f2 * cg2) * sc
                            color_buf[py, px, 2] = (f0 * cb0 + f1 * cb1 + f2 * cb2) * sc
                    elif entered:
                        break
                    e0 += sa0
                    e1 += sa1
                    e2 += sa2
            continue
        for py in range(ymin, ymax + 1):
            PY = np.int64(py) * SUBPIXEL
            PX = np.int64(xmin) * SUBPIXEL
            e0 = a0 * (PX - X1) + b0 * (PY - Y1) - k0
            e1 = a1 * (PX - X2) + b1 * (PY - Y2) - k1
            e2 = a2 * (PX - X0) + b2 * (PY - Y0) - k2
            entered = False
            for px in range(xmin, xmax + 1):
                if (e0 | e1 | e2) >= 0:
                    entered = True
                    w0 = (e0 + k0) * inv_area
                    w1 = (e1 + k1) * inv_area
                    w2 = 1.0 - w0 - w1
                    q = w0 * q0 + w1 * q1 + w2 * q2
                    if q > zbuf[py, px]:
                        zbuf[py, px] = q
                        c0 = w0 * s0
                        c1 = w1 * s1
                        c2 = w2 * s2
                        norm = 1.0 / (c0 + c1 + c2)
                        c0 *= norm
                        c1 *= norm
                        c2 *= norm
                        r = c0 * cr0 + c1 * cr1 + c2 * cr2
                        g = c0 * cg0 + c1 * cg1 + c2 * cg2
                        b = c0 * cb0 + c1 * cb1 + c2 * cb2
                        if per_pixel:
                            nx = c0 * nx0 + c1 * nx1 + c2 * nx2
                            ny = c0 * ny0 + c1 * ny1 + c2 * ny2
                            nz = c0 * nz0 + c1 * nz1 + c2 * nz2
                            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                            lam = 0.0
                            if nn > 0.0:
                                lam = (nx * lx + ny * ly + nz * lz) / nn
                            if lam < 0.0:
                                lam = 0.0
                            sh = ambient + diffuse * lam
                            r *= sh
                            g *= sh
                            b *= sh
                        if use_texture:
                            # UV: u to the right, v up (row 0 of the texture at v = 1), bilinear,
                            # clamped at the border.
                            tu = c0 * uvs[i0, 0] + c1 * uvs[i1, 0] + c2 * uvs[i2, 0]
                            tv = c0 * uvs[i0, 1] + c1 * uvs[i1, 1] + c2 * uvs[i2, 1]
                            fx_ = min(max(tu, 0.0), 1.0) * (tw - 1)
                            fy_ = min(max(1.0 - tv, 0.0), 1.0) * (th - 1)
                            tx0 = int(fx_)
                            ty0 = int(fy_)
                            tx1 = min(tx0 + 1, tw - 1)
                            ty1 = min(ty0 + 1, th - 1)
                            ax = fx_ - tx0
                            ay = fy_ - ty0
                            for ch in range(3):
                                top = texture[ty0, tx0, ch] * (1.0 - ax) + texture[ty0, tx1, ch] * ax
                                bot = texture[ty1, tx0, ch] * (1.0 - ax) + texture[ty1, tx1, ch] * ax
                                tex = (top * (1.0 - ay) + bot * ay) * (1.0 / 255.0)
                                if ch == 0:
                                    r *= tex
                                elif ch == 1:
                                    g *= tex
                                else:
                                    b *= tex
                        if to_image:
                            image[py, px, 0] = _to_byte(r)
                            image[py, px, 1] = _to_byte(g)
                            image[py, px, 2] = _to_byte(b)
                            if image.shape[2] == 4:
                                image[py, px, 3] = 255
                        else:
                            color_buf[py, px, 0] = r
                            color_buf[py, px, 1] = g
                            color_buf[py, px, 2] = b
                elif entered:
                    break  # a triangle is convex: once out of its row span, the row is done
                e0 += sa0
                e1 += sa1
                e2 += sa2


@kernel(F8_2, F8_1, I4_2, F4_2, F4_2, U1_3, F4_2, F8_1, "f8", "f8", "i8", F4_3, F4_2, U1_3)
def rasterize(screen, inv_depth, faces, colors, uvs, texture, normals, light, ambient, diffuse,
              flags, color_buf, zbuf, image):
    """Draw triangles into a colour buffer with a z-buffer, on one thread.

    Parameters
    ----------
    screen : float64 (V, 2), pixel (u, v) of each vertex (from ``project``)
    inv_depth : float64 (V,), 1 / depth (from ``project``; <= 0 drops the vertex's triangles)
    faces : int32 (F, 3), vertex indices, counter-clockwise seen from outside
    colors : float32 (V, 3), RGB in [0, 1] (already lit for Gouraud shading)
    uvs : float32 (V, 2), texture coordinates in [0, 1] (any (V', 2) array when untextured)
    texture : uint8 (H_t, W_t, 3), RGB, row 0 at v = 1 (any (1, 1, 3) array when untextured)
    normals : float32 (V, 3), unit camera-space normals (used for per-pixel shading only)
    light : float64 (3,), unit vector towards the light, camera coordinates
    ambient, diffuse : float, light intensities (per-pixel shading)
    flags : int, bit 0 back-face culling, bit 1 perspective-correct interpolation,
        bit 2 texture lookup (colour times texel), bit 3 per-pixel (Phong-interpolated) lighting,
        bit 4 write 8-bit RGBA into ``image`` instead of ``color_buf``
    color_buf : float32 (H, W, 3), RGB, written where a triangle is nearest (flag bit 4 clear;
        any (1, 1, 3) array otherwise)
    zbuf : float32 (H, W), 1 / depth of the nearest surface so far; 0 where nothing was drawn
    image : uint8 (H, W, 4) RGBA or (H, W, 3) RGB, written where a triangle is nearest (colour
        clipped to [0, 1], alpha 255) when flag bit 4 is set; this skips ``resolve`` when there
        is no supersampling (any (1, 1, 4) array otherwise)
    """
    _raster_band(screen, inv_depth, faces, colors, uvs, texture, normals, light, ambient, diffuse,
                 flags, 0, zbuf.shape[0], color_buf, zbuf, image)


@kernel(F8_2, F8_1, I4_2, F4_2, F4_2, U1_3, F4_2, F8_1, "f8", "f8", "i8", "i8", "i8", F4_3, F4_2,
        U1_3)
def rasterize_rows(screen, inv_depth, faces, colors, uvs, texture, normals, light, ambient, diffuse,
                   flags, row0, row1, color_buf, zbuf, image):
    """``rasterize`` restricted to image rows ``row0 <= v < row1`` (a horizontal band).

    Bands own disjoint rows of the buffers, so several threads can draw different bands of one
    image at once (the function releases the GIL); a triangle crossing bands is set up once
    per band it touches. Arguments as ``rasterize``.
    """
    _raster_band(screen, inv_depth, faces, colors, uvs, texture, normals, light, ambient, diffuse,
                 flags, max(row0, 0), min(row1, zbuf.shape[0]), color_buf, zbuf, image)


@kernel()
def _to_byte(x):
    # x in any range -> uint8 of clip(x, 0, 1) * 255, rounded
    if x <= 0.0:
        return np.uint8(0)
    if x >= 1.0:
        return np.uint8(255)
    return np.uint8(x * 255.0 + 0.5)


@kernel()
def _resolve_opaque(color_buf, zbuf, background, box, out):
    # The common case (no supersampling, solid background), kept branch-light.
    br, bg, bb = _to_byte(background[0]), _to_byte(background[1]), _to_byte(background[2])
    for j in range(out.shape[0]):
        for i in range(out.shape[1]):
            if box[2] <= j <= box[3] and box[0] <= i <= box[1] and zbuf[j, i] > 0.0:
                out[j, i, 0] = _to_byte(color_buf[j, i, 0])
                out[j, i, 1] = _to_byte(color_buf[j, i, 1])
                out[j, i, 2] = _to_byte(color_buf[j, i, 2])
            else:
                out[j, i, 0] = br
                out[j, i, 1] = bg
                out[j, i, 2] = bb
            if out.shape[2] == 4:
                out[j, i, 3] = np.uint8(255)


@kernel()
def _clip_add(acc, x):
    return acc + min(max(x, 0.0), 1.0)


@kernel()
def _resolve_2x2_row(color_buf, zbuf, background, box, j, out, clear):
    # Output row j of a supersampling-2 resolve over a solid background (the renderer's
    # default), with the four samples written out: the same sums in the same order as the
    # general loop, without its loop overhead. Pixels outside the box hold no sample:
    # background, without reading the buffers. ``clear``: the samples read are set to 0 (the
    # z-buffer is then empty again for the next image, without a pass of its own).
    br, bg, bb = _to_byte(background[0]), _to_byte(background[1]), _to_byte(background[2])
    ch = out.shape[2]
    w = out.shape[1]
    if box[2] <= j <= box[3]:
        i0 = min(max(box[0], 0), w)
        i1 = min(max(box[1] + 1, i0), w)
    else:
        i0 = w
        i1 = w
    for i in range(w):
        if i < i0 or i >= i1:
            out[j, i, 0] = br
            out[j, i, 1] = bg
            out[j, i, 2] = bb
            if ch == 4:
                out[j, i, 3] = np.uint8(255)
            continue
        r = 0.0
        g = 0.0
        b = 0.0
        cov = 0
        y = 2 * j
        x = 2 * i
        z00 = zbuf[y, x]
        z01 = zbuf[y, x + 1]
        z10 = zbuf[y + 1, x]
        z11 = zbuf[y + 1, x + 1]
        if clear:
            zbuf[y, x] = 0.0
            zbuf[y, x + 1] = 0.0
            zbuf[y + 1, x] = 0.0
            zbuf[y + 1, x + 1] = 0.0
        if z00 > 0.0:
            cov += 1
            r = _clip_add(r, color_buf[y, x, 0])
            g = _clip_add(g, color_buf[y, x, 1])
            b = _clip_add(b, color_buf[y, x, 2])
        if z01 > 0.0:
            cov += 1
            r = _clip_add(r, color_buf[y, x + 1, 0])
            g = _clip_add(g, color_buf[y, x + 1, 1])
            b = _clip_add(b, color_buf[y, x + 1, 2])
        if z10 > 0.0:
            cov += 1
            r = _clip_add(r, color_buf[y + 1, x, 0])
            g = _clip_add(g, color_buf[y + 1, x, 1])
            b = _clip_add(b, color_buf[y + 1, x, 2])
        if z11 > 0.0:
            cov += 1
            r = _clip_add(r, color_buf[y + 1, x + 1, 0])
            g = _clip_add(g, color_buf[y + 1, x + 1, 1])
            b = _clip_add(b, color_buf[y + 1, x + 1, 2])
        empty = 4 - cov
        out[j, i, 0] = np.uint8((r + empty * background[0]) * 0.25 * 255.0 + 0.5)
        out[j, i, 1] = np.uint8((g + empty * background[1]) * 0.25 * 255.0 + 0.5)
        out[j, i, 2] = np.uint8((b + empty * background[2]) * 0.25 * 255.0 + 0.5)
        if ch == 4:
            out[j, i, 3] = np.uint8(255)


@kernel()
def _resolve_opaque_2x2(color_buf, zbuf, background, box, out):
    for j in range(out.shape[0]):
        _resolve_2x2_row(color_buf, zbuf, background, box, j, out, False)


@kernel(F4_3, F4_2, "i8", F8_1, "b1", I8_1, U1_3)
def resolve(color_buf, zbuf, factor, background, opaque, box, out):
    """Colour buffer -> 8-bit image, averaging ``factor`` x ``factor`` blocks.

    Releases the GIL; a band of output rows ``out[j0:j1]`` resolves from
    ``color_buf[j0 * factor:j1 * factor]`` and ``zbuf[...]`` alike.

    Parameters
    ----------
    color_buf : float32 (H * factor, W * factor, 3), RGB (clipped to [0, 1] here); read only
        where ``zbuf`` > 0
    zbuf : float32 (H * factor, W * factor), > 0 where a surface was drawn (coverage)
    factor : int, supersampling factor (1 = none)
    background : float64 (3,), RGB in [0, 1] of empty samples
    opaque : bool, True: background fills empty samples and alpha is 255; False: alpha is the
        covered fraction and RGB the mean of the covered samples only (straight alpha)
    box : int64 (4,), columns i0, i1 and rows j0, j1 (inclusive) of the output pixels that can
        hold a drawn sample; the others are empty without a look at the buffers (so only the
        drawn part of the z-buffer needs clearing between images)
    out : uint8 (H, W, 4) RGBA or, when opaque, (H, W, 3) RGB, output
    """
    h = out.shape[0]
    w = out.shape[1]
    ch = out.shape[2]
    if factor == 1 and opaque:
        _resolve_opaque(color_buf, zbuf, background, box, out)
        return
    if factor == 2 and opaque:
        _resolve_opaque_2x2(color_buf, zbuf, background, box, out)
        return
    inv_n = 1.0 / (factor * factor)
    for j in range(h):
        for i in range(w):
            r = 0.0
            g = 0.0
            b = 0.0
            cov = 0
            if box[2] <= j <= box[3] and box[0] <= i <= box[1]:
                for dj in range(factor):
                    for di in range(factor):
                        y = j * factor + dj
                        x = i * factor + di
                        if zbuf[y, x] > 0.0:
                            cov += 1
                            r += min(max(color_buf[y, x, 0], 0.0), 1.0)
                            g += min(max(color_buf[y, x, 1], 0.0), 1.0)
                            b += min(max(color_buf[y, x, 2], 0.0), 1.0)
            if opaque:
                empty = factor * factor - cov
                r = (r + empty * background[0]) * inv_n
                g = (g + empty * background[1]) * inv_n
                b = (b + empty * background[2]) * inv_n
                a = 1.0
            elif cov > 0:
                r /= cov
                g /= cov
                b /= cov
                a = cov * inv_n
            else:
                r = 0.0
                g = 0.0
                b = 0.0
                a = 0.0
            out[j, i, 0] = np.uint8(r * 255.0 + 0.5)
            out[j, i, 1] = np.uint8(g * 255.0 + 0.5)
            out[j, i, 2] = np.uint8(b * 255.0 + 0.5)
            if ch == 4:
                out[j, i, 3] = np.uint8(a * 255.0 + 0.5)


@kernel(F8_2, F8_1, "f8", F8_1, "f8", F4_3, F4_2)
def draw_discs(screen, inv_depth, radius, color, depth_tolerance, color_buf, zbuf):
    """Filled discs (markers) at projected points, hidden where a surface lies in front.

    A disc is drawn where its centre is visible: its depth is at most the surface's depth at the
    centre pixel times ``1 + depth_tolerance`` (a point on the surface passes, one behind it not).

    Parameters
    ----------
    screen : float64 (P, 2), pixel (u, v) of each point
    inv_depth : float64 (P,), 1 / depth (<= 0: not drawn)
    radius : float, pixels
    color : float64 (3,), RGB in [0, 1] (unlit: markers are coloured paint)
    depth_tolerance : float, relative depth slack
    color_buf : float32 (H, W, 3), drawn into
    zbuf : float32 (H, W), read for visibility; covered pixels keep their depth
    """
    h = color_buf.shape[0]
    w = color_buf.shape[1]
    r2 = radius * radius
    for p in range(screen.shape[0]):
        q = inv_depth[p]
        if q <= 0.0:
            continue
        u, v = screen[p, 0], screen[p, 1]
        iu, iv = int(np.floor(u + 0.5)), int(np.floor(v + 0.5))
        if iu < 0 or iv < 0 or iu >= w or iv >= h:
            continue
        zs = zbuf[iv, iu]
        if zs > 0.0 and 1.0 / q > (1.0 + depth_tolerance) / zs:
            continue
        x0 = max(int(np.ceil(u - radius)), 0)
        x1 = min(int(np.floor(u + radius)), w - 1)
        y0 = max(int(np.ceil(v - radius)), 0)
        y1 = min(int(np.floor(v + radius)), h - 1)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                if (x - u) * (x - u) + (y - v) * (y - v) <= r2:
                    color_buf[y, x, 0] = color[0]
                    color_buf[y, x, 1] = color[1]
                    color_buf[y, x, 2] = color[2]
                    if zbuf[y, x] < q:
                        zbuf[y, x] = q


@kernel()
def _luma(r, g, b):
    # Y' = 16 + 219 E_Y of one 8-bit pixel, rounded (rgb_to_yuv420).
    ey = 0.299 * float(r) + 0.587 * float(g) + 0.114 * float(b)
    return np.uint8(16.0 + (219.0 / 255.0) * ey + 0.5)


@kernel()
def _chroma_pair(rgb, j, i):
    # Luma-free colour differences of pixels (j, 2i) and (j, 2i + 1), times 255, summed:
    # E_Cb = (B - E_Y) / 1.772, E_Cr = (R - E_Y) / 1.402.
    su = 0.0
    sv = 0.0
    for di in range(2):
        r = float(rgb[j, 2 * i + di, 0])
        g = float(rgb[j, 2 * i + di, 1])
        b = float(rgb[j, 2 * i + di, 2])
        ey = 0.299 * r + 0.587 * g + 0.114 * b
        su += (b - ey) * (1.0 / 1.772)
        sv += (r - ey) * (1.0 / 1.402)
    return su, sv


@kernel()
def _chroma_row(rgb, j, cu, cv):
    # Column-pair chroma sums (_chroma_pair) of row j.
    for i in range(cu.shape[0]):
        cu[i], cv[i] = _chroma_pair(rgb, j, i)


@kernel()
def _chroma_byte(s):
    # Cb or Cr = 128 + 224 E_C of a 2 x 2 block from its 1, 3, 3, 1 weighted sum (16 pixels' worth).
    return np.uint8(min(max(128.0 + (224.0 / 255.0 / 16.0) * s + 0.5, 0.0), 255.0))


@kernel(U1_3, PLANE, PLANE, PLANE)
def rgb_to_yuv420(rgb, y_plane, u_plane, v_plane):
    """8-bit RGB -> the planes of an H.264 yuv420p picture (ITU-R BT.601, limited range), so the
    encoder gets its own pixel format and converts nothing.

    Y' = 16 + 219 E_Y, Cb = 128 + 224 E_Cb, Cr = 128 + 224 E_Cr with E_Y = 0.299 R + 0.587 G
    + 0.114 B, E_Cb = (B - E_Y) / 1.772, E_Cr = (R - E_Y) / 1.402 (R, G, B in [0, 1]), each
    rounded once. The chroma of a 2 x 2 block is filtered as FFmpeg's scaler does for the
    encoder (the conversion this replaces, measured): the mean of its two columns, over rows
    2j - 1 .. 2j + 2 weighted 1, 3, 3, 1 (edge rows repeated), so the video looks the same.

    Parameters
    ----------
    rgb : uint8 (H, W, 3), H and W even
    y_plane : uint8 (H, W), output (any row stride)
    u_plane, v_plane : uint8 (H / 2, W / 2), output: Cb and Cr
    """
    h = rgb.shape[0]
    w2 = rgb.shape[1] // 2
    for j in range(h):
        for i in range(rgb.shape[1]):
            y_plane[j, i] = _luma(rgb[j, i, 0], rgb[j, i, 1], rgb[j, i, 2])
    # Column-pair sums of the last four rows (a ring: row r in slot r % 4), each row made once.
    cu = np.empty((4, w2), np.float64)
    cv = np.empty((4, w2), np.float64)
    _chroma_row(rgb, 0, cu[3], cv[3])                    # row -1 = row 0
    _chroma_row(rgb, 0, cu[0], cv[0])
    for j in range(h // 2):
        for r in (2 * j + 1, 2 * j + 2):
            _chroma_row(rgb, min(r, h - 1), cu[r % 4], cv[r % 4])
        s0, s1, s2, s3 = (2 * j + 3) % 4, (2 * j) % 4, (2 * j + 1) % 4, (2 * j + 2) % 4
        for i in range(w2):
            u_plane[j, i] = _chroma_byte(cu[s0, i] + 3.0 * cu[s1, i] + 3.0 * cu[s2, i] + cu[s3, i])
            v_plane[j, i] = _chroma_byte(cv[s0, i] + 3.0 * cv[s1, i] + 3.0 * cv[s2, i] + cv[s3, i])


@kernel()
def _resolve_yuv_row(color_buf, zbuf, background, box, clear, out, y_plane, r, cu, cv, i0, i1,
                     p0, p1, y_bg, su_bg, sv_bg):
    # Output row r resolved (_resolve_2x2_row), then its luma and column-pair chroma sums while
    # the row is in cache; columns off the box are background, whose values are known. True
    # when the whole row is background.
    _resolve_2x2_row(color_buf, zbuf, background, box, r, out, clear)
    w = out.shape[1]
    if not (box[2] <= r <= box[3]) or i0 >= i1:
        for i in range(w):
            y_plane[r, i] = y_bg
        for i in range(cu.shape[0]):
            cu[i] = su_bg
            cv[i] = sv_bg
        return True
    for i in range(2 * p0):
        y_plane[r, i] = y_bg
    for i in range(p0):
        cu[i] = su_bg
        cv[i] = sv_bg
    # Luma and the pair's chroma from one E_Y per pixel (the expressions of _luma and
    # _chroma_pair, so the same values).
    for p in range(p0, p1):
        x = 2 * p
        r0 = float(out[r, x, 0])
        g0 = float(out[r, x, 1])
        b0 = float(out[r, x, 2])
        r1 = float(out[r, x + 1, 0])
        g1 = float(out[r, x + 1, 1])
        b1 = float(out[r, x + 1, 2])
        e0 = 0.299 * r0 + 0.587 * g0 + 0.114 * b0
        e1 = 0.299 * r1 + 0.587 * g1 + 0.114 * b1
        y_plane[r, x] = np.uint8(16.0 + (219.0 / 255.0) * e0 + 0.5)
        y_plane[r, x + 1] = np.uint8(16.0 + (219.0 / 255.0) * e1 + 0.5)
        su = 0.0
        sv = 0.0
        su += (b0 - e0) * (1.0 / 1.772)
        sv += (r0 - e0) * (1.0 / 1.402)
        su += (b1 - e1) * (1.0 / 1.772)
        sv += (r1 - e1) * (1.0 / 1.402)
        cu[p] = su
        cv[p] = sv
    for i in range(2 * p1, w):
        y_plane[r, i] = y_bg
    for i in range(p1, cu.shape[0]):
        cu[i] = su_bg
        cv[i] = sv_bg
    return False


@kernel(F4_3, F4_2, F8_1, I8_1, "b1", U1_3, PLANE, PLANE, PLANE)
def resolve_yuv420(color_buf, zbuf, background, box, clear, out, y_plane, u_plane, v_plane):
    """``resolve`` (supersampling 2, solid background, RGB) and ``rgb_to_yuv420`` of its image
    in one pass over the rows: the same bytes in ``out`` and in the planes as the two calls,
    with each row converted while it is in cache and the background converted once.

    Parameters
    ----------
    color_buf, zbuf, background, box : as ``resolve`` (factor 2, opaque)
    clear : bool, set the z-buffer samples read to 0 (the next image then needs no clearing of
        its own; the depth of this one is gone)
    out : uint8 (H, W, 3), output: RGB; H and W even
    y_plane, u_plane, v_plane : as ``rgb_to_yuv420``, output
    """
    h = out.shape[0]
    w = out.shape[1]
    w2 = w // 2
    px = np.empty((1, 2, 3), np.uint8)
    for c in range(3):
        px[0, 0, c] = _to_byte(background[c])
        px[0, 1, c] = px[0, 0, c]
    y_bg = _luma(px[0, 0, 0], px[0, 0, 1], px[0, 0, 2])
    su_bg, sv_bg = _chroma_pair(px, 0, 0)
    u_bg = _chroma_byte(su_bg + 3.0 * su_bg + 3.0 * su_bg + su_bg)
    v_bg = _chroma_byte(sv_bg + 3.0 * sv_bg + 3.0 * sv_bg + sv_bg)
    # Pixel columns [i0, i1) may hold samples; column pairs [p0, p1) touch them.
    i0 = min(max(box[0], 0), w)
    i1 = min(max(box[1] + 1, i0), w)
    p0 = i0 // 2
    p1 = (i1 + 1) // 2
    cu = np.empty((4, w2), np.float64)
    cv = np.empty((4, w2), np.float64)
    plain = np.zeros(4, np.bool_)
    # The ring of rgb_to_yuv420: row r's sums in slot r % 4, row -1 = row 0.
    plain[0] = _resolve_yuv_row(color_buf, zbuf, background, box, clear, out, y_plane, 0, cu[0],
                                cv[0], i0, i1, p0, p1, y_bg, su_bg, sv_bg)
    cu[3, :] = cu[0]
    cv[3, :] = cv[0]
    plain[3] = plain[0]
    for j in range(h // 2):
        for r in (2 * j + 1, 2 * j + 2):
            k = r % 4
            if r < h:
                plain[k] = _resolve_yuv_row(color_buf, zbuf, background, box, clear, out, y_plane,
                                            r, cu[k], cv[k], i0, i1, p0, p1, y_bg, su_bg, sv_bg)
            else:                     # row h = row h - 1
                cu[k, :] = cu[(h - 1) % 4]
                cv[k, :] = cv[(h - 1) % 4]
                plain[k] = plain[(h - 1) % 4]
        s0, s1, s2, s3 = (2 * j + 3) % 4, (2 * j) % 4, (2 * j + 1) % 4, (2 * j + 2) % 4
        if plain[s0] and plain[s1] and plain[s2] and plain[s3]:
            for i in range(w2):
                u_plane[j, i] = u_bg
                v_plane[j, i] = v_bg
            continue
        for i in range(w2):
            u_plane[j, i] = _chroma_byte(cu[s0, i] + 3.0 * cu[s1, i] + 3.0 * cu[s2, i] + cu[s3, i])
            v_plane[j, i] = _chroma_byte(cv[s0, i] + 3.0 * cv[s1, i] + 3.0 * cv[s2, i] + cv[s3, i])
