"""What a command imports before it works: counted in modules, not timed (a shared machine is noisy).

python-control took 4.3 s of lqr-rg's 5.2 s start; the run path needs only a Riccati solve
(ballplate.control.riccati). ``--help`` and the parser import no numpy. The budgets are the counts
measured when they were set (pid 350, lqr-rg 511, the parser 149 modules) with about 15 % room.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

_PROBE = """
import contextlib, io, json, sys
from ballplate.cli import build_parser, main
argv = json.loads(sys.argv[1])
with contextlib.redirect_stdout(io.StringIO()):
    main(argv) if argv else build_parser()
print(json.dumps(sorted(sys.modules)))
"""


def _modules(argv: list[str]) -> set[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(argv)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.splitlines()[-1]))


@pytest.mark.parametrize("controller, budget", [("pid", 400), ("lqr-rg", 590)])
def test_a_simulated_run_imports_no_design_tools(controller, budget):
    mods = _modules(["balance", "--sim", "--duration", "0.1", "--controller", controller])
    heavy = {"control", "matplotlib", "rerun", "cv2", "scipy.signal"} & mods
    assert not heavy, f"the run path imports {sorted(heavy)}"
    assert len(mods) <= budget, f"{len(mods)} modules imported, budget {budget}"


def test_the_parser_imports_no_numpy():
    mods = _modules([])
    assert "numpy" not in mods and "cv2" not in mods
    assert len(mods) <= 175, f"{len(mods)} modules imported for the parser, budget 175"
