"""``fapkit`` command entry point.

Each subcommand lives in its own module ``fapkit.cli.<name>`` exposing
``register(subparsers)``, which adds its parser and sets ``func=run`` where
``run(args) -> int`` returns the exit code. Errors reach the user as one line on stderr,
never a traceback (set FAPKIT_DEBUG=1 to see one).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from ..errors import FapkitError, FapkitWarning

# Order is the order of ``fapkit --help``.
SUBCOMMANDS = ("demo", "info", "validate", "convert", "plot", "speech2fap", "train", "render",
               "face", "video2fap")


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__
    parser = argparse.ArgumentParser(
        prog="fapkit",
        description="MPEG-4 facial animation toolkit: make, check, convert and render FAP streams.",
        epilog="Run 'fapkit COMMAND --help' for the options of one command.")
    parser.add_argument("--version", action="version", version=f"fapkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"fapkit.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"fapkit.cli.{name}":
                continue  # subcommand not part of this build
            raise
        module.register(sub)
    return parser


def _format_warning(message, category, filename, lineno, line=None):
    return f"fapkit: warning: {message}\n"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    warnings.formatwarning = _format_warning
    warnings.simplefilter("default", FapkitWarning)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into head(1) and friends: not an error
        # Point stdout at /dev/null so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("fapkit: interrupted", file=sys.stderr)
        return 130
    except (FapkitError, OSError) as exc:
        if os.environ.get("FAPKIT_DEBUG"):
            raise
        print(f"fapkit: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug in fapkit: still one line, with a way to see more
        if os.environ.get("FAPKIT_DEBUG"):
            raise
        print(f"fapkit: internal error: {type(exc).__name__}: {exc} "
              "(run with FAPKIT_DEBUG=1 for the traceback, and please report it)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
