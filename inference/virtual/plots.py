"""Figures of the virtual calibration (matplotlib, Agg, PNG): corner plot of the posteriors with the
truth, the RSM optimum and its solution set; the steepest-ascent path; the active loop's history; the
simulated angles at the estimates against the lab's observation."""
from __future__ import annotations

import numpy as np

from inference.figures import RC, corner_grid, pyplot

__all__ = ["corner_plot", "ascent_plot", "history_plot", "check_plot"]

LABEL = {"friction_pw": r"$\mu_s$ seed-steel (S5, -)", "friction_pp": r"$\mu_s$ seed-seed (S6, -)",
         "rolling_friction_pp": r"$\mu_r$ seed-seed (S7, -)", "rolling_friction_pw": r"$\mu_r$ seed-steel (S9, -)",
         "restitution_pp": "e seed-seed (S4, -)", "restitution_pw": "e seed-steel (S8, -)",
         "poisson_ratio": "Poisson's ratio (S1, -)", "density": r"density (S2, kg m$^{-3}$)",
         "youngs_modulus": "Young's modulus (S3, Pa)"}



def corner_plot(cal, path, truth: dict, rsm_optimum: dict | None = None, solution_set=None, overlay=None,
                labels=("angle", "angle + bulk density"), title=None, max_points=3000):
    """Corner plot of ``cal`` (grey), optionally ``overlay`` (a second posterior, blue contours), with
    the truth (black cross / lines), the RSM optimum (red star) and its solution set (orange points);
    RSM entries are drawn only for parameters the RSM has."""
    plt = pyplot()
    names = list(cal.names)
    s = cal.samples
    lo, hi = cal.prior.lower, cal.prior.upper
    rng = np.random.default_rng(0)
    if solution_set is not None and len(solution_set) > max_points:
        solution_set = solution_set.iloc[rng.choice(len(solution_set), max_points, replace=False)]

    def diagonal(ax, j):
        ax.hist(s[:, j], bins=40, range=(lo[j], hi[j]), density=True, color="0.6", histtype="stepfilled",
                label=f"posterior ({labels[0]})")
        if overlay is not None:
            ax.hist(overlay.samples[:, j], bins=40, range=(lo[j], hi[j]), density=True, color="tab:blue",
                    histtype="step", lw=1.2, label=f"posterior ({labels[1]})")
        ax.axvline(truth[names[j]], color="k", lw=1.3, ls="--", label=r"truth $\theta^*$")
        if rsm_optimum is not None and names[j] in rsm_optimum:
            ax.axvline(rsm_optimum[names[j]], color="tab:red", lw=1.3, label="RSM optimum")

    def pair(ax, i, j):
        h, xe, ye = np.histogram2d(s[:, j], s[:, i], bins=30, range=[[lo[j], hi[j]], [lo[i], hi[i]]])
        ax.pcolormesh(xe, ye, h.T, cmap="Greys", shading="flat", rasterized=True)
        if overlay is not None:
            h2, xe2, ye2 = np.histogram2d(overlay.samples[:, j], overlay.samples[:, i], bins=30,
                                          range=[[lo[j], hi[j]], [lo[i], hi[i]]])
            xc, yc = 0.5 * (xe2[1:] + xe2[:-1]), 0.5 * (ye2[1:] + ye2[:-1])
            if h2.max() > 0:
                ax.contour(xc, yc, h2.T, levels=np.array([0.1, 0.5]) * h2.max(), colors="tab:blue", linewidths=0.9)
        both = rsm_optimum is not None and names[i] in rsm_optimum and names[j] in rsm_optimum
        if solution_set is not None and both and len(solution_set):
            ax.plot(solution_set[names[j]], solution_set[names[i]], ".", ms=1.0, color="tab:orange", alpha=0.5,
                    label="RSM solution set")
        if both:
            ax.plot(rsm_optimum[names[j]], rsm_optimum[names[i]], "*", color="tab:red", ms=10, mec="k", mew=0.5,
                    label="RSM optimum")
        ax.plot(truth[names[j]], truth[names[i]], "X", color="k", ms=8, mec="w", mew=0.8, label=r"truth $\theta^*$")

    with plt.rc_context(RC):
        fig, axes = corner_grid(plt, names, list(zip(lo, hi)), diagonal, pair, size=2.4, extra_width=0.6,
                                label=lambda n: LABEL.get(n, n))
        handles = {}
        for ax in axes.ravel():
            for hd, lb in zip(*ax.get_legend_handles_labels()):
                handles.setdefault(lb, hd)
        if overlay is not None:
            from matplotlib.lines import Line2D
            handles[f"posterior ({labels[1]}), 10/50 % contours"] = Line2D([], [], color="tab:blue")
        fig.suptitle(title or "Posterior of the contact parameters (box: PB levels)", x=0.02, ha="left")
        fig.tight_layout(rect=(0, 0, 1, 0.97))
        fig.legend(handles.values(), handles.keys(), loc="upper right", bbox_to_anchor=(0.98, 0.93), frameon=False)
        fig.savefig(path)
        plt.close(fig)
    return str(path)


