"""Simulation campaigns that lose nothing: a design run in batches into a netCDF store, resumable.

A *design* is a table of parameter sets, one row per run: an :class:`xarray.Dataset` with dim ``run``
(one variable per parameter), a :class:`pandas.DataFrame`, a dict of columns, or a path to a CSV
(header = parameter names; an optional ``run`` column gives the run ids, otherwise 0, 1, ...) or netCDF
file.  :func:`run_campaign` runs the runs that are not yet in the store, ``batch_size`` at a time, by
calling ``simulate(batch, progress)``; after every finished batch the store is rewritten atomically
(written to a temporary file in the same folder, then :func:`os.replace`), so an interrupted or failed
campaign keeps every finished batch and a re-run of the same call skips them and resumes.

``simulate`` receives the batch as an ``xarray.Dataset`` (dim ``run``, one variable per parameter) and a
``progress`` callable (``progress(text)`` updates the progress bar's status, may be ignored), and returns
an ``xarray.Dataset`` with the same ``run`` coordinate.  A simulation that goes unstable raises
:class:`SimulationUnstable`; the campaign re-raises it naming the run id and the step.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pandas as pd
import xarray as xr

__all__ = ["SimulationUnstable", "CampaignError", "load_design", "run_campaign", "write_atomic", "netcdf_attrs"]


class SimulationUnstable(RuntimeError):
    """A simulation went unstable (NaN, seeds leaving the domain, energy blow-up).

    ``run`` is the run id (or the index inside the batch, before the campaign maps it), ``step`` the
    time step at which it was detected, ``reason`` what was seen.
    """

    def __init__(self, reason: str, *, run=None, step: int | None = None, time: float | None = None):
        self.reason = reason
        self.run = run
        self.step = step
        self.time = time
        super().__init__(self._message())

    def _message(self) -> str:
        where = []
        if self.run is not None:
            where.append(f"run {self.run}")
        if self.step is not None:
            where.append(f"step {self.step}")
        if self.time is not None:
            where.append(f"t = {self.time:.4g} s")
        return f"simulation unstable ({', '.join(where) or 'unknown run'}): {self.reason}"

    def with_run(self, run) -> "SimulationUnstable":
        return SimulationUnstable(self.reason, run=run, step=self.step, time=self.time)

    def __reduce__(self):  # picklable with its fields (sent back from Dask workers)
        return (_unstable, (self.reason, self.run, self.step, self.time), dict(self.__dict__))


def _unstable(reason, run, step, time):
    return SimulationUnstable(reason, run=run, step=step, time=time)


def _map_unstable(exc: SimulationUnstable, ids) -> SimulationUnstable:
    """``exc`` with the run id (``exc.run`` may be the index inside the batch ``ids``)."""
    run = exc.run
    if isinstance(run, (int, np.integer)) and run not in ids and 0 <= run < len(ids):
        run = ids[int(run)]
    return exc.with_run(run if run is not None else f"one of {ids}")


class CampaignError(ValueError):
    """A design or store that cannot be used (names the file and what is wrong)."""


def load_design(design, *, allowed: Iterable[str] | None = None, defaults: dict | None = None) -> xr.Dataset:
    """Read a design into an ``xarray.Dataset`` with dim ``run`` and one float variable per parameter.

    ``allowed``: the parameter names accepted (an unknown column is an error naming it and the allowed
    ones).  ``defaults``: values for parameters the design does not set (added as constant columns).
    """
    if isinstance(design, (str, os.PathLike)):
        path = Path(design)
        if not path.exists():
            raise FileNotFoundError(f"design file not found: {path}")
        if path.suffix.lower() in (".nc", ".nc4", ".netcdf"):
            with xr.open_dataset(path) as ds:
                design = ds.load()
        else:
            try:
                design = pd.read_csv(path, comment="#", skipinitialspace=True)
            except Exception as exc:  # pandas raises many kinds
                raise CampaignError(f"cannot read design CSV {path}: {exc}") from exc
    if isinstance(design, dict):
        design = pd.DataFrame(design)
    if isinstance(design, xr.Dataset):
        if "run" not in design.dims:
            raise CampaignError(f"design Dataset needs a 'run' dimension, has {tuple(design.dims)}")
        df = design.to_dataframe().reset_index()
        df = df[[c for c in df.columns if c == "run" or c in design.data_vars]]
    elif isinstance(design, pd.DataFrame):
        df = design.copy()
    else:
        raise CampaignError(f"a design must be a CSV/netCDF path, DataFrame, dict or Dataset, got {type(design)}")
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise CampaignError("the design has no rows")
    if "run" in df.columns:
        runs = df.pop("run").to_numpy()
        if len(set(runs.tolist())) != len(runs):
            raise CampaignError("the design's run ids are not unique")
        try:
            runs = runs.astype(np.int64)
        except (TypeError, ValueError) as exc:
            raise CampaignError(f"run ids must be integers, got {runs[:3]}...") from exc
    else:
        runs = np.arange(len(df), dtype=np.int64)
    if allowed is not None:
        allowed = list(allowed)
        bad = [c for c in df.columns if c not in allowed]
        if bad:
            raise CampaignError(f"unknown parameter(s) {bad} in the design; allowed: {allowed}")
    for c in df.columns:
        try:
            df[c] = pd.to_numeric(df[c]).astype(float)
        except (TypeError, ValueError) as exc:
            raise CampaignError(f"design column {c!r} is not numeric") from exc
        if not np.all(np.isfinite(df[c].to_numpy())):
            raise CampaignError(f"design column {c!r} has missing or non-finite values")
    for k, v in (defaults or {}).items():
        if k not in df.columns:
            df[k] = float(v)
    ds = xr.Dataset({c: ("run", df[c].to_numpy()) for c in df.columns}, coords={"run": runs})
    return ds


def netcdf_attrs(attrs: dict) -> dict:
    """Attributes made netCDF-safe: dicts/lists/bools become JSON strings, None becomes ''."""
    out = {}
    for k, v in attrs.items():
        if isinstance(v, (dict, list, tuple, bool)) or v is None:
            out[k] = json.dumps(v, sort_keys=True, default=str)
        elif isinstance(v, (np.integer, np.floating)):
            out[k] = v.item()
        else:
            out[k] = v
    return out


def write_atomic(ds: xr.Dataset, path) -> Path:
    """Write ``ds`` to netCDF at ``path`` atomically (temporary file in the same folder + os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    ds = ds.copy()
    ds.attrs = netcdf_attrs(ds.attrs)
    for v in ds.variables.values():
        v.attrs = netcdf_attrs(v.attrs)
    try:
        ds.to_netcdf(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _read_store(store: Path) -> xr.Dataset | None:
    if not store.exists():
        return None
    try:
        with xr.open_dataset(store) as ds:
            return ds.load()
    except Exception as exc:
        raise CampaignError(f"cannot read the campaign store {store}: {exc}") from exc


def _same_config(a_json: str, b_json: str, ignore: Iterable[str] = ()) -> bool:
    """Whether two campaign configurations (JSON) agree, leaving out the dotted keys ``ignore``."""
    if a_json == b_json:
        return True
    try:
        a, b = json.loads(a_json), json.loads(b_json)
    except (TypeError, ValueError):
        return False
    for key in ignore:
        *path, last = key.split(".")
        for d in (a, b):
            for k in path:
                d = d.get(k, {}) if isinstance(d, dict) else {}
            if isinstance(d, dict):
                d.pop(last, None)
    return a == b


def _clean_stale_tmp(store: Path) -> None:
    """Remove temporary files of the store left by a process that was killed while writing."""
    for f in store.parent.glob(f".{store.name}.tmp-*"):
        try:
            pid = int(f.name.rsplit("-", 1)[1])
        except ValueError:
            continue
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            f.unlink(missing_ok=True)
        except PermissionError:  # alive, another user's
            pass


class _Store:
    """The campaign's result: each finished batch merged in and the store rewritten atomically."""

    def __init__(self, store: Path, existing, cfg_json, attrs, n_design):
        self.path, self.result, self.cfg_json, self.attrs, self.n_design = store, existing, cfg_json, attrs, n_design

    def append(self, out: xr.Dataset, batch: xr.Dataset, ids, seconds: float) -> None:
        if not isinstance(out, xr.Dataset) or "run" not in out.dims:
            raise CampaignError("simulate must return an xarray.Dataset with a 'run' dimension")
        if sorted(out["run"].values.tolist()) != sorted(ids):
            raise CampaignError(f"simulate returned runs {out['run'].values.tolist()}, expected {ids}")
        for name in batch.data_vars:
            if name not in out:
                out[name] = batch[name]
        if "batch_wall_seconds" not in out:
            out["batch_wall_seconds"] = ("run", np.full(len(ids), seconds))
        result = self.result
        if result is None:
            result = out
            result.attrs = dict(out.attrs)
        else:
            keep_attrs = dict(result.attrs)
            result = xr.concat([result, out], dim="run", data_vars="all", coords="minimal", compat="override",
                               join="outer", combine_attrs="override")
            result.attrs = {**keep_attrs, **{k: v for k, v in result.attrs.items() if k not in keep_attrs}}
        result = result.sortby("run")
        if self.attrs:
            result.attrs.update(self.attrs)
        if self.cfg_json is not None:
            result.attrs["campaign_config"] = self.cfg_json
        result.attrs["campaign_runs_done"] = int(result.sizes["run"])
        result.attrs["campaign_runs_in_design"] = int(self.n_design)
        write_atomic(result, self.path)
        self.result = result


def run_campaign(
    design,
    simulate: Callable,
    store,
    *,
    batch_size: int = 8,
    config: dict | None = None,
    attrs: dict | None = None,
    allowed: Iterable[str] | None = None,
    defaults: dict | None = None,
    quiet: bool = False,
    config_ignore: Iterable[str] = (),
    client=None,
    workers: int | None = None,
    resubmit: int = 2,
) -> xr.Dataset:
    """Run every run of ``design`` that is not yet in ``store`` (netCDF), in batches, and return all.

    ``config`` (JSON-able) identifies the campaign: it is recorded in the store's attrs
    (``campaign_config``) and a re-run against a store written with another configuration is refused
    (use another store); ``config_ignore``: dotted keys (``"repose_config.n_slices"``) left out of that
    comparison (settings that do not change the simulations, e.g. how the stored piles are measured).
    Runs already in the store must have the same parameter values as the design
    (else the design changed: refused).  ``attrs`` are added to the store's attrs.  A progress bar
    over batches (ETA, runs done, the simulator's status text) is shown with tqdm unless ``quiet``.

    ``client``: None (the batches run here, one after another), ``"local"`` (an embedded Dask
    ``LocalCluster`` of ``workers`` processes), a ``dask.distributed.Client``, a cluster object or a
    scheduler address (see :mod:`jaxdem.distributed`).  With Dask one task is one batch; the workers
    compute and only this process writes the store, one finished batch at a time in completion order
    (the store is the same whatever the number of workers: batches are made from the design order).
    A batch whose worker died is run again by Dask (its ``allowed-failures``), then resubmitted up to
    ``resubmit`` more times.  A batch that raises :class:`SimulationUnstable` does not stop the others:
    they finish and are stored, then the first failure (in design order) is raised, naming its run and
    step (the others are listed in its notes).  The returned Dataset's ``campaign_status`` attr (JSON)
    holds ``workers`` (per worker: ``batches_done``, ``batches_failed``, ``seconds``, ``device``),
    ``batches_done``, ``batches_failed``, ``batches_stored_before``; it is not written to the store.
    """
    if int(batch_size) < 1:
        raise CampaignError(f"batch_size must be >= 1, got {batch_size}")
    if int(resubmit) < 0:
        raise CampaignError(f"resubmit must be >= 0, got {resubmit}")
    store = Path(store)
    ds_design = load_design(design, allowed=allowed, defaults=defaults)
    cfg_json = json.dumps(config, sort_keys=True, default=str) if config is not None else None
    existing = _read_store(store)
    done: set = set()
    if existing is not None:
        if cfg_json is not None and not _same_config(existing.attrs.get("campaign_config", cfg_json), cfg_json,
                                                     config_ignore):
            raise CampaignError(
                f"the store {store} was written with a different configuration "
                f"({existing.attrs.get('campaign_config')[:120]}...); write to a new file"
            )
        if "run" not in existing.dims:
            raise CampaignError(f"the store {store} has no 'run' dimension")
        done = set(existing["run"].values.tolist())
        common = sorted(done & set(ds_design["run"].values.tolist()))
        for name in ds_design.data_vars:
            if common and name in existing:
                a = ds_design[name].sel(run=common).values
                b = existing[name].sel(run=common).values
                if not np.allclose(a, b, rtol=1e-9, atol=0):
                    raise CampaignError(
                        f"the store {store} holds runs whose {name!r} differs from the design: "
                        "the design changed; write to a new file"
                    )
    _clean_stale_tmp(store)
    todo = [r for r in ds_design["run"].values.tolist() if r not in done]
    # batches in design order: the stored runs are whole batches, so the composition of the
    # remaining batches on a resume is the same as in the first attempt
    batches = [todo[i:i + int(batch_size)] for i in range(0, len(todo), int(batch_size))]
    n_before = len(existing["run"]) if existing is not None else 0
    status = {"workers": {}, "batches_done": 0, "batches_failed": 0, "batches_resubmitted": 0,
              "batches_to_run": len(batches), "runs_stored_before": n_before}
    sink = _Store(store, existing, cfg_json, attrs, ds_design.sizes["run"])
    bar = None
    if not quiet and batches:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(batches), unit="batch", desc=f"batches of {int(batch_size)} runs", dynamic_ncols=True)
    failures: list = []  # (index of the batch, exception)

    def worker_row(name, device=None):
        return status["workers"].setdefault(str(name), {"batches_done": 0, "batches_failed": 0, "seconds": 0.0,
                                                        "device": device})

    try:
        if client is None:
            if workers is not None:
                raise CampaignError("workers= needs client='local' (an embedded Dask LocalCluster)")

            def progress(text: str) -> None:
                if bar is not None:
                    bar.set_postfix_str(text, refresh=True)

            for k, ids in enumerate(batches):
                t0 = time.perf_counter()
                row = worker_row("client")
                try:
                    out = simulate(ds_design.sel(run=ids), progress)
                except SimulationUnstable as exc:
                    failures.append((k, _map_unstable(exc, ids)))
                    row["batches_failed"] += 1
                    status["batches_failed"] += 1
                    _advance(bar)
                    continue
                sink.append(out, ds_design.sel(run=ids), ids, time.perf_counter() - t0)
                row["batches_done"] += 1
                row["seconds"] += time.perf_counter() - t0
                status["batches_done"] += 1
                _advance(bar)
        elif batches:
            _run_on_dask(client, workers, simulate, ds_design, batches, sink, status, worker_row, failures, bar,
                         int(resubmit))
    finally:
        if bar is not None:
            bar.close()
    if failures:
        failures.sort(key=lambda f: f[0])
        first = failures[0][1]
        for _, other in failures[1:]:
            first.add_note(f"also failed: {other}")
        first.add_note(f"{status['batches_done']} other batch(es) finished and are stored in {store}")
        raise first
    result = sink.result
    if result is None:
        raise CampaignError("nothing to run and nothing in the store")
    design_runs = set(ds_design["run"].values.tolist())
    result = result.sel(run=[r for r in result["run"].values.tolist() if r in design_runs])
    result.attrs["campaign_status"] = json.dumps(status, sort_keys=True)
    return result


def _advance(bar, status: str | None = None) -> None:
    """One more batch on the progress bar (None: no bar), with a new status text if given.

    The last batch is left for ``bar.close()`` to draw: tqdm draws the bar again on close, so drawn
    here too, the final line would be printed twice.
    """
    if bar is None:
        return
    if bar.n + 1 >= bar.total:
        bar.n += 1
        if status is not None:
            bar.set_postfix_str(status, refresh=False)
        return
    bar.update(1)
    if status is not None:
        bar.set_postfix_str(status, refresh=True)


def _run_on_dask(client, workers, simulate, ds_design, batches, sink, status, worker_row, failures, bar,
                 resubmit):
    """The batches as Dask tasks; results merged into ``sink`` here, in completion order."""
    from distributed import KilledWorker, as_completed

    from .distributed import resolve_client, run_batch_task, task_key

    with resolve_client(client, workers) as c:
        def submit(k):
            ids = batches[k]
            return c.submit(run_batch_task, simulate, ds_design.sel(run=ids), ids, key=task_key(ids), pure=False)

        futures = {}
        tries = {}
        for k in range(len(batches)):
            futures[submit(k)] = k
            tries[k] = 0
        ac = as_completed(list(futures))
        n_workers = len(c.scheduler_info().get("workers", {}))
        for fut in ac:
            k = futures.pop(fut)
            ids = batches[k]
            try:
                out, info = fut.result()
            except SimulationUnstable as exc:
                failures.append((k, exc))
                status["batches_failed"] += 1
                worker_row(getattr(exc, "worker", "unknown"))["batches_failed"] += 1
            except KilledWorker as exc:
                if tries[k] < resubmit:
                    tries[k] += 1
                    status["batches_resubmitted"] += 1
                    new = submit(k)
                    futures[new] = k
                    ac.add(new)
                    continue
                failures.append((k, CampaignError(f"batch of runs {ids}: its workers died {tries[k] + 1} times ({exc})")))
                status["batches_failed"] += 1
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
            else:
                sink.append(out, ds_design.sel(run=ids), ids, info["seconds"])
                row = worker_row(info["worker"], info["device"])
                row["batches_done"] += 1
                row["seconds"] = round(row["seconds"] + info["seconds"], 3)
                status["batches_done"] += 1
            finally:
                fut.release()
            _advance(bar, f"{n_workers} workers, runs stored {sink.result.sizes['run'] if sink.result is not None else 0}"
                          f", failed batches {status['batches_failed']}")
