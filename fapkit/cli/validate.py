"""``fapkit validate FILE [--face FDP]``: range, mask and FAPU checks.

Exit status: 0 when there are no errors, 1 when there are, 2 when the file cannot be read.
"""
from __future__ import annotations

from ._common import print_json, read_with_warnings


def register(sub) -> None:
    p = sub.add_parser("validate", help="check ranges, masks, frame numbers and FAPU normalisation",
                       description="Check a FAP stream against the standard's tables: values no bitstream "
                                   "can carry (error), outside the default I-range or the typical range "
                                   "(warning), negative unidirectional FAPs, viseme/expression fields, "
                                   "frame numbers and frame rate. With --face also the face's FAPUs and how "
                                   "far the stream moves each feature point. Exit 0 = no errors, 1 = errors, "
                                   "2 = unreadable.")
    p.add_argument("file", metavar="FILE", help="a .fap or .fba file (the format is detected from the content)")
    p.add_argument("--face", metavar="FDP",
                   help="the face: an Xface .fdp file or a fapkit feature-point file")
    p.add_argument("--json", action="store_true", help="print the findings as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..validate import ERROR, WARNING, Finding, validate

    seq, fmt, warns = read_with_warnings(args.file)
    # Every line of the report starts with the file name; a reading warning need not repeat it.
    name = str(args.file)
    findings = [Finding(WARNING, None, None,
                        f"reading: {w[len(name) + 2:] if w.startswith((name + ', ', name + ': ')) else w}")
                for w in warns]
    findings += validate(seq, args.face)
    errors = sum(f.severity == ERROR for f in findings)
    n_warn = sum(f.severity == WARNING for f in findings)
    # Known before the report is printed, so a reader that stops early (``| head``) does not
    # change the exit status (see main's BrokenPipeError handler).
    args.exit_status = 1 if errors else 0
    if args.json:
        print_json({"file": args.file, "format": fmt, "errors": errors, "warnings": n_warn,
                    "findings": [f.to_dict() for f in findings]})
    else:
        for f in findings:
            if not args.quiet or f.severity == ERROR:
                print(f"{args.file}: {f}")
        print(f"{args.file}: {errors} error(s), {n_warn} warning(s), {len(seq)} frames checked")
    return args.exit_status


