"""The README's end-to-end shell example (design -> simulate -> screen -> ascent -> bbd -> simulate -> rsm
-> calibrate on the tiny preset), run as written.  10.9 min CPU (26 min wall on a shared 2-core machine): slow."""
import json
import re
import subprocess
from pathlib import Path

import pytest
import xarray as xr

README = Path(__file__).resolve().parents[2] / "README.md"
HEADING = "### The paper's procedure end to end, from the shell"


def readme_example() -> str:
    text = README.read_text()
    section = text.split(HEADING, 1)[1]
    return re.search(r"```bash\n(.*?)```", section, re.S).group(1)


def test_the_example_is_in_the_readme():
    script = readme_example()
    for step in ("design pb", "simulate", "screen", "design ascent", "design bbd", "rsm", "calibrate"):
        assert f"demcal {step}" in script, step


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_readme_example_runs(tmp_path):
    r = subprocess.run(["bash", "-e", "-c", readme_example()], cwd=tmp_path, capture_output=True, text=True,
                       timeout=3500)
    assert r.returncode == 0, r.stderr[-2000:]
    cal = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(cal["posterior"]) and cal["observation"]["mean"] == pytest.approx(25.34)
    with xr.open_dataset(tmp_path / "bbd.nc") as ds:
        assert ds.sizes["replicate"] == 2 and ds.attrs["rolling_model"] == "edem"
    assert (tmp_path / "calibration" / "posterior.nc").is_file()
