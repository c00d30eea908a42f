"""Watching a running LIGGGHTS pile for a blow-up: its log, written line by line (:func:`start_logged`), and the
sphere counts in it (``Loop time ... with N atoms``).

blind_B, run 36: a pile went 18000 -> 702 -> 567 spheres in its settle (they left the domain) and then ran on for
20 min without a log line; LIGGGHTS ignores lost atoms (``thermo_modify lost ignore``), so only the count shows it.
"""
from __future__ import annotations

import re
import shutil
import subprocess

#: a pile whose sphere count falls below this share of the most it had has blown up
LOST_SPHERES_FRACTION = 0.9
#: seconds between two reads of a running pile's log
LOG_CHECK_S = 10.0
_ATOMS = re.compile(r"\bwith (\d+) atoms\b")


def lost_spheres(log_text: str, fraction: float = LOST_SPHERES_FRACTION) -> str | None:
    """The reason a pile has blown up, from its log so far: the last count below ``fraction`` of the largest;
    else None."""
    counts = [int(n) for n in _ATOMS.findall(log_text)]
    if counts and counts[-1] < fraction * max(counts):
        return f"lost {max(counts) - counts[-1]} of its {max(counts)} spheres (a blow-up: they left the domain)"
    return None


def check(pile, now: float) -> str | None:
    """:func:`lost_spheres` of a running pile's log, read at most every :data:`LOG_CHECK_S` s (``pile.checked``)."""
    if now - pile.checked <= LOG_CHECK_S:
        return None
    pile.checked = now
    try:
        return lost_spheres(pile.file(".log").read_text(errors="replace"))
    except OSError:
        return None


def start_logged(cmd: list, log_path, cwd):
    """``(process, open log)``: ``cmd`` started in its own session (killed as a group), stdout and stderr into
    ``log_path`` line by line (``stdbuf -oL`` where GNU coreutils has it).  Written to a file, LIGGGHTS's stdout is
    block-buffered: a running pile's log stayed empty for minutes and the blow-up watch (:func:`check`) missed
    blind_B's runs 42 and 47 losing their spheres (they ran on until their cylinder mesh left the box)."""
    stdbuf = shutil.which("stdbuf")
    log = open(log_path, "w")
    proc = subprocess.Popen(([stdbuf, "-oL", "-eL"] if stdbuf else []) + list(cmd), stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=cwd, start_new_session=True)
    return proc, log
