"""``fapkit render``: draw a FAP stream on a head and write an MP4, a GIF or PNG frames."""
from __future__ import annotations

import argparse
import sys

from ..errors import FapkitError

DESCRIPTION = """\
Animate a head with a FAP stream (.fap text or .fba binary) and write the result:
  OUT.mp4  H.264 video with the speech audio (--audio) muxed in sync (needs fapkit[video])
  OUT.gif  animated GIF
  DIR/     one PNG per frame (frame_000000.png, ...), transparent with --transparent
The generic head is used unless --face names another (any mesh with MPEG-4 feature points:
its FAPU come from its own feature points, so the same stream animates any face).
"""


def _size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 352x288, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got {text!r}")
    return w, h


def _positive(kind):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
        return v
    return parse


def register(subparsers) -> None:
    from ..render.renderer import VIEWS
    p = subparsers.add_parser("render", help="render a FAP stream to MP4, GIF or PNG frames",
                              description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="IN", help="FAP stream (.fap or .fba)")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="OUT.mp4, OUT.gif, or a folder DIR/ for PNG frames")
    p.add_argument("--audio", metavar="WAV", help="speech audio to mux into an MP4; its time 0 is the "
                   "stream's frame 0, so a stream starting later skips the audio before it")
    p.add_argument("--face", metavar="FILE", help="head to animate instead of the generic head: a "
                   "mesh (.obj/.ply/.glb/.off) or a CANDIDE-3 .wfm file")
    p.add_argument("--face-points", metavar="FILE", help="its feature points (.fpt or Xface .fdp); "
                   "default: FILE's name with .fpt or .fdp beside it")
    p.add_argument("--size", type=_size, default=(352, 288), metavar="WxH",
                   help="image size in pixels (default 352x288, CIF)")
    p.add_argument("--view", choices=tuple(VIEWS), default="front", help="camera direction (default front)")
    p.add_argument("--fps", type=_positive(float), metavar="N",
                   help="output frame rate (frames are held); default the stream's")
    p.add_argument("--supersample", type=_positive(int), default=2, metavar="N",
                   help="anti-aliasing: draw N times larger and average (default 2; 1 = off)")
    p.add_argument("--shading", choices=("phong", "gouraud"), default="phong",
                   help="light per pixel (default, smoother) or per vertex (faster)")
    p.add_argument("--transparent", action="store_true",
                   help="transparent background (PNG frames; MP4/GIF get white)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import fapkit
    from ..render import render_sequence
    from ..render.sequence import DEFAULT_BACKGROUND

    seq = fapkit.read(args.input)
    head = None
    if args.face_points and not args.face:
        raise FapkitError("--face-points goes with --face")
    if args.face:
        try:
            from ..face import load_head
        except ImportError:
            raise FapkitError("--face needs fapkit.face.load_head, which this build lacks") from None
        head = load_head(args.face, args.face_points)
    out = render_sequence(seq, args.output, head=head, size=args.size, view=args.view,
                          fps=args.fps, audio=args.audio,
                          progress=not args.quiet and sys.stderr.isatty(),
                          supersample=args.supersample, shading=args.shading,
                          background=None if args.transparent else DEFAULT_BACKGROUND)
    if not args.quiet:
        print(f"wrote {out}", file=sys.stderr)
    return 0
