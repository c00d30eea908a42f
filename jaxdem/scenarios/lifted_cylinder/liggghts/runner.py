"""Running LIGGGHTS piles: the executable, one pile as a subprocess (:class:`Pile`: launched in its own session,
polled, reaped with its own CPU time, killed as a group), why a pile failed (:func:`failure_reason`,
:class:`PileFailed`), ``jobs`` piles at a time (:func:`_run_piles`), and the folder of finished piles a rerun
reuses (:func:`_reuse`, :func:`_keep`)."""
from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ...base import SimulationUnstable
from .watch import check as watch_log, start_logged
from ...packing import packing_seeds
from .script import (
    INPUT, INSERT_TRIES, _template, insertion_seed, liggghts_command, liggghts_variables, size_seed, template_text,
    with_insert_height, write_inputs)
from .dumps import parse_log


INSTALL_HINT = "LIGGGHTS not found: install with apt-get install -y liggghts (or pass --liggghts PATH)"
#: the executables tried, in order (Debian's package installs liggghts; LAMMPS-style builds lmp_*)
EXECUTABLES = ("liggghts", "lmp_auto", "lmp_serial", "lmp_mpi", "lmp")


class LiggghtsNotFound(FileNotFoundError):
    """No LIGGGHTS executable (str: one line saying how to install it)."""


class PileFailed(SimulationUnstable):
    """LIGGGHTS piles of a batch that died, wrote no dump or ran past the time limit (they are not stored).

    ``failures``: ``[(run id, replicate, reason)]``; ``run`` the first one's run id.  A
    :class:`~jaxdem.scenarios.base.SimulationUnstable`: a campaign stores its other batches, goes on and
    raises it at the end (a rerun retries the missing piles)."""

    def __init__(self, failures, *, run=None, step=None, time=None, reason: str = ""):
        self.failures = [(r, int(k), str(why)) for r, k, why in failures]
        text = "; ".join(f"run {r} replicate {k}: {why}" for r, k, why in self.failures)
        super().__init__(reason or text, run=run if run is not None else self.failures[0][0], step=step, time=time)

    def _message(self) -> str:
        n = len(self.failures)
        return f"LIGGGHTS pile{'s' if n > 1 else ''} failed, not stored: {self.reason}"

    def with_run(self, run) -> "PileFailed":
        return PileFailed(self.failures, run=run, reason=self.reason)

    def __reduce__(self):
        return (_pile_failed, (self.failures, self.run, self.reason), dict(self.__dict__))


def _pile_failed(failures, run, reason):
    return PileFailed(failures, run=run, reason=reason)


# ---- the executable --------------------------------------------------------------------------------

def find_liggghts(path=None) -> str:
    """The LIGGGHTS executable: ``path`` (a file or a name on PATH), else the first of :data:`EXECUTABLES` on PATH.

    Raises
    ------
    LiggghtsNotFound
        One line: :data:`INSTALL_HINT` (naming ``path`` if one was given).
    """
    if path is not None:
        found = shutil.which(str(path))
        if found is None or not os.path.isfile(found):
            raise LiggghtsNotFound(f"LIGGGHTS not found at {path}: install with apt-get install -y liggghts "
                                   "(or pass --liggghts PATH of an executable)")
        return os.path.abspath(found)
    for name in EXECUTABLES:
        found = shutil.which(name)
        if found:
            return found
    raise LiggghtsNotFound(INSTALL_HINT)


@functools.lru_cache(maxsize=8)
def liggghts_version(exe) -> str:
    """``LIGGGHTS-PUBLIC 3.8.0, compiled ...`` from the banner of ``exe`` (or the Debian package), else "unknown"."""
    try:
        res = subprocess.run([str(exe), "-in", "/dev/null", "-log", "none"], capture_output=True, text=True,
                             errors="replace", timeout=20, stdin=subprocess.DEVNULL)
        m = re.search(r"LIGGGHTS \(Version ([^)]*)\)", res.stdout + res.stderr)
        if m:
            return m.group(1)
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "liggghts"], capture_output=True, text=True,
                             timeout=20).stdout
        return f"Debian liggghts {out}" if out else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# ---- one pile --------------------------------------------------------------------------------------

