"""Progress bars end with their final line printed once (issue #11: simulate printed it twice).

tqdm draws a bar again when it is closed; a bar whose last update already drew the final state showed
that line twice (on a terminal one over the other, in a log or a pipe both)."""
from __future__ import annotations

import time

import numpy as np
import xarray as xr

from jaxdem.campaigns.run import run_batches
from jaxdem.scenarios.base import ProgressBar


def _drawn_lines(err: str) -> list[str]:
    """Every state a bar drew on stderr, in order (tqdm separates them with carriage returns)."""
    return [seg.strip() for seg in err.replace("\n", "\r").split("\r") if seg.strip()]


def test_simulated_time_bar_ends_once_at_the_time_reached(capsys):
    bar = ProgressBar(True, 0.3, 1, "tiny x1")
    for t, phase in ((0.1, "settle"), (0.2, "lift"), (0.25, "rest")):
        bar.update(t, phase)
    bar.close("done")
    lines = _drawn_lines(capsys.readouterr().err)
    assert lines.count(lines[-1]) == 1, lines
    assert "0.250/0.250 s simulated" in lines[-1] and lines[-1].endswith("done")
    assert "0.250/0.300 s simulated" in lines[-2] and "rest" in lines[-2]


def test_a_stopped_bar_says_so_once(capsys):
    bar = ProgressBar(True, 0.3, 1, "tiny x1")
    bar.update(0.1, "settle")
    bar.close()
    lines = _drawn_lines(capsys.readouterr().err)
    assert lines.count(lines[-1]) == 1 and "0.100/0.300" in lines[-1] and lines[-1].endswith("stopped")


def _fake_sim(batch, progress):
    time.sleep(0.15)  # longer than tqdm's refresh interval: the update after the last batch would draw
    progress("rest t=0.234 s")
    mu = batch["friction_pp"].values
    return xr.Dataset({"repose_angle": (("run", "replicate"), 20 + 20 * mu[:, None])},
                      coords={"run": batch["run"].values, "replicate": [0]})


def test_campaign_bar_ends_once(tmp_path, capsys):
    design = {"friction_pp": np.linspace(0.3, 0.6, 3)}
    run_batches(design, _fake_sim, tmp_path / "runs.nc", batch_size=2, allowed=["friction_pp"], quiet=False,
                 config={"preset": "fake"})
    lines = _drawn_lines(capsys.readouterr().err)
    assert lines.count(lines[-1]) == 1, lines
    assert "2/2" in lines[-1] and all("2/2" not in line for line in lines[:-1])
