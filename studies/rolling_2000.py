"""Issue #35 at 2000 seeds (items 2 and 3), resumable; ``choices`` run 2026-12-25 (docs/repose.md), ``effects`` not yet.

    python studies/rolling_2000.py --part choices --stage plan      # item 2: the paper's unstated choices
    nice python studies/rolling_2000.py --part choices --stage run --workers 2
    python studies/rolling_2000.py --part effects --stage plan      # item 3: the three effects in both codes
    nice python studies/rolling_2000.py --part effects --stage run --workers 2
    python studies/rolling_2000.py --part choices --stage report    # (or effects; `all` runs then reports)

``--part choices`` (item 2): the paper optimum (:func:`inference.virtual.lab.default_truth`) with jaxdem's
``edem`` at 2000 seeds on the ``medium`` preset (:data:`BASE`), and one modelling choice the paper does not state
changed at a time (:data:`CHOICES`: stiffness reduction, size distribution, EDEM's formula per sphere
(``edem_sphere``, ``docs/jaxdem.md``), lift speed, rest time, cylinder diameter and so the fill), ``--packings``
packings each (default 6, shared between the variants: common random numbers). Report: the angle of each variant
and its paired difference from the base (+- s.e.), i.e. how far each choice moves the 30.2 deg of the base toward
(or away from) the paper's 25.48 deg.

``--part effects`` (item 3): friction_pw, friction_pp and rolling_friction_pp at the Plackett-Burman low and high
levels (the other two at the optimum; 6 settings) at 2000 seeds in both codes, each model pair that the torque twin
(``studies/rolling_twin.py``) showed to be the same model: jaxdem ``cdt_notorsion`` with LIGGGHTS ``cdt`` and jaxdem
``epsd2`` with LIGGGHTS ``epsd2`` (:data:`PAIRS`). Report per pair: each code's three effects (high - low, paired
s.e. over the shared packings), the difference of the codes' effects with its s.e. and ``|diff| / s.e.``
(issue #35's target: each within 2 s.e.) and the pooled level difference (target: within 1 deg).

Every store is a resumable campaign store (``<out>/<part>/<variant>.nc``, :func:`jaxdem.campaigns.run.run_campaign`):
a rerun simulates only the missing piles. Cost (``--stage plan``): ~125 core-s per jaxdem pile (measured on the
base variant) and ~255 per LIGGGHTS pile at 2000 seeds (``studies/pile_scale.py``), so ``choices`` ~2.6 core-h
(its full-stiffness variant ~6x the steps of the others) and ``effects`` ~7.6 core-h.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from studies._common import sample_stats  # noqa: E402

BASE = "medium"
#: item 2: variant name -> the preset fields it changes (the base: the medium preset with ``edem``)
#: (run in this order: the costly full-stiffness variant, ~6x the steps of the others, last)
CHOICES = {
    "base": {},
    "sizes_uniform": {"size_sd": 0.0},
    "edem_sphere": {"rolling_model": "edem_sphere"},
    "lift_slow": {"lift_speed": 0.05},
    "rest_long": {"rest_time": 1.2},
    # the paper's 100 mm cylinder holds its 2000 seeds as a ~1 mm layer (no pile: docs/repose.md); the unstated
    # choice is the fill: the 1.5-diameter fill at the packing 0.55 of loose seeds (19.2 mm) against medium's
    # 24.7 mm (1.28 D at the packing jaxdem's seeds settle to)
    "cylinder_19mm": {"cylinder_diameter": 0.0192},
    "stiffness_full": {"stiffness_scale": 1.0, "dt_fraction": 0.2},
}
#: item 3: pair name -> (jaxdem rolling model, LIGGGHTS-engine rolling model: written as LIGGGHTS' ``ROLLING``)
PAIRS = {"cdt": ("cdt_notorsion", "cdt_notorsion"), "epsd2": ("epsd2", "epsd2")}
FACTORS = ("friction_pw", "friction_pp", "rolling_friction_pp")
ANGLE = "repose_angle"
#: CPU per 2000-seed pile: jaxdem measured on choices/base.nc (2026-12-25, 121 s; pile_scale said ~370 before the
#: native kernel's later speed-ups), LIGGGHTS from studies/pile_scale.py
CORE_S = {"jaxdem": 125.0, "liggghts": 255.0}


@dataclass(frozen=True)
class Job:
    """One store: its variant name, engine, preset changes and design (DataFrame, one row per run)."""

    name: str
    engine: str
    changes: dict
    design: object
    store: Path


def optimum() -> dict:
    from inference.virtual.lab import default_truth

    return dict(default_truth().values)


def effect_design() -> pd.DataFrame:
    """The 6 settings of item 3: each factor at its PB low and high level, the other two at the optimum."""
    from inference.virtual.lab import pb_factors

    box, opt = {f.name: f for f in pb_factors()}, optimum()
    rows = [{**opt, f: float(getattr(box[f], lv)), "factor": f, "level": lv} for f in FACTORS for lv in ("low", "high")]
    return pd.DataFrame(rows)


def jobs(part: str, out: Path) -> list[Job]:
    if part == "choices":
        design = pd.DataFrame([optimum()])
        return [Job(k, "jaxdem", v, design, out / "choices" / f"{k}.nc") for k, v in CHOICES.items()]
    d = effect_design()
    return [Job(f"{pair}_{engine}", engine, {"rolling_model": models[k]}, d, out / "effects" / f"{pair}_{engine}.nc")
            for pair, models in PAIRS.items() for k, engine in enumerate(("jaxdem", "liggghts"))]


def step_factor(changes: dict) -> float:
    """Time steps of a variant per step of the base (dt ~ dt_fraction / sqrt(stiffness)), the cost's main factor;
    the slower lift's longer lift phase is not counted."""
    from jaxdem.scenarios.lifted_cylinder.config import get_preset

    base = get_preset(BASE)
    var = get_preset(BASE, **{k: v for k, v in changes.items() if hasattr(base, k)})
    return (base.dt_fraction / var.dt_fraction) * np.sqrt(var.stiffness_scale / base.stiffness_scale)


