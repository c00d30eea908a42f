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

import contextlib
import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pandas as pd
import xarray as xr

__all__ = ["SimulationUnstable", "CampaignError", "StoreMismatch", "CampaignInterrupted", "load_design", "run_campaign",
           "write_atomic", "netcdf_attrs", "read_netcdf"]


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


class StoreMismatch(CampaignError):
    """The store was written with other settings than this call asks for (it is not resumed).

    ``differences``: ``[(name, stored, asked), ...]``; ``stored`` / ``asked`` is :data:`UNSET` where the
    store (written before the field existed) or this call has no such field, then ``defaults[name]`` (if
    known) is the value it stands for.  ``str()`` is one line naming every differing field with both
    values; :meth:`describe` words it for a caller (the CLI says "this command" and ``--out``)."""

    def __init__(self, store, differences, *, defaults: dict | None = None, notes: dict | None = None):
        self.store = Path(store)
        self.differences = list(differences)
        self.defaults = dict(defaults or {})
        self.notes = dict(notes or {})
        super().__init__(self.describe())

    def describe(self, asker: str = "this call", remedy: str = "use another store or the same settings") -> str:
        def item(name, value):
            if value is UNSET:
                if name in self.defaults:
                    return f"{name} unset (the default, {_show(self.defaults[name])})"
                return f"no {name}"
            note = self.notes.get(name)
            return f"{name}={_show(value)}" + (f" ({note})" if note else "")

        stored = ", ".join(item(n, a) for n, a, _ in self.differences)
        asked = ", ".join(item(n, b) for n, _, b in self.differences)
        return f"{self.store.name} was written with {stored}, {asker} asks for {asked}; {remedy}"

    def __reduce__(self):
        return (_mismatch, (self.store, self.differences, self.defaults, self.notes))


def _mismatch(store, differences, defaults, notes):
    return StoreMismatch(store, differences, defaults=defaults, notes=notes)


class _Unset:
    def __repr__(self):
        return "UNSET"


#: a field that a store (or a call) does not have
UNSET = _Unset()


def _show(value) -> str:
    """A configuration value as the command line writes it: text bare, booleans true/false."""
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return f"{value:.10g}"
    try:
        return json.dumps(value, default=str)
    except (TypeError, ValueError):
        return str(value)


class CampaignInterrupted(KeyboardInterrupt):
    """The campaign was interrupted (Ctrl-C): every finished batch is kept in the store.

    ``runs_kept`` of the design's ``runs_in_design`` runs are in ``store`` (``runs_stored_before`` of them
    were there before this call), ``batches_done`` of this call's ``batches_to_run`` batches finished.
    ``str()`` is one line for the user (what is kept, how to resume)."""

    def __init__(self, store, *, runs_kept: int, runs_in_design: int, runs_stored_before: int, batches_done: int,
                 batches_to_run: int):
        self.store = Path(store)
        self.runs_kept, self.runs_in_design = int(runs_kept), int(runs_in_design)
        self.runs_stored_before = int(runs_stored_before)
        self.batches_done, self.batches_to_run = int(batches_done), int(batches_to_run)
        super().__init__(self.describe())

    def describe(self, resume: str = "rerun the same call to resume") -> str:
        if self.runs_kept == 0:
            return "interrupted: nothing was finished, nothing written"
        if self.batches_done == 0:
            return (f"interrupted: no batch finished; {self.store.name} still holds {self.runs_kept} of "
                    f"{self.runs_in_design} runs; {resume}")
        return (f"interrupted: {self.batches_done} of {self.batches_to_run} batches kept in {self.store.name} "
                f"({self.runs_kept} of {self.runs_in_design} runs); {resume}")


