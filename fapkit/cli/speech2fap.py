"""``fapkit speech2fap``: estimate mouth FAPs from speech (paper sections 4-5)."""
from __future__ import annotations

import sys

#: Inputs above this size show a progress bar (on a terminal, unless --quiet).
PROGRESS_BYTES = 5_000_000


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "speech2fap", help="estimate mouth FAPs (3, 6, 7, 12, 13 and visemes) from speech",
        description="Estimate FAPs 3, 6, 7, 12, 13 (and FAP 1 visemes) from a speech recording "
                    "with the method of Eisert, Chaudhuri and Girod: energy + 10 LPC "
                    "coefficients per 1/fps s block, a small trained network, pause decay, the "
                    "[1/4, 1/2, 1/4] filter. The default weights add two past and one future "
                    "block of context (2 frames of latency); --weights paper is the paper's "
                    "exact 11-20-15-5 network. The audio (WAV/FLAC/OGG, any rate, mono or "
                    "stereo) is streamed, so long files need little memory.")
    p.add_argument("input", help="speech audio file")
    p.add_argument("-o", "--output", required=True, help="output stream, .fap (text) or .fba (binary)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30, the rate the shipped weights were trained at; "
                        "another rate changes the block length the network sees)")
    p.add_argument("--weights", default=None,
                   help="'context' (default: the paper's network plus 2 past and 1 future block of context), 'paper' (the paper's 11 inputs), or a .npz from 'fapkit train'")
    p.add_argument("--no-visemes", action="store_true", help="do not emit FAP 1 (visemes)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def run(args) -> int:
    import os

    from ..speech.files import speech_file_to_stream

    long_file = os.path.isfile(args.input) and os.path.getsize(args.input) > PROGRESS_BYTES
    info = speech_file_to_stream(args.input, args.output, weights=args.weights, fps=args.fps,
                                 visemes=not args.no_visemes,
                                 progress=(not args.quiet) and long_file and sys.stderr.isatty())
    if not args.quiet:
        print(f"{args.output}: {info['frames']} frames at {info['fps']:g} fps "
              f"({info['duration']:.2f} s), FAPs {', '.join(str(k) for k in info['faps'])}")
    return 0