def print_plan(js, packings: int) -> None:
    total = 0.0
    for j in js:
        piles = len(j.design) * packings
        factor = step_factor(j.changes)
        total += piles * CORE_S[j.engine] * factor
        print(f"  {j.name:22s} {j.engine:8s} {piles:3d} piles x{factor:.1f} steps  {j.changes}  -> {j.store}")
    print(f"  total ~{total / 3600:.1f} core-hours (jaxdem ~{CORE_S['jaxdem']:.0f}, LIGGGHTS ~{CORE_S['liggghts']:.0f} "
          "core-s per 2000-seed pile)")


def run(js, a) -> None:
    from jaxdem.campaigns.dask import local_client
    from jaxdem.campaigns.run import run_campaign

    with local_client(a.workers) as client:
        for j in js:
            j.store.parent.mkdir(parents=True, exist_ok=True)
            design = j.design.drop(columns=[c for c in ("factor", "level") if c in j.design])
            run_campaign("lifted_cylinder", design, j.store, engine=j.engine, preset=BASE, replicates=a.packings,
                         seed=a.seed, batch_size=1, quiet=a.quiet, client=client, options={
                             "packing": "shared", **({"store_positions": False} if j.engine == "jaxdem" else {})},
                         **j.changes)


def _angles(store: Path) -> np.ndarray | None:
    """(runs, packings) angles of a store, or None where it is missing."""
    if not store.exists():
        return None
    with xr.open_dataset(store) as ds:
        return ds[ANGLE].values.astype(float)


