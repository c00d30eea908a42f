"""The behaviour pin: tiny piles at the paper optimum, two runs x two packings, written once with
``python tests/regression/pin.py --write`` and compared by ``test_behaviour_pin.py``.

Later work that changes the DEM's arithmetic on purpose rewrites the pin only together with a
``benchmarks/physics_before_after.py`` check (say so in the commit)."""
from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

PIN = Path(__file__).with_name("tiny_pin.npz")
# the paper optimum (S5, S6, S7) and a second run at the PB high level of friction_pp
PARAMS = {"friction_pw": [0.31, 0.31], "friction_pp": [0.424, 0.60], "rolling_friction_pp": [0.085, 0.085]}
ANGLES = ("repose_angle", "repose_angle_left", "repose_angle_right", "repose_angle_image", "pile_height",
          "fill_level", "seeds_on_plate")


def machine() -> dict:
    """What bit-identity depends on: the JAX/XLA build and the CPU."""
    import jax
    import jaxlib

    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags")):
                cpu += line
    except OSError:
        cpu = platform.processor()
    return {"jax": jax.__version__, "jaxlib": jaxlib.__version__, "machine": platform.machine(),
            "cpu": hashlib.sha1(cpu.encode()).hexdigest()[:12]}


def compute() -> dict:
    from jaxdem.scenarios.lifted_cylinder import simulate_repose

    ds = simulate_repose({k: np.array(v) for k, v in PARAMS.items()}, preset="tiny", replicates=2, seed=0,
                         progress=False, packing="per_run", store_positions=True,
                         copies_per_program=None)  # the vmapped batch, as pinned before "auto" was the default
    out = {k: np.asarray(ds[k].values, dtype=float) for k in ANGLES}
    out["final_sphere_position"] = np.asarray(ds["final_sphere_position"].values)
    return out


def write() -> None:
    vals = compute()
    np.savez_compressed(PIN, machine=json.dumps(machine()), **vals)
    print(f"wrote {PIN}: angles {vals['repose_angle'].round(3).tolist()}")


if __name__ == "__main__":
    if "--write" in sys.argv:
        write()
    else:
        print(json.dumps(machine()))
