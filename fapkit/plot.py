"""FAP trajectories over time, like the paper's figures 8-11.

``plot_sequences`` draws one panel per FAP (in its unit: FAPU or AU) with every given sequence
overlaid, so an estimate can be compared with a reference. matplotlib runs headless (Agg).
"""
from __future__ import annotations

import numpy as np

from . import spec
from .io.registry import atomic_output


def _default_faps(seqs) -> list:
    used = sorted({k for s in seqs for k in s.faps_used() if k >= spec.FIRST_LOW_LEVEL})
    return used[:12]


def plot_sequences(seqs, out_path, faps=None, labels=None, title=None, dpi=110):
    """Plot FAP tracks of one or more sequences against time and save a PNG (or PDF/SVG).

    Parameters
    ----------
    seqs : FapSequence or list of FapSequence
        Overlaid in every panel (e.g. reference and estimate).
    out_path : path or binary file object; the extension picks the image format (PNG default).
    faps : list of FAP numbers or names, optional
        One panel each; by default the low-level FAPs used (at most 12).
    labels : list of str, optional, one per sequence (legend).
    title : str, optional

    Returns
    -------
    list of int, the FAP numbers plotted.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not isinstance(seqs, (list, tuple)):
        seqs = [seqs]
    numbers = [spec.fap(f).number for f in faps] if faps else _default_faps(seqs)
    if not numbers:
        numbers = []
    labels = list(labels) if labels else [s.name for s in seqs]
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
    if not numbers:
        axes[0, 0].text(0.5, 0.5, "no low-level FAPs in the stream", ha="center", va="center",
                        transform=axes[0, 0].transAxes)
    axes[-1, 0].set_xlabel("time (s)")
    if len(seqs) > 1 or labels != [s.name for s in seqs]:
        axes[0, 0].legend(fontsize=8, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fmt = str(getattr(out_path, "name", out_path)).rsplit(".", 1)[-1].lower()
    with atomic_output(out_path) as f:
        fig.savefig(f, dpi=dpi, format=fmt if fmt in ("png", "pdf", "svg") else "png")
    plt.close(fig)
    return numbers
