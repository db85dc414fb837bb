"""``fapkit plot FILE [FILE2 ...] [--fap NAME ...] -o OUT.png``: FAP trajectories over time."""
from __future__ import annotations

from ._common import check_outputs


def register(sub) -> None:
    p = sub.add_parser("plot", help="plot FAP trajectories over time (overlay several streams)",
                       description="Plot FAP tracks against time in their units (FAPU, AU), one panel per "
                                   "FAP, like the paper's figures 8-11. Several files are overlaid, e.g. a "
                                   "reference and an estimate.")
    p.add_argument("files", nargs="+", metavar="FILE", help=".fap or .fba files to overlay")
    p.add_argument("--fap", action="append", metavar="NAME",
                   help="FAP name or number to plot, e.g. open_jaw or 3 (repeatable; default: the "
                        "low-level FAPs used, up to 12)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png",
                   help="image to write: .png, .pdf or .svg (the extension picks the format)")
    p.add_argument("--title", help="figure title")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import io as fio
    from ..plot import plot_sequences

    check_outputs(args.output)
    seqs = [fio.read(f) for f in args.files]
    labels = [str(f) for f in args.files]
    shown = plot_sequences(seqs, args.output, faps=args.fap, labels=labels, title=args.title)
    used = {k for s in seqs for k in s.faps_used()}
    more = "" if args.fap or used <= set(shown) else \
        f"; {len(used - set(shown))} more used, choose with --fap"
    print(f"wrote {args.output} ({len(shown)} FAPs: {', '.join(str(n) for n in shown)}{more})")
    return 0