def ascent_plot(ascent_ds, path, observed, observed_sd=None):
    """Silhouette angle along the steepest-ascent path against the observation."""
    plt = pyplot()
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(4.2, 3.0))
        st = ascent_ds["run"].values
        ax.plot(st, ascent_ds["repose_angle"].values, "o-", color="k", label="DEM (replicate mean)")
        b = int(np.flatnonzero(ascent_ds["best"].values)[0])
        ax.plot(st[b], ascent_ds["repose_angle"].values[b], "s", ms=10, mfc="none", mec="tab:red", label="closest step")
        ax.axhline(observed, color="tab:green", label=f"observed {observed:.2f} deg")
        if observed_sd is not None and np.isfinite(observed_sd):
            ax.axhspan(observed - observed_sd, observed + observed_sd, color="tab:green", alpha=0.15,
                       label="+- 1 lab s.d.")
        ax.set_xlabel("steepest-ascent step (equal steps across the PB box)")
        ax.set_ylabel("silhouette repose angle (deg)")
        ax.legend(frameon=False)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return str(path)


def history_plot(history, path, replicates: int = 1):
    """94 % HDI width of each parameter (relative to the box) over the active loop's iterations."""
    plt = pyplot()
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(4.4, 3.0))
        n = history["n_runs"].values * replicates
        for p in history.parameter.values:
            ax.plot(n, history["hdi_width"].sel(parameter=p).values, "o-", label=LABEL.get(str(p), str(p)))
        ax.set_xlabel("DEM piles simulated")
        ax.set_ylabel("94 % HDI width (natural units)")
        ax.legend(frameon=False, fontsize=7)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return str(path)


def check_plot(entries, path, observed, observed_sd, quantity="silhouette repose angle", units="deg"):
    """Simulated piles at each method's estimate (``entries``: label -> values) against the observation
    mean +- 2 lab s.d."""
    plt = pyplot()
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(5.2, 0.5 * len(entries) + 1.6))
        for i, (lab, v) in enumerate(entries.items()):
            v = np.asarray(v, float)
            ax.plot(v, np.full(v.size, i), "o", color="k", ms=4, label="one pile" if i == 0 else None)
            if np.isfinite(v).any():
                ax.plot(np.nanmean(v), i, "|", color="tab:red", ms=16, mew=2, label="mean" if i == 0 else None)
        ax.axvline(observed, color="tab:green")
        ax.axvspan(observed - 2 * observed_sd, observed + 2 * observed_sd, color="tab:green", alpha=0.15,
                   label="observed mean +- 2 s.d.")
        ax.set_yticks(range(len(entries)))
        ax.set_yticklabels(list(entries))
        ax.set_ylim(-0.6, len(entries) - 0.4)
        ax.set_xlabel(f"{quantity} ({units})")
        # one row above the axes, clear of the piles
        fig.legend(*ax.get_legend_handles_labels(), frameon=False, loc="upper center", ncol=3)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / fig.get_figheight()))
        fig.savefig(path)
        plt.close(fig)
    return str(path)
