"""Simulation-based calibration (Talts et al. 2018) of a calibration method on an emulator (issue #38, item 2).

For truth ``i`` (drawn from the prior, seeded ``seed + i``): ``n_lab`` emulated lab piles at the truth, then the
method with the emulator as its simulator and a pile budget; the method returns posterior draws (or, for a
method without a posterior, an interval).  Recorded per truth and parameter: the rank of the truth among
``n_rank`` thinned draws (uniform on 0..n_rank when the posterior is calibrated), whether the truth lies in the
central 50 / 90 / 94 % intervals and the 94 % HDI, the error ``|median - truth| / range`` and, from the method's
history, the error against the piles spent.  Every finished truth is appended to ``out/sbc.nc`` atomically, so a
killed run resumes with the missing truths only.

The statistics: :func:`coverage_table` (empirical coverage, a chi-square test of the rank histogram's uniformity,
median error).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import xarray as xr

__all__ = ["EmulatedSimulator", "MethodResult", "run_sbc", "coverage_table", "rank_uniformity"]

LEVELS = (0.5, 0.9, 0.94)


class EmulatedSimulator:
    """``simulator(plan, new_points) -> runs Dataset`` of :func:`inference.fit.loop.run_fit`, the piles drawn from
    ``emulator`` (noise seeded by ``seed`` and the run id: a resumed fit sees the same piles);
    ``cpu_seconds_per_pile`` the DEM's cost of one pile, so the fit's CPU-hours are those of the DEM."""

    def __init__(self, emulator, seed: int, cpu_seconds_per_pile: float = 0.0):
        self.emulator, self.seed, self.cost = emulator, int(seed), float(cpu_seconds_per_pile)
        self.calls = 0

    def piles(self, X, run_ids) -> np.ndarray:
        out = np.empty((len(X), len(self.emulator.observables)))
        for i, (x, r) in enumerate(zip(np.atleast_2d(X), run_ids)):
            out[i] = self.emulator.sample(x[None], np.random.default_rng([self.seed, int(r)]))[0]
        return out

    def __call__(self, plan: pd.DataFrame, new_points=None) -> xr.Dataset:
        self.calls += 1
        names, obs = self.emulator.names, self.emulator.observables
        X = plan[list(names)].to_numpy(float)
        Y = self.piles(X, plan["run"].to_numpy())
        data = {q: (("run", "replicate"), Y[:, [j]]) for j, q in enumerate(obs)}
        data.update({n: ("run", X[:, k]) for k, n in enumerate(names)})
        data["cpu_seconds"] = (("run", "replicate"), np.full((len(X), 1), self.cost))
        return xr.Dataset(data, coords={"run": plan["run"].to_numpy(), "replicate": [0]})


@dataclass
class MethodResult:
    """What a method returns for one truth: ``draws`` (n, k) posterior draws (None: no posterior),
    ``interval`` {level: (lo (k,), hi (k,))} where the method states intervals without draws, ``estimate`` (k,),
    ``piles``, ``cpu_hours``, ``trace`` [(piles, estimate (k,))] the estimate as the budget was spent."""

    draws: np.ndarray | None
    estimate: np.ndarray
    piles: int
    cpu_hours: float
    trace: list
    interval: dict | None = None
    hdi94: tuple | None = None
    notes: str = ""


def _row(res: MethodResult, truth, lower, upper, n_rank: int, rng) -> dict:
    from inference.calibration.posterior import hdi

    k = len(truth)
    rank = np.full(k, -1)
    inside = {lv: np.zeros(k, bool) for lv in LEVELS}
    in_hdi = np.zeros(k, bool)
    width = np.full(k, np.nan)
    if res.draws is not None and len(res.draws) >= n_rank:
        idx = rng.choice(len(res.draws), n_rank, replace=False)
        rank = (res.draws[idx] < truth[None]).sum(0)
        for lv in LEVELS:
            lo, hi = np.quantile(res.draws, [0.5 - lv / 2, 0.5 + lv / 2], axis=0)
            inside[lv] = (lo <= truth) & (truth <= hi)
        h = np.array([hdi(res.draws[:, j]) for j in range(k)])
        in_hdi = (h[:, 0] <= truth) & (truth <= h[:, 1])
        width = (h[:, 1] - h[:, 0]) / (upper - lower)
    elif res.interval:
        for lv, (lo, hi) in res.interval.items():
            inside[lv] = (np.asarray(lo) <= truth) & (truth <= np.asarray(hi))
        if res.hdi94 is not None:
            in_hdi = (np.asarray(res.hdi94[0]) <= truth) & (truth <= np.asarray(res.hdi94[1]))
            width = (np.asarray(res.hdi94[1]) - np.asarray(res.hdi94[0])) / (upper - lower)
    err = np.abs(np.asarray(res.estimate) - truth) / (upper - lower)
    return {"rank": rank, **{f"in_{int(lv * 100)}": inside[lv] for lv in LEVELS}, "in_hdi94": in_hdi,
            "error": err, "hdi_width": width, "piles": res.piles, "cpu_hours": res.cpu_hours,
            "trace": json.dumps([[int(p), list(map(float, e))] for p, e in res.trace]), "notes": res.notes}


def _one_truth(method: Callable, emulator, i: int, *, n_lab: int, budget: int, seed: int, n_rank: int, out: Path,
               draw: Callable) -> tuple:
    """Truth ``i`` of :func:`run_sbc`: ``(i, truth, row, seconds)``.  Everything random is seeded by ``seed`` and
    ``i`` alone, so a truth gives the same row whichever process runs it and in whatever order."""
    from inference.fit import lab_from_values

    rng = np.random.default_rng([int(seed), i])
    truth = draw(rng)
    lab_sim = EmulatedSimulator(emulator, seed=10_000_000 + 1000 * int(seed) + i)
    piles = lab_sim.piles(np.repeat(truth[None], n_lab, 0), np.arange(n_lab))
    lab = lab_from_values(dict(zip(emulator.observables, piles.T)), f"SBC truth {i}", "emulated")
    t0 = time.time()
    res = method(emulator, lab, budget, int(seed) * 100_000 + i, out / f"truth_{i:04d}")
    return i, truth, _row(res, truth, emulator.lower, emulator.upper, n_rank, rng), time.time() - t0


def _uniform_draw(lower, upper):
    return lambda rng: lower + (upper - lower) * rng.random(len(lower))


def run_sbc(method: Callable, emulator, out, *, n_truths: int, n_lab: int, budget: int, seed: int = 0,
            n_rank: int = 99, method_name: str = "", progress: bool = True, prior_draw: Callable | None = None,
            attrs: dict | None = None, client=None) -> xr.Dataset:
    """SBC of ``method(emulator, lab, budget, seed, workdir) -> MethodResult`` over ``n_truths`` truths into
    ``out/sbc.nc`` (resumable: finished truths are kept).  ``prior_draw(rng) -> (k,)`` (default: uniform over the
    emulator's box).  ``client``: a :class:`distributed.Client` to run the truths on its workers (each truth one
    task, written as it finishes; the rows are those of a serial run, truth by truth)."""
    from tqdm.auto import tqdm

    from jaxdem.campaigns.store import write_atomic

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "sbc.nc"
    done = _upgrade(xr.open_dataset(path).load()) if path.exists() else None
    have = set(done["truth"].values.tolist()) if done is not None else set()
    names = list(emulator.names)
    todo = [i for i in range(n_truths) if i not in have]
    kw = dict(n_lab=n_lab, budget=budget, seed=seed, n_rank=n_rank, out=out,
              draw=prior_draw or _uniform_draw(emulator.lower, emulator.upper))
    bar = tqdm(total=n_truths, initial=n_truths - len(todo), desc=f"SBC {method_name}", unit="truth",
               disable=not progress)
    if client is None:
        results = (_one_truth(method, emulator, i, **kw) for i in todo)
    else:
        from distributed import as_completed

        futures = [client.submit(_one_truth, method, emulator, i, **kw, pure=False)
                   for i in todo]
        results = (f.result() for f in as_completed(futures))
    for i, truth, row, seconds in results:
        ds = _dataset([i], [truth], [row], names, seconds)
        done = ds if done is None else xr.concat([done, ds], dim="truth").sortby("truth")
        done.attrs.update({"method": method_name, "n_lab": n_lab, "budget": budget, "seed": seed, "n_rank": n_rank,
                           "lower": json.dumps(list(map(float, emulator.lower))),
                           "upper": json.dumps(list(map(float, emulator.upper))),
                           "emulator": json.dumps(emulator.describe()), **(attrs or {})})
        write_atomic(done, path)
        bar.update(1)
    bar.close()
    return done


def _upgrade(done: xr.Dataset) -> xr.Dataset:
    """A store written before ``hdi_width`` and ``notes`` were recorded gets them empty (NaN, "")."""
    if "hdi_width" not in done:
        done["hdi_width"] = (("truth", "parameter"), np.full((done.sizes["truth"], done.sizes["parameter"]), np.nan))
    done["trace"] = done["trace"].astype(object)  # stored traces as variable-length strings (see _dataset)
    if "notes" not in done:
        done["notes"] = ("truth", np.array([""] * done.sizes["truth"], dtype=object))
    return done


def _dataset(ids, truths, rows, names, seconds) -> xr.Dataset:
    T = np.array(truths)
    d = {"truth_value": (("truth", "parameter"), T),
         "rank": (("truth", "parameter"), np.array([r["rank"] for r in rows])),
         "error": (("truth", "parameter"), np.array([r["error"] for r in rows]),
                   {"long_name": "|estimate - truth| / prior range"}),
         "hdi_width": (("truth", "parameter"), np.array([r["hdi_width"] for r in rows]),
                       {"long_name": "94 % HDI width / prior range"}),
         "notes": ("truth", [str(r.get("notes", "")) for r in rows]),
         "piles": ("truth", [r["piles"] for r in rows]), "cpu_hours": ("truth", [r["cpu_hours"] for r in rows]),
         # variable-length strings: a fixed width (numpy's "<U...", set by the first truth) cut later, longer traces
         "trace": ("truth", np.array([r["trace"] for r in rows], dtype=object)),
         "seconds": ("truth", [seconds] * len(rows))}
    for k in [k for k in rows[0] if k.startswith("in_")]:
        d[k] = (("truth", "parameter"), np.array([r[k] for r in rows]).astype(np.int8))
    return xr.Dataset(d, coords={"truth": ids, "parameter": names})


def rank_uniformity(ranks, n_rank: int, bins: int = 10) -> float:
    """p-value of a chi-square test that the ranks (0..n_rank) are uniform, over ``bins`` equal bins."""
    from scipy.stats import chisquare

    r = np.asarray(ranks)
    r = r[r >= 0]
    if len(r) < bins:
        return float("nan")
    counts = np.histogram(r, bins=bins, range=(-0.5, n_rank + 0.5))[0]
    return float(chisquare(counts).pvalue)


def coverage_table(ds: xr.Dataset) -> pd.DataFrame:
    """Per parameter: coverage of the 50 / 90 / 94 % intervals and the 94 % HDI, the rank test's p, the median
    error, over the truths of ``ds``."""
    rows = []
    for p in ds["parameter"].values.tolist():
        s = ds.sel(parameter=p)
        row = {"parameter": p, "truths": int(ds.sizes["truth"])}
        for k in [k for k in ds.data_vars if k.startswith("in_")]:
            row[k.replace("in_", "cover_")] = float(s[k].mean())
        row["rank_p"] = rank_uniformity(s["rank"].values, int(ds.attrs.get("n_rank", 99)))
        row["median_error"] = float(s["error"].median())
        if "hdi_width" in s:  # stores written before the width was recorded lack it
            row["median_hdi_width"] = float(s["hdi_width"].median())
        rows.append(row)
    return pd.DataFrame(rows)
