"""``fapkit speech2fap``: estimate mouth FAPs from speech (phonetic estimator or the paper's
network, sections 4-5)."""
from __future__ import annotations

import argparse
import sys

from ..rates import FRAME_RATES
from ._common import STDOUT, add_batch_options, is_batch, number, refuse_batch_options

SPEECH_FPS = FRAME_RATES["speech"]

#: Inputs above this size show a progress bar (on a terminal, unless --quiet).
PROGRESS_BYTES = 5_000_000

# What each method costs and gives: measured on real speech (README "Speech to FAP";
# tools/compare_phonetic.py, tools/eval_speech.py, tools/bench_speech.py).
_METHODS = (
    "auto (default): without a transcript, the phonetic method with the network run on the same "
    "audio: open_jaw combines both where the mouth is open (pauses and p/b/m keep the phonetic "
    "jaw) and the lips also close where the network or the lip-closure detector hears p/b/m; "
    "with --text the phonetic "
    "alignment; with --weights the network. "
    "phonetic: pocketsphinx phone recognition (no transcript) or forced alignment of --text, "
    "then the viseme table and coarticulation -> FAPs 3, 6, 7, 12, 13, the lip FAPs (4, 5, 8-11, "
    "16, 17, 51, 52, 55-58: lips close on p b m, lower lip to the teeth on f v, rounding) and "
    "FAP 1; the mouth is neutral in pauses; audio under steady noise is cleaned before decoding. "
    "A whole-file method: frames come a stretch (up to 16 s) at a time; about 12x real time on "
    "one core including start-up for a 1-minute file (auto the same). "
    "On real recordings without a transcript (auto): open_jaw r 0.71-0.91 per set (mean 0.82), "
    "pause frames neutral 88-100 % (mean 96 %), p/b/m closed 65-89 % (mean 79 %); with --text: "
    "r 0.91-1.00, "
    "p/b/m closed "
    "87-100 %. "
    "network: the paper's small network on energy + LPC, streaming with 2 frames of latency, "
    "over 1000x real time, FAPs 3, 6, 7, 12, 13 and FAP 1 only (with a small streaming "
    "lip-closure and pause detector); on the same recordings r 0.64-0.84, pause frames "
    "neutral 90-99 %, p/b/m closed 54-87 % (mean 70 %) (tools/eval_speech.py, "
    "seven real sets, 2026-12-18).")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "speech2fap", help="estimate mouth and lip FAPs (and visemes) from speech",
        description="Estimate mouth FAPs (and FAP 1 visemes) from a speech recording. " + _METHODS +
                    " The audio (WAV/FLAC/OGG/AIFF and the other libsndfile formats, any rate, "
                    "mono or stereo) is streamed, so long files need little memory; M4A/AAC, "
                    "MP3 and the audio track of video files (MP4, MOV, MKV, ...) are read "
                    "through PyAV (pip install 'fapkit[video]').")
    p.add_argument("input", nargs="+", metavar="INPUT",
                   help="speech audio file(s); several with -o OUTDIR/ make a batch")
    p.add_argument("-o", "--output", required=True, help="output stream: .fap (text), .fba (binary) or any other registered format by its extension (.tsv, .dat, .visemes.json, ...); '-' for standard output (text formats; default fap); a folder OUTDIR/ for one output per input")
    p.add_argument("--format", metavar="NAME",
                   help="output format when the extension does not say (.csv, .json, -o -, "
                        "OUTDIR/: default fap): fap, fba, visemes-json, visemes-csv, "
                        "rhubarb-tsv, rhubarb-json, moho-dat, fap-csv, arkit-csv, blendshapes-json")
    p.add_argument("--face", metavar="FDP", help="fap-csv output in model units of this face (an Xface "
                   ".fdp or fapkit feature-point file, whose FAPU convert the values)")
    p.add_argument("--method", choices=("auto", "phonetic", "network"), default="auto",
                   help="auto (default: phonetic with the network's jaw blended in; the "
                        "alignment alone with --text; network with --weights), phonetic (whole "
                        "file) or network (streaming, fastest)")
    text = p.add_mutually_exclusive_group()
    text.add_argument("--text", help="what was said (US English): force-aligned instead of "
                                     "recognised (phonetic method)")
    text.add_argument("--text-file", help="the transcript as a plain UTF-8 text file (Rhubarb's "
                                          "dialog file)")
    text.add_argument("--transcripts", action="store_true",
                      help="each input's transcript from NAME.txt beside it, where there is one "
                           "(a batch of voice lines with their script); inputs without one are "
                           "recognised")
    p.add_argument("--fps", type=number(float, low=SPEECH_FPS.low, high=SPEECH_FPS.high), default=30.0,
                   help=f"frame rate, {SPEECH_FPS.low:g} to {SPEECH_FPS.high:g} (default 30, the rate the shipped weights were trained at; "
                        "another rate changes the block length the network sees)")
    p.add_argument("--weights", default=None,
                   help="network weights: 'context' (the default network: the paper's network plus 2 past and 1 future block of context), 'paper' (the paper's 11 inputs), or a .npz from 'fapkit train'")
    p.add_argument("--no-visemes", action="store_true", help="do not emit FAP 1 (visemes)")
    p.add_argument("--idle", action=argparse.BooleanOptionalAction, default=False,
                   help="also blinks (more at pauses), small head motion, brow raises on accents "
                        "and gaze, from the same audio (FAPs 19-26, 31-36, 48-50; default off)")
    p.add_argument("--seed", type=int, default=0, help="seed of --idle's random choices (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    add_batch_options(p, "audio files")
    p.set_defaults(func=run)


def _options(args) -> dict:
    """The estimator's options from the command line (the same for every input of a batch)."""
    from ..speech.phonetic import read_transcript
    text = read_transcript(args.text_file) if args.text_file else args.text
    return dict(method=args.method, text=text, weights=args.weights, fps=args.fps,
                visemes=not args.no_visemes, idle=args.idle, seed=args.seed,
                transcripts=args.transcripts)


def speech_one(input, output, *, format=None, progress=False, transcripts=False,
               **options) -> str:
    """One speech file to one stream (``speech_file_to_stream``); the line that reports it.
    ``transcripts``: the text of NAME.txt beside the input, where there is one. Module level,
    so that batch workers import it by name."""
    from pathlib import Path

    from ..speech.files import speech_file_to_stream
    beside = Path(input).with_suffix(".txt")
    if transcripts and beside.is_file():
        from ..speech.phonetic import read_transcript
        options = dict(options, text=read_transcript(beside))
    import os
    if isinstance(output, (str, os.PathLike)) and (str(output).lower().endswith(".glb")
                                                   or format == "glb"):
        # an animated glTF names the speech as its sidecar sound, relative to itself
        options["writer_options"] = {**(options.get("writer_options") or {}),
                                     "audio": os.path.relpath(input, os.path.dirname(os.path.abspath(output)))}
    info = speech_file_to_stream(input, output, format=format, progress=progress, **options)
    name = output if isinstance(output, str) else STDOUT
    return (f"{name}: {info['frames']} frames at {info['fps']:g} fps ({info['duration']:.2f} s), "
            f"FAPs {', '.join(str(k) for k in info['faps'])}")


def run(args) -> int:
    import os

    from ..errors import ArgumentError

    from ..io.registry import format_for_output, get_format

    options = _options(args)
    if args.transcripts and (args.method == "network" or args.weights):
        raise ArgumentError("--transcripts are for the phonetic method; the network uses none")
    batch = is_batch(args.input, args.output)
    if args.face is not None:
        from ._common import face_fapu
        named = get_format(args.format or "fap") if batch or args.output == STDOUT else \
            format_for_output(args.output, args.format)
        if named.name != "fap-csv":
            raise ArgumentError("--face applies to fap-csv output")
        options["writer_options"] = {"fapu": face_fapu(args.face)}
    if batch:
        from ._common import run_batch
        if args.text or args.text_file:
            raise ArgumentError("--text and --text-file give one recording's transcript; a "
                                "batch takes each input's from NAME.txt with --transcripts")
        fmt = get_format(args.format or "fap")
        return run_batch(args, speech_one, args.input, args.output, fmt.extensions[0],
                         dict(options, format=fmt.name))
    refuse_batch_options(args)
    [path] = args.input
    long_file = os.path.isfile(path) and os.path.getsize(path) > PROGRESS_BYTES
    progress = (not args.quiet) and long_file and sys.stderr.isatty()
    if args.output == STDOUT:
        from ._common import stdout_output
        fmt = args.format or "fap"
        with stdout_output(fmt) as out:
            line = speech_one(path, out, format=fmt, progress=progress, **options)
        report = sys.stderr                     # standard output carries the stream
    else:
        line = speech_one(path, args.output, format=args.format, progress=progress, **options)
        report = sys.stdout
    if not args.quiet:
        print(line, file=report)
    return 0
