"""The paper's bundled tables and factor boxes as demcal arguments, and ``run_main`` (demcal in process,
output captured), shared by the CLI tests."""
import contextlib
import io
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "surrogate" / "data"
BBD = DATA / "tao2023_table5_bbd.csv"
PB = str(DATA / "tao2023_table2_pb.csv")
ASCENT = DATA / "tao2023_table4_ascent.csv"
#: Table 5 (Box-Behnken) box: S5, S6, S7
BBD_F = ["--factor", "friction_pw:0.30:0.34", "--factor", "friction_pp:0.36:0.48",
         "--factor", "rolling_friction_pp:0.074:0.122"]
#: Table 1 (Plackett-Burman) levels of the nine parameters (Young's modulus in MPa, as printed)
PB_BOX = [("poisson_ratio", 0.28, 0.48), ("density", 885, 1285), ("youngs_modulus", 9.88, 49.80),
          ("restitution_pp", 0.05, 0.20), ("friction_pw", 0.28, 0.38), ("friction_pp", 0.30, 0.60),
          ("rolling_friction_pp", 0.05, 0.17), ("restitution_pw", 0.29, 0.49), ("rolling_friction_pw", 0.05, 0.20)]
#: the nine and the paper's two dummy columns, as --factor arguments (Table 2 has 11 columns)
PB_F = [a for n, lo, hi in [*PB_BOX, ("dummy_1", -1, 1), ("dummy_2", -1, 1)] for a in ("--factor", f"{n}:{lo}:{hi}")]
#: the nine only
PB9_F = [a for n, lo, hi in PB_BOX for a in ("--factor", f"{n}:{lo}:{hi}")]


def run_main(argv) -> tuple[int, str, str]:
    """``inference.cli.main(argv)`` with stdout and stderr captured: (exit code, stdout, stderr)."""
    from inference.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()
