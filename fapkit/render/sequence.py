"""``render_sequence``: animate a head with a FAP stream and write the frames.

Timing. The stream's frame ``row`` is shown from ``times[row]`` (= frame_number / fps) until the
next row's time; output frame ``k`` shows the stream at ``t0 + k / fps_out`` where ``t0`` is the
first frame's time, so ``--fps`` resamples by holding frames (a player's behaviour, and gaps in
the frame numbers are held too). Values are held as a player holds them (``FapSequence.held``):
a FAP not sent in a frame keeps its last sent value. The audio's sample at ``t0`` seconds is the
first one written, so speech and picture stay in sync whatever frame the stream starts at.
"""
from __future__ import annotations

import numpy as np

from .. import spec
from .._files import stop_if_terminated
from .._mp4 import Mp4Writer
from ..audio import AudioSource
from ..errors import ArgumentError
from ..rates import check_frame_rate
from .renderer import Renderer
from .writers import open_writer, output_kind

#: Default background: a light grey-blue that sets off skin without the glare of white.
DEFAULT_BACKGROUND = (0.80, 0.84, 0.88)


def default_head():
    """The head drawn when none is given: ``fapkit.face.generic_head()``."""
    from ..face import generic_head
    return generic_head()


def output_frame_count(seq, fps=None) -> int:
    """How many frames ``render_sequence`` writes: ``round((duration - t0) * fps)``, at least 1,
    where ``t0`` is the time of the first frame (the output starts there).

    Parameters
    ----------
    seq : FapSequence, at least one frame
    fps : float or None, output frame rate (None: the stream's), within
        ``fapkit.rates.FRAME_RATES["render"]``
    """
    if len(seq) == 0:
        raise ArgumentError("the stream has no frames to render")
    fps_out = check_frame_rate("render", seq.fps if fps is None else fps)
    with np.errstate(over="ignore", invalid="ignore"):
        span = (seq.duration - float(seq.times[0])) * fps_out
    if not np.isfinite(span):
        # A stream at a tiny rate (1e-308 fps) lasts longer than a float can count.
        raise ArgumentError(f"the stream's {len(seq)} frames at {seq.fps:g} fps last too long to "
                            "render at any frame rate")
    return max(1, int(round(span)))


def output_rows(seq, fps=None) -> np.ndarray:
    """The stream row each output frame shows, int64 (n_out,) (``output_frame_count``).

    Parameters
    ----------
    seq : FapSequence
    fps : float or None, output frame rate (None: the stream's)

    Output frame ``k`` is at ``t0 + k / fps`` seconds; it shows the last row whose time is at or
    before then.
    """
    n_out = output_frame_count(seq, fps)
    fps_out = float(seq.fps if fps is None else fps)
    times = seq.times
    t0 = float(times[0])
    t = t0 + np.arange(n_out) / fps_out
    # A small slack so that an output time equal to a frame time (up to rounding) shows it.
    rows = np.searchsorted(times, t + 1e-9 / fps_out, side="right") - 1
    return np.clip(rows, 0, len(seq) - 1)


def _held_fields(sent, fields):
    """For each row, the fields of the last row that sent FAP 1 or 2 (None before the first);
    ``sent`` is that FAP's column of ``FapSequence.last_sent_rows``."""
    return [None if s < 0 else fields[s] for s in sent]


def _run_starts(held, sent, visemes, expressions) -> np.ndarray:
    """For each row, the first row of its run of consecutive rows that show the same face:
    int64 (n,). Rows show the same face when everything the deformation reads is equal (the
    held values, which FAPs count as sent, the held viseme and expression fields), so a row
    may be drawn once for its whole run (a pause in speech is many frames of one face)."""
    n = len(held)
    same = np.zeros(n, bool)
    if n > 1:
        same[1:] = (np.all(held[1:] == held[:-1], axis=1)
                    & np.all((sent[1:] >= 0) == (sent[:-1] >= 0), axis=1))
        for fields in (visemes, expressions):
            for r in np.flatnonzero(same):
                a, b = fields[r], fields[r - 1]
                same[r] = (a is None) == (b is None) and (a is None or np.array_equal(a, b))
    rows = np.arange(n)
    return np.maximum.accumulate(np.where(same, 0, rows)) if n else rows


def _marker_points(head, extra_points):
    """(tri_ids (m,), bary (m, 3)) or a dict with those keys and optional color/radius."""
    if extra_points is None:
        return None
    if isinstance(extra_points, dict):
        tri, bary = extra_points["tri_ids"], extra_points["bary"]
        opts = {k: extra_points[k] for k in ("color", "radius") if k in extra_points}
    else:
        tri, bary = extra_points
        opts = {}
    tri = np.asarray(tri, dtype=np.int64).reshape(-1)
    bary = np.asarray(bary, dtype=np.float64).reshape(-1, 3)
    if len(tri) != len(bary):
        raise ArgumentError(f"extra_points: {len(tri)} triangle ids but {len(bary)} barycentric rows")
    return tri, bary, opts


