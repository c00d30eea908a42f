"""The virtual lab: a hidden truth theta*, its "measured" repose angle and bulk density, and the one
door through which every calibration procedure reaches the DEM.

Truth.  By default theta* is the paper's optimum for friction_pw / friction_pp / rolling_friction_pp
(Tao et al. 2023: 0.310, 0.424, 0.085, :data:`inference.paper.published.PAPER`) and the Plackett-Burman
centre for the six others (the centre of the levels of the paper's Table 2,
:func:`surrogate.paper_data.pb_levels_used`; Young's modulus converted from MPa to Pa).

Lab.  theta* is simulated on ``lab_replicates`` packings of their own (packing seeds no procedure ever
uses).  The measured angle is what a lab photographs: the whole-pile silhouette angle
(``repose_angle_silhouette`` of :func:`jaxdem.scenarios.lifted_cylinder.simulate_repose`, the photo routine on rendered
views of the whole pile), its mean and s.d. over the replicates (as the paper's ten photos).  The lab also
weighs the settled fill: :func:`settled_bulk_density` = seed mass / (cylinder cross-section x fill
height), the cup-and-balance bulk density (stored by jaxdem as ``bulk_density`` since it exists; derived
here from the fill height for older stores).

DEM door.  :class:`DemRunner` runs a design through :func:`jaxdem.campaigns.run.run_campaign` into one
netCDF store per stage (``<root>/<stage>.nc``), with independent packings for every run and replicate
(``packing="per_run"``: seed ``stage_seed + 1000 run + replicate``; each stage has its own seed block,
:class:`StageSeeds`), so an interrupted study resumes without redoing a finished batch, and the
replicates of a stage are true replicates.  With ``simulate=False`` (``--report-only``) it refuses to
run anything and raises :class:`MissingRuns` when a stage is not complete on disk.

Lab engine.  The lab's piles may come from another code than the calibration's (``engine`` of
:class:`DemRunner`, :func:`lab_runner`): ``"liggghts"`` runs the truth as LIGGGHTS 3.8 piles (the
lifted-cylinder twin, :mod:`jaxdem.scenarios.lifted_cylinder.liggghts`) into its own store
``<root>/lab_liggghts.nc`` (the engine is part of the store's identity, the finished piles are kept in
``lab_liggghts.nc.piles/``: resumable), while every stage of the procedures stays jaxdem.  Both codes run the
same configuration (the same rolling model: ``cdt``, which both have; :func:`check_lab_engine`).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd
import xarray as xr

__all__ = ["BAYES_FACTORS", "PARAMETER_NAMES", "Truth", "default_truth", "draw_truths", "pb_factors", "pb_centre",
           "paper_optimum", "settled_bulk_density", "stage_observables", "StageSeeds", "DemRunner", "MissingRuns",
           "design_frame", "lab_observation", "lab_runner", "check_lab_engine", "LAB_ENGINES", "ANGLE", "DENSITY"]

#: The paper's three calibrated factors (S5, S6, S7; Table 4/5): the factors the Bayesian procedure
#: calibrates by default (the screening's verdict of the paper, not of our own PB runs).
BAYES_FACTORS = ("friction_pw", "friction_pp", "rolling_friction_pp")
#: the lab's repose angle: whole-pile silhouette (camera view), degrees
ANGLE = "repose_angle_silhouette"
#: the lab's bulk density of the settled fill, kg m-3
DENSITY = "bulk_density"
_MPA = {"youngs_modulus": 1e6}  # paper tables print MPa; the DEM takes Pa
#: the codes the lab's piles may come from (the calibration itself always runs jaxdem)
LAB_ENGINES = ("jaxdem", "liggghts")


def _parameters():
    from jaxdem.scenarios import get_scenario

    return get_scenario("lifted_cylinder").parameters


PARAMETER_NAMES = ("poisson_ratio", "density", "youngs_modulus", "restitution_pp", "friction_pw", "friction_pp",
                   "rolling_friction_pp", "restitution_pw", "rolling_friction_pw")


def pb_factors(levels: str = "table2"):
    """The nine Plackett-Burman factors in SI units (:class:`surrogate.coding.Factor`).

    ``levels="table2"`` (default): the levels the paper's Table 2 actually uses
    (:func:`surrogate.paper_data.pb_levels_used`; restitution_pp and rolling_friction_pw 0.05/0.20);
    ``"table1"``: Table 1 as printed (0.10-0.20 and 0.05-0.17 for those two)."""
    from surrogate.coding import Factor
    from surrogate.paper_data import load_table1, pb_levels_used

    if levels not in ("table1", "table2"):
        raise ValueError(f"levels must be 'table1' or 'table2', got {levels!r}")
    lv = pb_levels_used() if levels == "table2" else load_table1()
    P = _parameters()
    out = []
    for n in PARAMETER_NAMES:
        s = _MPA.get(n, 1.0)
        out.append(Factor(n, float(lv["low"].sel(factor=n)) * s, float(lv["high"].sel(factor=n)) * s, P[n].units))
    return out


def pb_centre(levels: str = "table2") -> dict:
    """Centre of the PB box, SI units."""
    return {f.name: f.centre for f in pb_factors(levels)}


def paper_optimum() -> dict:
    """The paper's calibrated optimum (friction_pw, friction_pp, rolling_friction_pp), a published
    reference value (:data:`inference.paper.published.PAPER`)."""
    from inference.paper.published import PAPER

    return {n: float(v) for n, v in PAPER["optimum"].items()}


@dataclass
class Truth:
    """The hidden parameter set theta* (all nine parameters, SI units)."""

    values: dict
    label: str = "truth"
    how: str = ""

    def __post_init__(self):
        from jaxdem.scenarios import get_scenario

        validate_parameters = get_scenario("lifted_cylinder").validate

        missing = [n for n in PARAMETER_NAMES if n not in self.values]
        if missing:
            raise ValueError(f"truth lacks {missing}")
        validate_parameters({n: self.values[n] for n in PARAMETER_NAMES})
        self.values = {n: float(self.values[n]) for n in PARAMETER_NAMES}

    def vector(self, names: Sequence[str]) -> np.ndarray:
        return np.array([self.values[n] for n in names], float)

    def to_dataset(self) -> xr.Dataset:
        P = _parameters()
        ds = xr.Dataset({"truth": ("parameter", self.vector(PARAMETER_NAMES))},
                        coords={"parameter": list(PARAMETER_NAMES),
                                "units": ("parameter", [P[n].units for n in PARAMETER_NAMES]),
                                "paper_symbol": ("parameter", [P[n].symbol for n in PARAMETER_NAMES])})
        ds["truth"].attrs["long_name"] = "hidden parameter set theta* of the virtual lab (SI units)"
        ds.attrs.update(label=self.label, how=self.how)
        return ds


def default_truth(overrides: dict | None = None, levels: str = "table2") -> Truth:
    """Paper optimum for S5-S7, PB centre for the rest, then ``overrides`` ({name: value}, SI)."""
    v = {**pb_centre(levels), **paper_optimum()}
    bad = [n for n in (overrides or {}) if n not in PARAMETER_NAMES]
    if bad:
        raise ValueError(f"unknown parameter(s) {bad} in the truth; allowed: {list(PARAMETER_NAMES)}")
    v.update({n: float(x) for n, x in (overrides or {}).items()})
    how = "paper optimum for friction_pw/friction_pp/rolling_friction_pp, PB centre for the rest"
    if overrides:
        how += "; set: " + ", ".join(f"{n}={x:g}" for n, x in overrides.items())
    return Truth(v, "truth_00", how)


def draw_truths(k: int, *, seed: int = 0, overrides: dict | None = None, factors: Sequence[str] = BAYES_FACTORS,
                levels: str = "table2") -> list:
    """``k`` truths: the first is :func:`default_truth`, the others draw ``factors`` uniformly inside
    the PB box (seeded: ``numpy.random.default_rng([seed, 13, i])``) with the rest at the PB centre."""
    if int(k) < 1:
        raise ValueError(f"need at least one truth, got {k}")
    out = [default_truth(overrides, levels)]
    box = {f.name: f for f in pb_factors(levels)}
    for i in range(1, int(k)):
        rng = np.random.default_rng([int(seed), 13, i])
        v = pb_centre(levels)
        for n in factors:
            v[n] = float(rng.uniform(box[n].low, box[n].high))
        out.append(Truth(v, f"truth_{i:02d}", f"{', '.join(factors)} uniform in the PB box "
                                                f"(rng [seed={seed}, 13, {i}]), rest at the PB centre"))
    return out


# ---------------------------------------------------------------------------------------------------
# observables of a simulated pile
# ---------------------------------------------------------------------------------------------------

def _template_from_config(cfg: dict):
    from jaxdem.physics import shapes

    name = cfg.get("template", "green_onion_seed")
    if name == "green_onion_seed":
        return shapes.green_onion_seed()
    if name.startswith("sphere:"):
        return shapes.sphere(float(name.split(":", 1)[1]))
    raise ValueError(f"unknown seed template {name!r}")


def settled_bulk_density(ds: xr.Dataset, height: str = "auto") -> xr.DataArray:
    """Bulk density (kg m-3) of the settled fill of every pile of a :func:`simulate_repose` Dataset:
    seed mass / (pi D^2 / 4 x fill height), D the cylinder's inner diameter (attrs ``config``).

    The Dataset's own ``bulk_density`` (computed by jaxdem at the end of the settle phase from
    ``fill_level``, :func:`jaxdem.scenarios.lifted_cylinder.build.fill_of`) is returned where it is
    stored and finite and ``height`` is ``"auto"`` or ``"level"``; otherwise (stores written before it,
    or ``height="top"``) it is derived here from the stored heights and piles:

    ``height``: ``"level"`` the levelled top of the fill (``fill_level``, what a lab reads after levelling
    the cup with a strickle), ``"top"`` the top of the highest seed (``fill_height``; a seed standing proud
    lowers the density), ``"auto"`` (default) ``fill_level`` where every pile has it (stores written since
    it exists), else ``fill_height`` for all; the choice is in the result's attrs ``fill_height_used``.

    The seed mass is density x solid volume; the solid volume of a pile is
    ``V_template * sum(r^3) / sum(r_template^3)`` over its stored sub-sphere radii, exact for seeds that
    are the template scaled by a per-seed size factor (volume ~ factor^3), whatever the sphere order."""
    if height not in ("auto", "level", "top"):
        raise ValueError(f"height must be 'auto', 'level' or 'top', got {height!r}")
    if height in ("auto", "level") and DENSITY in ds and bool(np.isfinite(ds[DENSITY].values).all()):
        rho = ds[DENSITY].astype(float)
        rho.attrs.update(units="kg m-3", fill_height_used="fill_level", source="stored by jaxdem")
        return rho
    if height == "auto":
        height = "level" if "fill_level" in ds and bool(np.isfinite(ds["fill_level"].values).all()) else "top"
    h_var = {"level": "fill_level", "top": "fill_height"}[height]
    for v in ("sphere_radius", h_var, "density"):
        if v not in ds:
            raise ValueError(f"the dataset has no {v!r}: cannot compute the settled bulk density")
    cfg = json.loads(ds.attrs["config"])
    t = _template_from_config(cfg)
    r3 = (ds["sphere_radius"].astype(float) ** 3).sum("sphere")
    solid = t.volume * r3 / float(np.sum(np.asarray(t.radii, float) ** 3))  # m^3, (run, replicate)
    area = math.pi * float(cfg["cylinder_diameter"]) ** 2 / 4.0
    rho = ds["density"] * solid / (area * ds[h_var])
    rho.attrs.update(units="kg m-3",
                     long_name=f"bulk density of the settled fill (seed mass / cylinder area x {h_var})",
                     fill_height_used=h_var, source="derived from the stored fill height and piles")
    return rho


def stage_observables(ds: xr.Dataset) -> xr.Dataset:
    """The DEM Dataset with ``bulk_density`` added (angle: :data:`ANGLE`)."""
    out = ds.copy()
    out[DENSITY] = settled_bulk_density(ds)
    return out


# ---------------------------------------------------------------------------------------------------
# the DEM door
# ---------------------------------------------------------------------------------------------------

class MissingRuns(RuntimeError):
    """A stage's runs are not (all) on disk and the runner may not simulate (report-only)."""


