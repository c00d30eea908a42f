"""demcal main: bad input is one line and exit 2; a bug keeps its traceback; a closed pipe is quiet;
the paper's S1..S9 map is the same in jaxdem and surrogate, which do not import each other."""
import subprocess
import sys
from pathlib import Path

import pytest

from inference import cli

BBD = str(Path(__file__).resolve().parents[2] / "surrogate" / "data" / "tao2023_table5_bbd.csv")


def test_a_keyerror_from_a_bug_is_not_bad_input(monkeypatch):
    def buggy(args):
        return {}["missing"]

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    parser._subparsers._group_actions[0].choices["rsm"].set_defaults(func=buggy)
    with pytest.raises(KeyError):
        cli.main(["rsm", BBD, "--response", "repose_angle"])


def test_broken_pipe_is_quiet():
    r = subprocess.run(f"{sys.executable} -m inference.cli rsm {BBD} --factor friction_pw --factor friction_pp "
                       "--factor rolling_friction_pp --response repose_angle | head -1",
                       shell=True, capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() and "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr


def test_paper_symbols_agree_and_packages_stay_apart():
    from jaxdem.scenarios.lifted_cylinder import PAPER_SYMBOLS
    from surrogate.paper_data import PARAMETER_SYMBOLS

    assert {s: n for s, n in PARAMETER_SYMBOLS.items() if not n.startswith("dummy")} == PAPER_SYMBOLS
    assert sorted(PAPER_SYMBOLS, key=lambda s: int(s[1:])) == [f"S{k}" for k in range(1, 10)]
    for pkg, other in (("jaxdem.scenarios.lifted_cylinder", "surrogate"), ("surrogate.paper_data", "jaxdem")):
        code = f"import sys, {pkg}; print(any(m == '{other}' or m.startswith('{other}.') for m in sys.modules))"
        assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=120).stdout.strip() == "False", (pkg, other)
