"""Figures of a ``demcal fit`` calibration (matplotlib, PNG at 150 dpi, titled with what they show)."""
from __future__ import annotations

import numpy as np

from .observables import OBSERVABLES

__all__ = ["corner", "history", "predictive", "cost"]

_MARKERS = ("*", "D", "s", "^", "v", "P")


def _save(fig, path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return str(path)


def corner(result, path, references: dict) -> str:
    """Pairwise posterior draws (lower triangle) and marginal histograms (diagonal) over the prior ranges;
    ``references`` {label: {name: value}} as markers (the grid of :func:`inference.figures.corner_grid`)."""
    from ..figures import corner_grid, pyplot

    plt = pyplot()
    st, s = result.settings, result.calibration.samples
    k = len(st.names)
    thin = s[::max(1, len(s) // 3000)]

    def diagonal(a, i):
        a.hist(s[:, i], bins=40, range=(st.lower[i], st.upper[i]), color="0.4", density=True)

    def pair(a, i, j):
        a.plot(thin[:, j], thin[:, i], ".", ms=1, alpha=0.3, color="0.3")
        for (label, ref), m in zip(references.items(), _MARKERS):
            if st.names[i] in ref and st.names[j] in ref:
                a.plot(ref[st.names[j]], ref[st.names[i]], m, ms=9, mfc="none", mec="C3", label=label)

    limits = list(zip(st.lower, st.upper))
    fig, ax = corner_grid(plt, st.names, limits, diagonal, pair, size=2.6, extra_width=0.6)
    handles, labels = ax[k - 1, 0].get_legend_handles_labels() if k > 1 else ([], [])
    if handles:
        fig.legend(handles, labels, loc="upper right", frameon=False)
    fig.suptitle(f"posterior of {', '.join(st.names)} given {len(st.observables)} observables "
                 f"({result.piles} piles)", fontsize=10)
    return _save(fig, path)


def history(result, path) -> str:
    """The 94 % HDI width of each parameter, relative to its prior range, against the piles simulated."""
    import matplotlib.pyplot as plt

    h, st = result.history, result.settings
    fig, a = plt.subplots(figsize=(5.5, 3.6))
    for j, n in enumerate(st.names):
        a.plot(h["piles"], h["hdi_width"].values[:, j] / (st.upper[j] - st.lower[j]), "o-", label=n)
    a.axhline(0.5, color="0.6", ls="--", lw=1, label="half the prior range")
    a.set_xlabel("piles simulated")
    a.set_ylabel("94 % HDI width / prior range")
    a.set_ylim(0, 1.05)
    a.legend(frameon=False, fontsize=8)
    a.set_title("the loop's history: how well each parameter is known", fontsize=10)
    return _save(fig, path)


def predictive(result, lab, path) -> str:
    """Per observable: the posterior predictive of the lab's mean (histogram) against the lab's piles and mean."""
    import matplotlib.pyplot as plt

    st, pp = result.settings, result.calibration.idata.posterior_predictive
    m = len(st.observables)
    cols = min(m, 4)
    rows = -(-m // cols)
    fig, ax = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.7 * rows), squeeze=False)
    for j, q in enumerate(st.observables):
        a = ax[j // cols, j % cols]
        a.hist(np.asarray(pp[q].values).ravel(), bins=40, color="0.6", density=True, label="predictive")
        if lab.values is not None:
            a.plot(lab.values[:, j], np.zeros(len(lab.values)), "|", ms=14, color="C0", label="lab piles")
        a.axvline(lab.mean[j], color="C3", label="lab mean")
        a.set_xlabel(f"{q} ({OBSERVABLES[q].units})", fontsize=8)
        a.set_yticks([])
    for j in range(m, rows * cols):
        ax[j // cols, j % cols].axis("off")
    ax[0, 0].legend(frameon=False, fontsize=7)
    fig.suptitle("posterior predictive of the lab's mean against the lab", fontsize=10)
    return _save(fig, path)


def cost(result, path) -> str:
    """Piles and CPU-hours against the iteration."""
    import matplotlib.pyplot as plt

    h = result.history
    fig, a = plt.subplots(figsize=(5.0, 3.4))
    a.plot(h["iteration"], h["piles"], "o-", color="C0")
    a.set_xlabel("iteration")
    a.set_ylabel("piles simulated", color="C0")
    b = a.twinx()
    b.plot(h["iteration"], h["cpu_hours"], "s--", color="C1")
    b.set_ylabel("CPU-hours (process time of the DEM)", color="C1")
    a.set_title("cost of the calibration", fontsize=10)
    return _save(fig, path)