@dataclass
class Pile:
    """One LIGGGHTS pile: run id, replicate, parameters, the scenario (its insertion height may grow), the
    seeds, the folder; while it runs its process, start time, log file and tries."""

    run: object
    replicate: int
    params: dict
    scn: dict
    insert_seed: int
    size_seed: int
    folder: Path
    template: object = None
    proc: object = None
    t0: float = 0.0
    log: object = None
    tries: int = 0
    info: dict = field(default_factory=dict)
    kept: bool = True  # the folder stays after the batch (messages name its log)
    ranks: int = 1
    stem: str = "pile"
    checked: float = 0.0  # when its log was last read for lost spheres (:func:`lost_spheres`)

    @property
    def label(self) -> str:
        return f"run {self.run} replicate {self.replicate}"

    @property
    def where(self) -> str:
        """``"; log PATH"`` where the folder is kept, else ''."""
        return f"; log {self.file('.log')}" if self.kept else ""

    def variables(self) -> dict:
        return liggghts_variables(self.scn, self.params, self.insert_seed, self.folder, self.stem, self.size_seed)

    def file(self, suffix: str) -> Path:
        """``folder/stem + suffix`` (``.log``, ``.dump``, ``.fill.dump``, ``.json``)."""
        return self.folder / f"{self.stem}{suffix}"


