"""Which small pile could stand in for the 2000-seed pile (issue #38, item 3b)? A low-fidelity pile helps a
multi-fidelity surrogate only where its effects TRACK the high-fidelity ones: the same sign and about the same
size for every calibrated parameter, on the observables the lab has. This module reads the pile-scale study's
effects (``studies/results/pile_scale/effects.csv``: per pile size, rolling model, factor and observable, the
PB high - low effect and its paired standard error over shared packings) and says, per factor and observable,
how far each small size's effect is from the reference size's:

    z = (effect_small - effect_ref) / sqrt(se_small^2 + se_ref^2)

(the two sizes' piles are independent, so their errors add), the ratio effect_small / effect_ref, and whether
it *tracks*. Observables with a length (pile height, base radius) grow with the pile, so their effects are
compared RELATIVE to each size's level at the optimum (``levels``; an AR(1) link f_high = rho f_low + delta
absorbs a scale, not a change of the effects' pattern). It tracks: |z| <= ``z_max`` (default 2) AND the
small effect acts (|effect| / se >= 2) with the reference's sign whenever the reference effect acts. A size
tracks a factor when it tracks it on every observable given.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["effect_tracking", "tracking_summary"]


def effect_tracking(effects: pd.DataFrame, model: str, observables, reference: int = 2000,
                    z_max: float = 2.0, relative=(), levels: dict | None = None) -> pd.DataFrame:
    """One row per (small size, factor, observable) of ``effects`` for rolling ``model``: both effects and
    their s.e., ``z``, ``ratio``, ``small_acts``, ``ref_acts``, ``tracks``. ``effects`` has the columns
    n_seeds, model, factor, observable, effect, se_paired (the pile-scale study's ``effects.csv``); the
    observables in ``relative`` are divided (effect and s.e.) by ``levels[(n_seeds, observable)]``, the size's
    mean at the optimum (then ``scaled`` is True on their rows)."""
    need = {"n_seeds", "model", "factor", "observable", "effect", "se_paired"}
    missing = need - set(effects.columns)
    if missing:
        raise ValueError(f"effects table lacks the columns {sorted(missing)} (allowed: the pile-scale effects.csv)")
    e = effects[(effects.model == model) & effects.observable.isin(list(observables))]
    if e.empty:
        raise ValueError(f"no effects for model={model!r} and observables {list(observables)} in the table "
                         f"(models there: {sorted(effects.model.unique())})")
    ref = e[e.n_seeds == reference].set_index(["factor", "observable"])
    if ref.empty:
        raise ValueError(f"no effects at the reference size n_seeds={reference} for model={model!r} "
                         f"(sizes there: {sorted(e.n_seeds.unique())})")
    relative = set(relative)
    if relative and levels is None:
        raise ValueError("relative observables need the levels {(n_seeds, observable): mean at the optimum}")

    def scaled(row, n, obs):
        k = levels[(int(n), obs)] if obs in relative else 1.0
        return float(row.effect) / k, float(row.se_paired) / k

    rows = []
    for _, s in e[e.n_seeds != reference].iterrows():
        key = (s.factor, s.observable)
        if key not in ref.index:
            continue
        (se_, ss_), (re_, rs_) = scaled(s, s.n_seeds, s.observable), scaled(ref.loc[key], reference, s.observable)
        s = s.copy()
        r = ref.loc[key].copy()
        s["effect"], s["se_paired"], r["effect"], r["se_paired"] = se_, ss_, re_, rs_
        se = float(np.hypot(s.se_paired, r.se_paired))
        z = (s.effect - r.effect) / se if se > 0 else np.inf
        ref_acts = abs(r.effect) >= 2 * r.se_paired
        small_acts = abs(s.effect) >= 2 * s.se_paired
        same_sign = np.sign(s.effect) == np.sign(r.effect)
        tracks = bool(abs(z) <= z_max and (not ref_acts or (small_acts and same_sign)))
        rows.append({"n_seeds": int(s.n_seeds), "factor": s.factor, "observable": s.observable,
                     "effect": float(s.effect), "se": float(s.se_paired), "effect_ref": float(r.effect),
                     "se_ref": float(r.se_paired), "z": float(z),
                     "ratio": float(s.effect / r.effect) if r.effect else np.nan,
                     "small_acts": bool(small_acts), "ref_acts": bool(ref_acts), "tracks": tracks,
                     "scaled": s.observable in relative})
    return pd.DataFrame(rows).sort_values(["n_seeds", "factor", "observable"]).reset_index(drop=True)


def tracking_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per (small size, factor): whether it tracks on every observable of ``table``
    (:func:`effect_tracking`), the largest |z| and the observables where it does not."""
    out = []
    for (n, f), g in table.groupby(["n_seeds", "factor"]):
        bad = g.loc[~g.tracks, "observable"].tolist()
        out.append({"n_seeds": int(n), "factor": f, "tracks": not bad, "max_abs_z": float(np.max(np.abs(g.z))),
                    "not_on": ", ".join(bad)})
    return pd.DataFrame(out)
