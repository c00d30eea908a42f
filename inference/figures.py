"""Figure set-up shared by the plotting modules (:mod:`inference.calibration.plots`,
:mod:`inference.virtual.plots`): the paper-size style, the Agg backend, and the corner-plot grid."""
from __future__ import annotations

from typing import Callable, Sequence

__all__ = ["RC", "pyplot", "corner_grid"]

#: matplotlib style of every figure (9 pt text, 150 dpi PNG)
RC = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
      "legend.fontsize": 8, "savefig.dpi": 150, "figure.dpi": 100}


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def corner_grid(plt, names: Sequence[str], limits: Sequence[tuple], diagonal: Callable, pair: Callable, *,
                size: float = 2.3, extra_width: float = 0.0, label: Callable = str):
    """A ``k x k`` corner grid (call inside ``plt.rc_context(RC)``): the upper triangle off,
    ``diagonal(ax, j)`` on the diagonal, ``pair(ax, i, j)`` below it (x: parameter j, y: parameter i);
    axis limits from ``limits`` (one ``(low, high)`` per name), labels ``label(name)`` on the outer axes
    only.  Returns ``(fig, axes)``."""
    k = len(names)
    fig, axes = plt.subplots(k, k, figsize=(size * k + extra_width, size * k), squeeze=False)
    for i in range(k):
        for j in range(k):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                diagonal(ax, j)
                ax.set_yticks([])
            else:
                pair(ax, i, j)
                ax.set_ylim(*limits[i])
                if j == 0:
                    ax.set_ylabel(label(names[i]))
                else:
                    ax.set_yticklabels([])
            ax.set_xlim(*limits[j])
            if i == k - 1:
                ax.set_xlabel(label(names[j]))
            else:
                ax.set_xticklabels([])
    return fig, axes