@dataclass(frozen=True)
class StageSeeds:
    """Seed blocks of the packings: stage ``kind`` of truth ``t`` uses packing seeds
    ``base + 10_000_000 t + 1_000_000 block(kind) + 1000 run + replicate`` (``packing="per_run"``);
    with run ids below 1000 no two stages, truths or replicates share a packing."""

    base: int = 0
    BLOCKS = {"pb": 1, "ascent": 2, "bbd": 3, "verify": 4, "bayes": 5, "ppc": 6, "retry": 7, "lab": 9}

    def seed(self, kind: str, truth_index: int = 0) -> int:
        if kind not in self.BLOCKS:
            raise ValueError(f"unknown stage kind {kind!r}; allowed {sorted(self.BLOCKS)}")
        return int(self.base) + 10_000_000 * int(truth_index) + 1_000_000 * self.BLOCKS[kind]


def design_frame(points, names: Sequence[str], fixed: dict, run_offset: int = 0) -> pd.DataFrame:
    """A campaign design: ``points`` (n, k) natural values of ``names``, the other parameters from
    ``fixed``; ``run`` ids ``run_offset ..``."""
    points = np.atleast_2d(np.asarray(points, float))
    df = pd.DataFrame({n: np.full(len(points), float(fixed[n])) for n in PARAMETER_NAMES if n not in names})
    for j, n in enumerate(names):
        df[n] = points[:, j]
    df = df[list(PARAMETER_NAMES)]
    df.insert(0, "run", np.arange(run_offset, run_offset + len(points)))
    return df