@contextlib.contextmanager
def deferred_sigint():
    """Hold a Ctrl-C (SIGINT) back until the block is done, then raise it (KeyboardInterrupt).

    Around the store's write: an interrupt then never leaves the result and the count of finished
    batches out of step (the write itself is atomic either way).  Outside the main thread, or where
    SIGINT is not Python's to handle, the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        old = signal.getsignal(signal.SIGINT)
    except (ValueError, OSError):  # pragma: no cover
        yield
        return
    if not callable(old):  # SIG_IGN / SIG_DFL / not set from Python
        yield
        return
    caught = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append((signum, frame)))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if caught:
        old(*caught[0])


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
            design = read_netcdf(path)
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


def read_netcdf(path) -> xr.Dataset:
    """Load a netCDF file into memory.  Raises FileNotFoundError (no such file), or CampaignError in one
    line: no permission to read it, or ``PATH is damaged or not a netCDF file (the reader's first line)``
    for a truncated file, random bytes, a CSV, an empty file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    if path.is_dir():
        raise CampaignError(f"{path} is a folder, not a netCDF file")
    if not os.access(path, os.R_OK):
        raise CampaignError(f"{path}: no permission to read the file")
    try:
        with xr.open_dataset(path) as ds:
            return ds.load()
    except PermissionError:
        raise CampaignError(f"{path}: no permission to read the file") from None
    except Exception as exc:  # netCDF4 / h5netcdf / scipy raise many kinds
        raise CampaignError(f"{path} is damaged or not a netCDF file ({_reader_error(exc, path)})") from None


def _reader_error(exc, path) -> str:
    """The first line of a netCDF reader's error, without the file name it repeats."""
    if path.stat().st_size == 0:
        return "the file is empty"
    text = str(exc).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    if "did not find a match in any of xarray's currently installed IO backends" in line:
        return "no netCDF reader recognises it"
    for tail in (f": {str(path)!r}", f": {path.name!r}", f": '{path.resolve()}'", f": b'{path}'"):
        if line.endswith(tail):
            line = line[:-len(tail)]
    return line


def _read_store(store: Path) -> xr.Dataset | None:
    """The store's Dataset (None: no store yet).  A store that cannot be read is refused, never
    overwritten (CampaignError: ``PATH is damaged or not a netCDF file (...)``; use another file or
    move it away)."""
    if not store.exists():
        return None
    try:
        return read_netcdf(store)
    except CampaignError as exc:
        raise CampaignError(f"{exc}; it is left as it is (move it away or write to another file)") from None


def _flatten(d, prefix: str = "") -> dict:
    """Nested dicts as ``{"dotted.key": leaf value}``."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _jsonable(v):
    """``v`` as it reads back from the store's JSON (tuples as lists, ...)."""
    return json.loads(json.dumps(v, sort_keys=True, default=str))


def config_differences(stored_json: str, asked_json: str, ignore: Iterable[str] = (),
                       defaults: dict | None = None) -> list:
    """The fields in which two campaign configurations (JSON) differ: ``[(dotted key, stored, asked)]``,
    :data:`UNSET` where one side lacks the field; ``[]`` when they agree.

    Compared field by field; the dotted keys ``ignore`` are left out.  A field that the stored one lacks
    (a store written before the field was added) is taken at ``defaults[key]`` (if given): it agrees when
    the asked value is that default."""
    if stored_json == asked_json:
        return []
    try:
        a, b = json.loads(stored_json), json.loads(asked_json)
    except (TypeError, ValueError):
        return [("campaign_config", str(stored_json)[:60], "a readable configuration")]
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return [] if a == b else [("campaign_config", a, b)]
    fa, fb = _flatten(a), _flatten(b)
    ignore = set(ignore)
    defaults = {k: _jsonable(v) for k, v in (defaults or {}).items()}
    out = []
    for key in [*fb, *(k for k in fa if k not in fb)]:
        if key in ignore or any(key.startswith(i + ".") for i in ignore):
            continue
        va, vb = fa.get(key, UNSET), fb.get(key, UNSET)
        if va is UNSET and vb is not UNSET and key in defaults:
            va_eff = defaults[key]
            if va_eff == vb:
                continue
        if va != vb:
            out.append((key, va, vb))
    return out


def _short_names(keys) -> dict:
    """Dotted keys shown by their last part where that is unique (``repose_config.rolling_model`` ->
    ``rolling_model``, the name ``--config`` takes)."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def _same_config(a_json: str, b_json: str, ignore: Iterable[str] = ()) -> bool:
    """Whether two campaign configurations (JSON) agree, leaving out the dotted keys ``ignore``."""
    return not config_differences(a_json, b_json, ignore)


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
        with deferred_sigint():  # a Ctrl-C now comes after the batch is on disk and counted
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
    config_defaults: dict | None = None,
    config_notes: dict | None = None,
) -> xr.Dataset:
    """Run every run of ``design`` that is not yet in ``store`` (netCDF), in batches, and return all.

    ``config`` (JSON-able) identifies the campaign: it is recorded in the store's attrs
    (``campaign_config``) and a re-run against a store written with another configuration is refused
    (use another store), raising :class:`StoreMismatch`, which names each differing field with the
    store's and the asked value; ``config_ignore``: dotted keys (``"repose_config.n_slices"``) left out of
    that comparison (settings that do not change the simulations, e.g. how the stored piles are
    measured); ``config_defaults``: {dotted key: value} of fields a store may lack because it was written
    before they existed: such a field counts as that default (resumed when this call asks for the
    default, refused naming the field otherwise); ``config_notes``: {shown name: text} added to a field
    in the message.  Runs already in the store must have the same parameter values as the design (else
    the design changed: refused, naming the parameter and the run).  A store that cannot be read is
    refused (``PATH is damaged or not a netCDF file (...)``) and left untouched.  A Ctrl-C
    (KeyboardInterrupt) raises :class:`CampaignInterrupted`, after every finished batch is stored and a
    Dask cluster of the campaign's own is closed.  ``attrs`` are added to the store's attrs.  A progress bar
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
        if "run" not in existing.dims:
            raise CampaignError(f"the store {store} has no 'run' dimension")
        done = set(existing["run"].values.tolist())
        common = sorted(done & set(ds_design["run"].values.tolist()))
        # the design first: a changed design also changes settings derived from it (a time step)
        changed, where = [], {}
        for name in ds_design.data_vars:
            if common and name in existing:
                a = ds_design[name].sel(run=common).values
                b = existing[name].sel(run=common).values
                bad = ~np.isclose(a, b, rtol=1e-9, atol=0)
                if bad.any():
                    k = int(np.argmax(bad))
                    changed.append((name, float(b[k]), float(a[k])))
                    where[name] = f"run {common[k]}" + (f" and {int(bad.sum()) - 1} more" if bad.sum() > 1 else "")
        if changed:
            raise StoreMismatch(store, changed, notes=where)
        if cfg_json is not None:
            diffs = config_differences(existing.attrs.get("campaign_config", cfg_json), cfg_json, config_ignore,
                                       config_defaults)
            if diffs:
                names = _short_names([k for k, _, _ in diffs])
                shown_defaults = {names[k]: v for k, v in (config_defaults or {}).items() if k in names}
                raise StoreMismatch(store, [(names[k], a, b) for k, a, b in diffs], defaults=shown_defaults,
                                    notes=config_notes)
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
    except KeyboardInterrupt:
        design_runs = set(ds_design["run"].values.tolist())
        kept = set(sink.result["run"].values.tolist()) & design_runs if sink.result is not None else set()
        raise CampaignInterrupted(store, runs_kept=len(kept), runs_in_design=len(design_runs),
                                  runs_stored_before=len(done & design_runs), batches_done=status["batches_done"],
                                  batches_to_run=len(batches)) from None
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
            except BaseException as exc:
                # a Ctrl-C with a cluster of our own: closing it stops the tasks (cancelling them first
                # only makes its workers log warnings)
                if not (isinstance(exc, KeyboardInterrupt) and client == "local"):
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