def pile_key(scn: dict, params: dict, insert_seed: int, sizes: int, template=None) -> str:
    """A hash of everything that defines a pile's result: the input, the template, the -var values."""
    v = liggghts_variables(scn, params, insert_seed, Path("."), "pile", sizes)
    blob = json.dumps([INPUT.read_text(), template_text(template), v], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _launch(pile: Pile, exe) -> None:
    """Write the pile's inputs and start its process (own session: killed as a group)."""
    pile.folder.mkdir(parents=True, exist_ok=True)
    write_inputs(pile.scn, pile.folder, pile.template)
    for suffix in (".dump.tmp", ".fill.dump.tmp", ".dump", ".fill.dump"):
        pile.file(suffix).unlink(missing_ok=True)
    cmd = liggghts_command(exe, pile.variables(), pile.ranks)
    pile.info["command"] = " ".join(cmd)
    pile.tries += 1
    pile.t0 = time.perf_counter()
    pile.proc, pile.log = start_logged(cmd, pile.file(".log"), pile.folder)


def _kill(pile: Pile) -> None:
    if pile.proc is not None and pile.proc.poll() is None:
        try:
            os.killpg(pile.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pile.proc.kill()
        pile.proc.wait()
    if pile.log is not None:
        pile.log.close()
        pile.log = None


def _finish(pile: Pile) -> str:
    """What the ended process left: ``"done"`` (dump renamed into place, ``pile.info`` filled), ``"short"``
    (insert/pack placed too few seeds: run again with a taller region) or the reason it failed."""
    wall = time.perf_counter() - pile.t0
    _kill(pile)
    text = pile.file(".log").read_text(errors="replace")
    rc = pile.proc.returncode
    errors = _log_errors(text)
    dump = pile.file(".dump.tmp")
    if rc != 0 or errors or "DONE" not in text:
        if "INSERTION_SHORT" in text and rc == 0 and not errors:
            return "short"
        return failure_reason(rc, text, dump.exists(), pile.where)
    if not dump.exists():
        return f"exit {rc}, no dump ({'no DONE' if 'DONE' not in text else 'DONE'}{pile.where})"
    pile.info.update(parse_log(text), wall_s=wall, insert_height=pile.scn["insert_height"],
                     cylinder_height=pile.scn["cylinder_height"], tries=pile.tries, ranks=pile.ranks)
    if pile.file(".fill.dump.tmp").exists():
        os.replace(pile.file(".fill.dump.tmp"), pile.file(".fill.dump"))
    os.replace(dump, pile.file(".dump"))
    return "done"


_ERROR = re.compile(r"^\s*ERROR\b")


def _log_errors(text: str) -> list:
    """The LIGGGHTS error lines of a log (``ERROR: ...``, ``ERROR on proc 0: ...``; not a warning that names one)."""
    return [ln.strip() for ln in text.splitlines() if _ERROR.match(ln)]


def failure_reason(rc: int, text: str, dump_exists: bool, where: str = "") -> str:
    """Why a pile's process failed, in words: killed by a signal (rc < 0: from outside, e.g. ``kill -9`` or the
    out-of-memory killer; the time limit is reported before this), LIGGGHTS' last error line, or a log that
    ends without DONE (its last line quoted as such, not as the reason).  ``where``: ``"; log PATH"`` or ''."""
    no_dump = "" if dump_exists else ", no dump"
    if rc is not None and rc < 0:
        try:
            name = signal.Signals(-rc).name
        except ValueError:
            name = f"signal {-rc}"
        return f"killed by {name} (signal {-rc}: from outside LIGGGHTS, not its time limit){no_dump}{where}"
    errors = _log_errors(text)
    if errors:
        return f"exit {rc}{no_dump} ({errors[-1][:200]}{where})"
    last = (text.strip().splitlines() or ["(empty)"])[-1].strip()[:200]
    return f"exit {rc}{no_dump}, the log ends without DONE (its last line: {last}{where})"


def run_pile(exe, pile: Pile, timeout: float | None = None) -> dict:
    """Run one pile to its end (the benchmark's way): ``pile.info``, with ``stem.dump`` in ``pile.folder``.

    Raises
    ------
    PileFailed
        The process died, wrote no dump, or ran past ``timeout`` s.
    """
    done, failed = _run_piles(exe, [pile], jobs=1, timeout=timeout, tick=None)
    if failed:
        raise PileFailed(failed)
    return done[0].info


def _reap(pile: Pile) -> bool:
    """Whether the pile's process has ended; reaped here with ``os.wait4``, which gives its own CPU time
    (user + system, its waited-for children included) as ``pile.info["cpu_s"]``."""
    if pile.proc.returncode is not None:
        return True
    try:
        pid, status, usage = os.wait4(pile.proc.pid, os.WNOHANG)
    except ChildProcessError:  # reaped elsewhere
        return pile.proc.poll() is not None
    if pid == 0:
        return False
    pile.proc.returncode = os.waitstatus_to_exitcode(status)
    pile.info["cpu_s"] = usage.ru_utime + usage.ru_stime
    return True


def _poll(pile: Pile, timeout: float | None) -> str | None:
    """None while the pile runs; else :func:`_finish`'s outcome, or the reason it was killed: past the time
    limit, or spheres lost (:func:`.watch.check`)."""
    if not _reap(pile):
        now = time.perf_counter()
        if timeout is not None and now - pile.t0 > timeout:
            _kill(pile)
            return f"killed after {timeout:g} s, the time limit (--liggghts-timeout{pile.where})"
        lost = watch_log(pile, now)
        if lost:
            _kill(pile)
            return f"killed after {now - pile.t0:.0f} s: {lost}{pile.where}"
        return None
    return _finish(pile)


def _run_piles(exe, piles: list, *, jobs: int, timeout: float | None, tick) -> tuple:
    """Run ``piles`` ``jobs`` at a time; ``tick(done, failed, total)`` after each ends.  Returns
    ``(done piles, [(run, replicate, reason)])``; every process is killed on the way out (Ctrl-C too)."""
    queue, running, done, failed = list(piles), [], [], []
    try:
        while queue or running:
            while queue and len(running) < max(1, int(jobs)):
                p = queue.pop(0)
                _launch(p, exe)
                running.append(p)
            time.sleep(0.05)
            for p in list(running):
                outcome = _poll(p, timeout)
                if outcome is None:
                    continue
                running.remove(p)
                if outcome == "short" and p.tries < INSERT_TRIES:
                    p.scn = with_insert_height(p.scn, 1.5 * p.scn["insert_height"])
                    queue.insert(0, p)
                    continue
                if outcome == "done":
                    done.append(p)
                else:
                    why = (f"insert/pack placed too few of {p.scn['n_seeds']} seeds in {p.tries} tries"
                           if outcome == "short" else outcome)
                    failed.append((p.run, p.replicate, why))
                    print(f"LIGGGHTS pile {p.label} failed, not stored: {why}", file=sys.stderr, flush=True)
                if tick is not None:
                    tick(len(done), len(failed), len(piles))
    finally:
        for p in running:
            _kill(p)
    return done, failed


# ---- a batch ---------------------------------------------------------------------------------------

def _piles(cfg, scn, p, run_ids, R, seed, packing, root: Path, kept: bool = True) -> list:
    """The batch's piles, copy ``b = run index * R + replicate``, each in ``root/<its hash>``."""
    template = _template(cfg)
    seeds = packing_seeds(run_ids, R, seed=seed, packing=packing)
    out = []
    for b, s in enumerate(seeds):
        i, r = divmod(b, R)
        params = {k: float(v[i]) for k, v in p.items()}
        ins, sizes = insertion_seed(s), size_seed(s)
        folder = root / pile_key(scn, params, ins, sizes, template)
        out.append(Pile(run=run_ids[i].item() if hasattr(run_ids[i], "item") else run_ids[i], replicate=r,
                        params=params, scn=dict(scn), insert_seed=ins, size_seed=sizes, folder=folder,
                        template=template, info={"packing_seed": int(s)}, kept=kept))
    return out


def _reuse(pile: Pile) -> bool:
    """Whether ``pile`` finished before in its folder (its dump and sidecar are there): its info read back."""
    side, dump = pile.file(".json"), pile.file(".dump")
    if not (side.exists() and dump.exists()):
        return False
    try:
        pile.info.update(json.loads(side.read_text()), reused=True)
    except ValueError:
        return False
    return True


def _keep(pile: Pile) -> None:
    """Write the finished pile's sidecar (atomically: a pile with a sidecar is complete)."""
    side = dict(pile.info, run=pile.run, replicate=pile.replicate, params=pile.params, insert_seed=pile.insert_seed,
                size_seed=pile.size_seed)
    tmp = pile.file(".json.tmp")
    tmp.write_text(json.dumps(side, indent=1, default=str))
    os.replace(tmp, pile.file(".json"))


def _progress(progress, total: int):
    """``(tick(done, failed, total), close())`` for ``progress`` True (a tqdm bar of piles), a callable
    (status text) or False."""
    if progress is True:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, unit="pile", desc="LIGGGHTS piles", dynamic_ncols=True)

        def tick(done, failed, n):  # the last step is drawn by close() (drawn here too it would print twice)
            bar.n = done + failed
            bar.set_postfix_str(f"failed {failed}" if failed else "", refresh=done + failed < n)

        return tick, bar.close
    if callable(progress):
        return (lambda done, failed, n: progress(f"LIGGGHTS piles {done + failed}/{n}"
                                                 + (f", {failed} failed" if failed else ""))), (lambda: None)
    return None, (lambda: None)


def _run_batch(exe, piles: list, *, jobs, timeout: float, progress) -> None:
    """Run the piles that did not finish before (``jobs`` at a time), keep each finished one; raise
    :class:`PileFailed` naming those that failed."""
    todo = [q for q in piles if not _reuse(q)]
    tick, close = _progress(progress, len(todo))
    try:
        done, failed = _run_piles(exe, todo, jobs=jobs or len(_cores()), timeout=timeout, tick=tick)
    finally:
        close()
    for q in done:
        _keep(q)
    if failed:
        raise PileFailed(failed)


def _children_cpu() -> float:
    """User + system CPU seconds of this process's finished child processes."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _cores() -> list:
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return list(range(os.cpu_count() or 1))