@dataclass
class DemRunner:
    """Every DEM run of a study, through resumable campaign stores (see module docstring).

    ``batch_size``: DEM copies (points x replicates) per batched call; the campaign batch is
    ``max(1, batch_size // replicates)`` points.  ``config``:
    :class:`~jaxdem.scenarios.lifted_cylinder.config.ReposeConfig` changes.
    ``campaign_kwargs``: passed on to :func:`~jaxdem.campaigns.run.run_campaign` (e.g. ``client=``).
    ``workers``: Dask workers behind ``campaign_kwargs["client"]``; a stage's batch of points is then cut
    into ``workers`` campaign batches (one Dask task each) so that every worker has one at a time.
    ``packing="shared"`` (``--quick`` only): every stage uses the same packings (seed ``seeds.base``,
    replicate r -> ``base + r``), so the DEM's compiled programs are reused across batches of equal
    size; the lab is then NOT independent of the procedures: machinery checks only.
    ``engine``: the code of :func:`~jaxdem.campaigns.run.run_campaign` (``"jaxdem"``; another one, e.g. the
    lab's ``"liggghts"``, writes its stores as ``<stage>_<engine>.nc``); ``engine_options`` its own options
    (``liggghts``, ``liggghts_timeout``, ``jobs``).  ``store_positions=False``: no final positions in the
    stores (small enough to commit; nothing can be re-measured from them)."""

    root: Path
    preset: object = "reduced"
    config: dict = field(default_factory=dict)
    batch_size: int = 8
    seeds: StageSeeds = field(default_factory=StageSeeds)
    truth_index: int = 0
    simulate: bool = True
    quiet: bool = True
    measure_image: bool = True
    store_positions: bool = True
    packing: str = "per_run"
    campaign_kwargs: dict = field(default_factory=dict)
    workers: int = 1
    log: Callable = print
    engine: str = "jaxdem"
    engine_options: dict = field(default_factory=dict)

    def __post_init__(self):
        self.root = Path(self.root)
        if int(self.batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if int(self.workers) < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")

    def _options(self) -> dict:
        """The scenario options of every stage (``store_positions`` only when off: the stores written before
        it was an option keep their identity)."""
        opts = dict(packing=self.packing, measure_image=self.measure_image)
        if not self.store_positions:
            opts["store_positions"] = False
        return opts

    def campaign_batch(self, replicates: int) -> int:
        """Points per campaign batch (one batched DEM call / one Dask task): the ``batch_size // replicates``
        points of one stage batch, shared out over the ``workers``."""
        points = max(1, int(self.batch_size) // int(replicates))
        return max(1, -(-points // int(self.workers)))

    def _seed(self, kind: str) -> int:
        if self.packing == "shared":
            return int(self.seeds.base) + 10_000_000 * int(self.truth_index)
        if self.packing != "per_run":
            raise ValueError(f"packing must be 'per_run' or 'shared', got {self.packing!r}")
        return self.seeds.seed(kind, self.truth_index)

    def store(self, stage: str) -> Path:
        return self.root / (f"{stage}.nc" if self.engine == "jaxdem" else f"{stage}_{self.engine}.nc")

    def missing(self, stage: str, run_ids) -> list:
        """Run ids of ``run_ids`` not yet in the stage's store."""
        p = self.store(stage)
        ids = np.asarray(run_ids).tolist()
        if not p.exists():
            return ids
        with xr.open_dataset(p) as ds:
            have = set(ds["run"].values.tolist())
        return [i for i in ids if i not in have]

    def run(self, stage: str, kind: str, design: pd.DataFrame, replicates: int,
            plan: pd.DataFrame | None = None) -> xr.Dataset:
        """Simulate (or load) ``design`` with ``replicates`` packings per run into ``<root>/<stage>.nc``;
        returns the runs of the design with :data:`DENSITY` added.  ``plan``: every run the stage will ever
        put in this store (a stage grown a few runs at a time: the steepest ascent), so that its time step
        is that of the whole plan and every call resumes the same store (default: ``design``)."""
        from jaxdem.campaigns.run import run_campaign

        self.root.mkdir(parents=True, exist_ok=True)
        ids = design["run"].to_numpy()
        if int(ids.max()) >= 1000:
            raise ValueError(f"stage {stage}: run ids must stay below 1000 (packing seed blocks), got {ids.max()}")
        todo = self.missing(stage, ids)
        if todo and not self.simulate:
            raise MissingRuns(f"stage {stage!r}: {len(todo)} runs missing in {self.store(stage)} (report-only: "
                              "nothing simulated)")
        if todo:
            self.log(f"  {'DEM' if self.engine == 'jaxdem' else self.engine} {stage}: {len(todo)} new runs x "
                     f"{replicates} packings -> {self.store(stage)}")
        eng = {} if self.engine == "jaxdem" else dict(engine=self.engine, engine_options=dict(self.engine_options))
        ds = run_campaign("lifted_cylinder", design, self.store(stage), preset=self.preset, **eng,
                          replicates=int(replicates), seed=self._seed(kind),
                          batch_size=self.campaign_batch(replicates), quiet=self.quiet,
                          options=self._options(),
                          time_step_design=plan, **self.campaign_kwargs, **self.config)
        ds = stage_observables(ds.load())
        ds.attrs.update(stage=stage, stage_kind=kind, truth_index=int(self.truth_index))
        return ds


def check_lab_engine(engine: str, preset, config: dict) -> None:
    """Refuse, in one line (ValueError), a lab engine that cannot run the study's configuration.

    ``"jaxdem"``: anything.  ``"liggghts"``: the rolling model must be ``cdt`` (the one both codes have and
    the twin compared; jaxdem's default ``edem`` has no LIGGGHTS equivalent), and every field LIGGGHTS can
    express (:func:`jaxdem.scenarios.lifted_cylinder.liggghts.check_config`)."""
    if engine not in LAB_ENGINES:
        raise ValueError(f"unknown lab engine {engine!r}: allowed {list(LAB_ENGINES)}")
    if engine == "jaxdem":
        return
    from jaxdem.scenarios.lifted_cylinder.config import resolve_config
    from jaxdem.scenarios.lifted_cylinder.liggghts import check_config

    cfg = resolve_config(preset, **config)
    if cfg.rolling_model != "cdt":
        what = ("edem (the default) has no LIGGGHTS equivalent" if cfg.rolling_model == "edem"
                else f"{cfg.rolling_model} is not the model the twin compared")
        raise ValueError(f"--lab-engine {engine}: rolling_model={what}: add --config rolling_model=cdt (the lab and "
                         "the calibration then both run cdt)")
    check_config(cfg)


def lab_runner(runner: DemRunner, engine: str = "jaxdem", **engine_options) -> DemRunner:
    """The runner of the lab's piles: ``runner`` itself for jaxdem; for another engine the same stores'
    folder, seeds and configuration, the engine's own store (``lab_<engine>.nc``) and no Dask client (a
    LIGGGHTS lab runs its piles as subprocesses, ``jobs`` at a time: default one per core)."""
    if engine == "jaxdem":
        return runner
    import dataclasses

    opts = {k: v for k, v in engine_options.items() if v is not None}
    return dataclasses.replace(runner, engine=engine, engine_options=opts, campaign_kwargs={}, workers=1)


def lab_observation(runner: DemRunner, truth: Truth, replicates: int = 6) -> xr.Dataset:
    """Simulate the truth on ``replicates`` packings of its own; the lab's measured values.

    Returns dims ``replicate`` (the lab's piles: ``repose_angle`` = silhouette angle, ``bulk_density``)
    and the summaries ``<q>_mean``, ``<q>_sd`` (ddof 1), ``<q>_n`` (finite values) in the naming of
    :mod:`inference.observations` (so :func:`inference.calibration.observation_from_dataset` reads it)."""
    if int(replicates) < 2:
        raise ValueError(f"the lab needs at least 2 packings to measure a scatter, got {replicates}")
    design = design_frame(truth.vector(PARAMETER_NAMES)[None], PARAMETER_NAMES, {}, 0)
    ds = runner.run("lab", "lab", design, int(replicates)).isel(run=0)
    out = xr.Dataset(coords={"replicate": ds["replicate"].values})
    units = {"repose_angle": "degree", DENSITY: "kg m-3"}
    for q, src in (("repose_angle", ANGLE), (DENSITY, DENSITY)):
        v = ds[src].values.astype(float)
        ok = np.isfinite(v)
        out[q] = ("replicate", v, {"units": units[q], "source_variable": src})
        out[f"{q}_mean"] = ((), float(np.mean(v[ok])) if ok.any() else np.nan, {"units": units[q]})
        out[f"{q}_sd"] = ((), float(np.std(v[ok], ddof=1)) if ok.sum() > 1 else np.nan, {"units": units[q]})
        out[f"{q}_n"] = ((), int(ok.sum()))
    if int(out["repose_angle_n"]) < 2:
        raise RuntimeError(f"the lab measured only {int(out['repose_angle_n'])} of {replicates} piles (the others "
                           "too flat to measure): no scatter; use more lab replicates")
    out["repose_angle"].attrs["long_name"] = "whole-pile silhouette repose angle (photo routine), one per lab pile"
    out[DENSITY].attrs["long_name"] = "bulk density of the settled fill, one per lab pile"
    out["packing_seed"] = ("replicate", ds["packing_seed"].values)
    out["at_rest"] = ("replicate", ds["at_rest"].values)
    out = out.merge(truth.to_dataset())
    out.attrs.update(title="virtual lab: the truth's measured repose angle and bulk density",
                     preset=str(ds.attrs.get("preset")), config=ds.attrs.get("config", ""),
                     truth_label=truth.label, truth_how=truth.how, lab_store=str(runner.store("lab")),
                     versions=ds.attrs.get("versions", ""), engine=str(ds.attrs.get("engine", runner.engine)),
                     liggghts_version=str(ds.attrs.get("liggghts_version", "none")))
    return out