def render_sequence(seq, out_path, head=None, size=(352, 288), view="front", fps=None, audio=None,
                    progress=True, extra_points=None, supersample=2, background=DEFAULT_BACKGROUND,
                    shading="phong", renderer=None, sample_rate=None):
    """Render a FAP stream on a head to an MP4, a GIF or a folder of PNGs.

    Parameters
    ----------
    seq : FapSequence
    out_path : path; ``.mp4`` (H.264 + AAC, needs the ``video`` extra), ``.gif``, or a folder
        (ending in ``/``, or without an extension) for ``frame_000000.png``, ...
    head : fapkit.face.HeadModel, optional; the generic head when None
    size : (width, height), pixels
    view : "front", "three-quarter" or "profile"
    fps : float, optional; output frame rate (frames are held), default the stream's
    audio : path (WAV/FLAC), float array (n,) / (n, channels) in [-1, 1] with ``sample_rate``,
        a tuple (array, sample_rate), an ``AudioSource``, or None. Muxed into an MP4 (AAC); the
        audio's time 0 is the stream's frame 0, so a stream whose first frame is later skips
        the audio before it. Audio running past the last frame is cut (AudioWarning).
    progress : bool, show a tqdm progress bar (stderr)
    extra_points : (tri_ids int (m,), bary float (m, 3)), or a dict with keys ``tri_ids``,
        ``bary`` and optional ``color`` (r, g, b) and ``radius`` (pixels); surface points
        (eq. 4) that follow the deformation and are drawn as markers
    supersample : int, anti-aliasing factor
    background : (r, g, b) in [0, 1], or None for transparent (PNG only keeps alpha)
    shading : "phong" (per-pixel light, smooth on a coarse mesh; the default for files) or
        "gouraud" (per-vertex light, faster)
    renderer : Renderer, optional; overrides size, view, supersample, background and shading
    sample_rate : int, Hz, with ``audio`` given as an array

    Returns
    -------
    the output path
    """
    from .._jit import needs_compiling
    from . import raster

    if head is None:
        head = default_head()
    rows = output_rows(seq, fps)
    fps_out = float(seq.fps if fps is None else fps)
    kind = output_kind(out_path)
    if renderer is None:
        width, height = (int(s) for s in size)
        renderer = Renderer(width, height, view=view, supersample=supersample,
                            background=background, shading=shading)
    markers = _marker_points(head, extra_points)

    t0 = float(seq.times[0])
    source = None
    if audio is not None:
        if kind != "mp4":
            source = audio  # open_writer warns that it is not used
        elif isinstance(audio, AudioSource):
            source = audio
        elif isinstance(audio, tuple) and len(audio) == 2 and sample_rate is None:
            source = AudioSource(audio[0], audio[1], start_s=t0)
        else:
            source = AudioSource(audio, sample_rate, start_s=t0)

    held = seq.held().astype(np.float64)
    sent = seq.last_sent_rows()
    visemes = _held_fields(sent[:, spec.fap("viseme").index], seq.viseme)
    expressions = _held_fields(sent[:, spec.fap("expression").index], seq.expression)
    writer = open_writer(out_path, renderer.width, renderer.height, fps_out, audio=source,
                         background=background if background is not None else (1.0, 1.0, 1.0))
    # A first run without the ahead-of-time build compiles the rasterizer (numba's JIT, about
    # 10 s, cached after): a rate measured over that pause would promise an ETA of many minutes,
    # so the bar says what is going on and starts its clock at the first frame. (The
    # deformation's small loops compile in about a second: not worth a word.)
    compiling = progress and needs_compiling(raster)
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(rows), unit="frame",
                   desc="render: compiling (first run only)" if compiling else "render")
    else:
        bar = _NoBar()       # tqdm's import is a few per cent of a short render's time
    # Rows that show the face of the row before are not drawn again (the frame is held).
    starts = _run_starts(held, sent, visemes, expressions)
    with writer, bar:
        last_row, image = -1, None
        # One image array for the whole run, drawn into in place; RGB when the output has no
        # alpha and the background is solid, so the writer has nothing to flatten.
        rgb = kind != "png" and renderer.background is not None
        frame = np.empty((renderer.height, renderer.width, 3 if rgb else 4), np.uint8)
        # An H.264 writer takes the picture in its own pixel format, filled here (BT.601, as
        # the encoder's conversion), so that nothing converts or copies it again.
        planes = writer.planes() if rgb and isinstance(writer, Mp4Writer) else None
        for row in starts[rows]:
            if row != last_row:  # held frames are drawn once
                vertices = head.deform(held[row], viseme=visemes[row], expression=expressions[row],
                                       mask=sent[row] >= 0)
                kw = {}
                if markers is not None:
                    tri, bary, opts = markers
                    kw["markers"] = head.point_positions(tri, bary, vertices)
                    if "color" in opts:
                        kw["marker_color"] = opts["color"]
                    if "radius" in opts:
                        kw["marker_radius"] = opts["radius"]
                # The yuv420p planes are filled by the draw itself (in its resolve pass).
                image = renderer.draw_head(head, vertices, out=frame, planes=planes, **kw)
                last_row = row
            if planes is not None:
                writer.write_planes()
            else:
                writer.write(image)
            stop_if_terminated()      # a signal whose exception numba's compiler swallowed
            if compiling:
                compiling = False
                bar.set_description("render", refresh=False)
                bar.reset()
            bar.update(1)
    return out_path


class _NoBar:
    """What render_sequence asks of a tqdm bar, doing nothing (``progress=False``)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def set_description(self, *a, **kw):
        pass

    def reset(self, *a, **kw):
        pass

    def update(self, *a, **kw):
        pass
