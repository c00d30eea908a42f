"""The model-discrepancy term of the cross-code virtual calibration: how far jaxdem may be from the lab's code.

When the lab's piles come from another code (``--lab-engine liggghts``) the calibrated simulator (jaxdem) is
not the lab: even at the truth its mean angle differs from the lab's by a bias ``delta``.  The Bayesian
procedure then computes every posterior twice (decided before any run): without a discrepancy term and with
one, ``y_obs = mu(theta) + delta_q + noise`` per observed quantity ``q`` (the silhouette angle and the bulk
density of the settled fill), ``delta_q ~ N(0, s_delta_q^2)`` independent of ``theta`` and of each other,
marginalised analytically: ``s_delta_q^2`` is added to the variance of the observed mean
(:class:`inference.calibration.likelihood.GaussianLikelihood`, ``discrepancy_variance``).

The scale ``s_delta`` comes from the twin's measured differences (:data:`TWIN`, written by
``benchmarks/lifted_cylinder_liggghts.py``: the same settings simulated by jaxdem and by LIGGGHTS on
replicate packings), :func:`twin_differences` and :func:`discrepancy_from_twin`; the rule (:data:`RULE`):

* per setting k: ``d_k`` = LIGGGHTS mean - jaxdem mean of the quantity, its standard error
  ``se_k = sqrt(sd_L^2 / n_L + sd_J^2 / n_J)``;
* ``s_delta = sqrt(mean_k d_k^2)``, the RMS of the per-setting mean differences.  Since
  ``E[d_k^2] = s^2 + se_k^2`` this RMS holds the standard errors of the differences as well as the bias: an
  upper estimate of the bias s.d. on purpose (a few settings of a few piles cannot separate the two; the
  moment estimate ``sqrt(max(0, mean d^2 - mean se^2))`` is reported beside it);
* a quantity the twin did not measure (the bulk density, until the benchmark stores it per pile) gets the
  angle's relative discrepancy: ``s_delta_q = s_delta_angle x (the lab's observed mean of q / the lab's
  observed mean angle)``, flagged ``assumed`` in the report;
* ``--discrepancy-sd`` / ``--discrepancy-sd-density`` override the rule.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .lab import ANGLE, DENSITY

__all__ = ["TWIN", "RULE", "Discrepancy", "twin_differences", "discrepancy_from_twin", "resolve_discrepancy"]

ROOT = Path(__file__).resolve().parents[2]
#: the twin's measured jaxdem-LIGGGHTS comparison on the reduced preset
TWIN = ROOT / "benchmarks" / "results" / "lifted_cylinder_liggghts_reduced.json"
#: the rule, in words (the report quotes it)
RULE = ("s_delta = RMS over the twin's settings of the per-setting mean difference LIGGGHTS - jaxdem "
        "(sqrt(mean_k d_k^2); it includes the differences' standard errors, E d_k^2 = s^2 + se_k^2: an upper "
        "estimate of the bias s.d. on purpose); a quantity the twin did not measure gets the angle's relative "
        "discrepancy: s_delta_q = s_delta_angle x lab mean of q / lab mean angle")
CODES = ("jaxdem", "liggghts")


@dataclass
class Discrepancy:
    """The discrepancy s.d. per observed quantity (``repose_angle``, ``bulk_density``) and how each was set.

    ``sd``: quantity -> s.d. in its units, None for one the twin did not measure (then :meth:`for_lab` gives it
    the angle's relative discrepancy); ``how``: quantity -> ``"twin"``, ``"override"`` or ``"assumed"``;
    ``details``: the twin's per-setting numbers per quantity."""

    sd: dict
    how: dict
    rule: str = RULE
    source: str = ""
    details: dict = field(default_factory=dict)

    def for_lab(self, lab) -> dict:
        """Quantity -> s.d. for this lab observation; one without its own s.d. gets the angle's relative
        discrepancy: ``sd_angle / |lab angle mean| x |lab mean of q|``."""
        a = float(self.sd["repose_angle"])
        out = {"repose_angle": a}
        q = DENSITY
        out[q] = (float(self.sd[q]) if self.sd.get(q) is not None
                  else a / abs(float(lab["repose_angle_mean"])) * abs(float(lab[f"{q}_mean"])))
        return out

    def as_dict(self) -> dict:
        return {"sd": self.sd, "how": self.how, "rule": self.rule, "source": self.source, "details": self.details}


def _pile_values(data: dict, i: int, code: str, key: str) -> list:
    """The finite ``key`` values of the twin's piles ``<code>/s<i>_r<r>``."""
    out = []
    for name, pile in (data.get("piles") or {}).items():
        c, _, rest = name.partition("/")
        if c == code and rest.startswith(f"s{i}_r") and key in pile and pile[key] is not None:
            v = float(pile[key])
            if np.isfinite(v):
                out.append(v)
    return out


def twin_differences(data: dict, key: str = ANGLE) -> dict:
    """The twin's per-setting comparison of ``key`` (a per-pile value of its ``piles``), in settings order.

    Returns ``{"settings": [...], "mean_jaxdem", "mean_liggghts", "n_jaxdem", "n_liggghts", "difference",
    "se"}`` (lists), or an empty dict where fewer than two piles per code of some setting carry ``key``
    (then the key is not measured: use another).  The angle falls back to the twin's ``angles`` lists (the
    geometric angle) where the piles hold no silhouette angle; ``quantity`` says which was read."""
    labels = list(data.get("settings") or data.get("angles") or {})
    rows = []
    for i, lab in enumerate(labels):
        v = {c: _pile_values(data, i, c, key) for c in CODES}
        if key == ANGLE and min(len(x) for x in v.values()) < 2 and lab in (data.get("angles") or {}):
            v = {c: [float(x) for x in data["angles"][lab].get(c, []) if x is not None] for c in CODES}
            key_used = "repose_angle (the twin's geometric angle; no silhouette angle stored)"
        else:
            key_used = key
        if min(len(x) for x in v.values()) < 2:
            return {}
        rows.append((lab, v, key_used))
    if not rows:
        return {}
    m = {c: [float(np.mean(r[1][c])) for r in rows] for c in CODES}
    n = {c: [len(r[1][c]) for r in rows] for c in CODES}
    se = [float(np.sqrt(sum(np.var(r[1][c], ddof=1) / len(r[1][c]) for c in CODES))) for r in rows]
    return {"quantity": rows[0][2], "settings": [r[0] for r in rows], "mean_jaxdem": m["jaxdem"],
            "mean_liggghts": m["liggghts"], "n_jaxdem": n["jaxdem"], "n_liggghts": n["liggghts"],
            "difference": [a - b for a, b in zip(m["liggghts"], m["jaxdem"])], "se": se}


def _rule(diff: dict) -> dict:
    """:data:`RULE` on one quantity's differences: the s.d. and the numbers beside it."""
    d, se = np.asarray(diff["difference"], float), np.asarray(diff["se"], float)
    ms_d, ms_se = float(np.mean(d**2)), float(np.mean(se**2))
    return {**diff, "sd": float(np.sqrt(ms_d)), "rms_difference": float(np.sqrt(ms_d)),
            "rms_se": float(np.sqrt(ms_se)), "moment_estimate": float(np.sqrt(max(0.0, ms_d - ms_se)))}


def discrepancy_from_twin(path=TWIN) -> Discrepancy:
    """:data:`RULE` applied to the twin's measured comparison at ``path``.

    Raises
    ------
    FileNotFoundError
        No twin measurement at ``path``.
    ValueError
        It holds no angle measured by both codes on at least two piles per setting.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no twin measurement at {path} (run benchmarks/lifted_cylinder_liggghts.py, or "
                                "pass --discrepancy-sd DEG)")
    data = json.loads(path.read_text())
    ang = twin_differences(data, ANGLE)
    if not ang:
        raise ValueError(f"{path} holds no angle measured by both codes on >= 2 piles per setting: pass "
                         "--discrepancy-sd DEG")
    details = {"repose_angle": _rule(ang)}
    den = twin_differences(data, DENSITY)
    if den:
        details[DENSITY] = _rule(den)
    sd = {q: (details[q]["sd"] if q in details else None) for q in ("repose_angle", DENSITY)}
    how = {q: ("twin" if q in details else "assumed") for q in ("repose_angle", DENSITY)}
    src = f"{path.name} (preset {data.get('preset', '?')}, {data.get('replicates', '?')} piles per setting and code)"
    return Discrepancy(sd=sd, how=how, source=src, details=details)


def resolve_discrepancy(angle_sd=None, density_sd=None, twin=TWIN) -> Discrepancy:
    """The study's discrepancy: :func:`discrepancy_from_twin`, each quantity overridden where its s.d. is
    given (the twin is then not needed for it).

    Raises
    ------
    ValueError
        An s.d. that is not a finite number >= 0, or no twin measurement and no ``angle_sd``.
    """
    try:
        d = discrepancy_from_twin(twin)
    except (FileNotFoundError, ValueError) as exc:
        if angle_sd is None:
            raise ValueError(str(exc)) from None
        d = Discrepancy(sd={"repose_angle": None, DENSITY: None}, how={"repose_angle": "override",
                                                                       DENSITY: "assumed"}, source="none")
    for q, v in (("repose_angle", angle_sd), (DENSITY, density_sd)):
        if v is not None:
            v = float(v)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"a discrepancy s.d. must be a finite number >= 0, got {v:g}")
            d.sd[q], d.how[q] = v, "override"
    return d
