"""FAP trajectories over time, like the paper's figures 8-11.

``plot_sequences`` draws one panel per FAP (in its unit: FAPU or AU) with every given sequence
overlaid, so an estimate can be compared with a reference. matplotlib runs headless (Agg).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import spec
from .errors import EncodeError, UnknownFormatError
from ._files import atomic_output

#: Image formats by extension (matplotlib's names); a file object without a name gets PNG.
IMAGE_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
#: Panels drawn when no FAPs are named.
MAX_DEFAULT_PANELS = 12


def _default_faps(seqs) -> list:
    used = {k for s in seqs for k in s.faps_used()}
    low = sorted(k for k in used if k >= spec.FIRST_LOW_LEVEL)
    # A stream of visemes/expressions only still has something to show: FAP 1/2's blend or
    # intensity (the panels the high-level branch below draws).
    return (low or sorted(used))[:MAX_DEFAULT_PANELS]


def _image_format(out_path) -> str:
    name = getattr(out_path, "name", out_path)
    if not isinstance(name, (str, Path)):
        return "png"
    ext = Path(name).suffix.lower()
    if ext not in IMAGE_FORMATS:
        raise UnknownFormatError(f"{name}: cannot tell the image format from the extension "
                                 f"{ext or '(none)'}; use one of {', '.join(IMAGE_FORMATS)}")
    return IMAGE_FORMATS[ext]


def plot_sequences(seqs, out_path, faps=None, labels=None, title=None, dpi=110):
    """Plot FAP tracks of one or more sequences against time and save a PNG (or PDF/SVG).

    Parameters
    ----------
    seqs : FapSequence or list of FapSequence
        Overlaid in every panel (e.g. reference and estimate).
    out_path : path or binary file object
        The extension (.png, .pdf or .svg) picks the image format; a file object without a
        name gets PNG.
    faps : list of FAP numbers or names, optional
        One panel each, in the order given (a repeated FAP once); by default the low-level
        FAPs used (at most 12), or FAP 1/2 when a stream uses only those.
    labels : list of str, optional, one per sequence (legend).
    title : str, optional

    Returns
    -------
    list of int, the FAP numbers plotted.

    Raises
    ------
    UnknownFormatError
        ``out_path`` has an extension other than .png, .pdf, .svg (nothing is written).
    EncodeError
        No FAP is named and the sequences use none: there is nothing to plot.
    """
    fmt = _image_format(out_path)
    if not isinstance(seqs, (list, tuple)):
        seqs = [seqs]
    # Named FAPs in the order given, each once.
    numbers = list(dict.fromkeys(spec.fap(f).number for f in faps)) if faps else _default_faps(seqs)
    labels = list(labels) if labels else [s.name for s in seqs]
    if not numbers:
        names = ", ".join(str(label) for label in labels if label) or "the stream"
        raise EncodeError(f"nothing to plot: no FAP is set in any frame of {names}")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = max(1, len(numbers))
    fig, axes = plt.subplots(rows, 1, figsize=(9, 1.9 * rows + 0.8), sharex=True, squeeze=False)
    for ax, number in zip(axes[:, 0], numbers):
        f = spec.fap(number)
        for seq, label in zip(seqs, labels):
            if f.is_high_level:
                field = 2 if number == 1 else 1  # viseme_blend / expression_intensity1
                arr = seq.viseme if number == 1 else seq.expression
                y = np.ma.MaskedArray(arr[:, field], mask=~seq.mask[:, f.index])
            else:
                y = seq.track(number)
            ax.plot(seq.times, y, lw=1.2, label=label)
        unit = f.unit or ("blend" if number == 1 else "intensity")
        ax.set_ylabel(f"{unit}", fontsize=8)
        ax.set_title(f"FAP {number} {f.name}", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    # matplotlib skips empty labels and ones starting with "_" (and warns when none is left).
    shown = [label for label in labels if label and not str(label).startswith("_")]
    if shown and (len(seqs) > 1 or labels != [s.name for s in seqs]):
        axes[0, 0].legend(fontsize=8, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        with atomic_output(out_path) as f:
            fig.savefig(f, dpi=dpi, format=fmt)
    finally:
        plt.close(fig)
    return numbers