def _paired(a: np.ndarray, b: np.ndarray) -> dict:
    """a - b over the packings both have: mean and paired s.e."""
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    return {"value": float(d.mean()) if len(d) else float("nan"),
            "se": float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan"), "n": int(len(d))}


def summarise_choices(js) -> dict:
    base = _angles(js[0].store)
    out = {}
    for j in js:
        x = _angles(j.store)
        if x is None:
            continue
        out[j.name] = {"angle": sample_stats(x[0]),
                       "minus_base": _paired(x[0], base[0]) if base is not None else None}
    return out


def summarise_effects(js) -> dict:
    d = effect_design()
    out = {}
    for j in js:
        x = _angles(j.store)
        if x is None:
            continue
        eff = {}
        for f in FACTORS:
            lo = int(np.flatnonzero((d["factor"] == f) & (d["level"] == "low"))[0])
            hi = int(np.flatnonzero((d["factor"] == f) & (d["level"] == "high"))[0])
            eff[f] = _paired(x[hi], x[lo])
        out[j.name] = {"effects": eff, "level": sample_stats(x.ravel())}
    for pair in PAIRS:
        jd, lg = out.get(f"{pair}_jaxdem"), out.get(f"{pair}_liggghts")
        if jd and lg:
            out[f"{pair}_difference"] = {
                "effects": {f: {"value": jd["effects"][f]["value"] - lg["effects"][f]["value"],
                                "se": float(np.hypot(jd["effects"][f]["se"], lg["effects"][f]["se"]))}
                            for f in FACTORS},
                "level": {"value": jd["level"]["mean"] - lg["level"]["mean"],
                          "se": float(np.hypot(jd["level"]["se"], lg["level"]["se"]))}}
    return out


def report(part: str, s: dict) -> str:
    lines = [f"# Issue #35 at 2000 seeds: {part}", "", "Command: `python studies/rolling_2000.py "
             + " ".join(sys.argv[1:]) + "`", ""]
    if part == "choices":
        lines += ["| variant | changes | angle (deg) | minus base (paired) |", "|---|---|---|---|"]
        for k, c in s.items():
            m = c["minus_base"]
            diff = f"{m['value']:+.2f} +- {m['se']:.2f} (n {m['n']})" if m else "-"
            lines.append(f"| {k} | {CHOICES[k]} | {c['angle']['mean']:.2f} +- {c['angle']['se']:.2f} | {diff} |")
        return "\n".join(lines) + "\n"
    lines += ["| store | " + " | ".join(FACTORS) + " | level (deg) |", "|---|---|---|---|---|"]
    for k, c in s.items():
        cells = []
        for f in FACTORS:
            e = c["effects"][f]
            z = f" ({abs(e['value']) / e['se']:.1f} s.e.)" if k.endswith("difference") and e["se"] > 0 else ""
            cells.append(f"{e['value']:+.2f} +- {e['se']:.2f}{z}")
        lv = c["level"]
        level = f"{lv['mean']:.2f} +- {lv['se']:.2f}" if "mean" in lv else f"{lv['value']:+.2f} +- {lv['se']:.2f}"
        lines.append(f"| {k} | " + " | ".join(cells) + f" | {level} |")
    return "\n".join(lines) + "\n"


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--part", choices=("choices", "effects"), required=True)
    p.add_argument("--stage", choices=("plan", "run", "report", "all"), default="plan")
    p.add_argument("--packings", type=int, default=6)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    # committed (no final positions): the study outlasts a session and resumes from the stores in git
    p.add_argument("--out", type=Path, default=ROOT / "studies" / "results" / "rolling_2000")
    a = p.parse_args(argv)
    if a.packings < 2 or a.workers < 1:
        p.error("--packings must be >= 2 and --workers >= 1")
    return a


def main(argv=None) -> int:
    a = parse(argv)
    js = jobs(a.part, a.out)
    if a.stage == "plan":
        print_plan(js, a.packings)
        return 0
    if a.stage in ("run", "all"):
        run(js, a)
    if a.stage in ("report", "all"):
        s = summarise_choices(js) if a.part == "choices" else summarise_effects(js)
        (a.out / a.part).mkdir(parents=True, exist_ok=True)
        (a.out / a.part / "summary.json").write_text(json.dumps(s, indent=1))
        text = report(a.part, s)
        (a.out / a.part / "report.md").write_text(text)
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
