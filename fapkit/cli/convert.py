"""``fapkit convert IN OUT``: between the text ``.fap`` and the binary ``.fba`` formats."""
from __future__ import annotations

import warnings

from .. import io as fio
from ..errors import FapkitError, FapkitWarning


def register(sub) -> None:
    p = sub.add_parser("convert", help="convert between .fap text and .fba bitstream",
                       description="Read IN (format detected from its content) and write OUT in the format "
                                   "its extension names (.fap text in the canonical form, .fba MPEG-4 "
                                   "bitstream). The output is written to a temporary file and renamed "
                                   "into place.")
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    p.add_argument("--format", choices=["fap", "fba"], help="output format (default: from OUT's extension)")
    g = p.add_argument_group(".fba options")
    g.add_argument("--fap-quant", type=int, metavar="Q",
                   help="quantiser 0..31 (0 = lossless); default: the encoder's default")
    g.add_argument("--i-interval", type=int, metavar="N", help="an I-plane at least every N planes")
    g.add_argument("--bitrate", type=float, metavar="BPS",
                   help="pick the quantiser for this target bit rate (bit/s)")
    p.set_defaults(func=run)


def run(args) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("default", FapkitWarning)
        seq = fio.read(args.input)
    fmt = fio.registry.format_for_output(args.output, args.format)
    kw = {}
    for name in ("fap_quant", "i_interval", "bitrate"):
        value = getattr(args, name)
        if value is not None:
            if fmt.name != "fba":
                raise FapkitError(f"--{name.replace('_', '-')} applies to .fba output only")
            kw[name] = value
    fio.write(seq, args.output, format=fmt.name, **kw)
    print(f"{args.input} -> {args.output} ({fmt.name}, {len(seq)} frames)")
    return 0
