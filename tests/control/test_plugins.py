"""Third-party controllers through the 'ballplate.controllers' entry point, and `ballplate controllers`.

The example package in tests/plugin_example is made importable the way an
installer would leave it: its sources plus a .dist-info directory whose
entry_points.txt is written from the package's own pyproject.toml (pip cannot
build a wheel offline here: the `wheel` package is not installed), so the real
importlib.metadata discovery runs.
"""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from ballplate.cli import main
from ballplate.control import registry
from ballplate.core.errors import ControllerError

EXAMPLE = Path(__file__).resolve().parents[1] / "plugin_example"


def install_like_pip(target: Path, project: Path, entry_overrides: dict | None = None) -> None:
    meta = tomllib.loads((project / "pyproject.toml").read_text())["project"]
    eps = dict(meta["entry-points"]["ballplate.controllers"])
    eps.update(entry_overrides or {})
    for pkg in (project / "src").iterdir():
        if pkg.is_dir() and not pkg.name.startswith((".", "_")):
            shutil.copytree(pkg, target / pkg.name, ignore=shutil.ignore_patterns("__pycache__"))
    dist = target / f"{meta['name'].replace('-', '_')}-{meta['version']}.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {meta['name']}\nVersion: {meta['version']}\n")
    (dist / "entry_points.txt").write_text(
        "[ballplate.controllers]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))


@pytest.fixture
def plugin_path(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    install_like_pip(site, EXAMPLE)
    monkeypatch.syspath_prepend(str(site))
    yield site
    sys.modules.pop("ballplate_demo_pd", None)


def test_registry_finds_the_plugin_and_it_balances(plugin_path):
    from ballplate.evaluation.simulate import run_sim
    from ballplate.core.config import load_rig

    found = registry.all_controllers()
    assert "demo-pd" in found and "lqr" in found
    assert registry.plugin_controllers()["demo-pd"].__module__ == "ballplate_demo_pd"
    rig = load_rig("default")
    ctrl = registry.make_controller("demo-pd", rig, rig.control_period, {"kp": 4})
    assert ctrl.p == {"kp": 4.0, "kd": 5.0}
    res = run_sim(rig, "demo-pd", duration=3.0)
    assert not res.metrics["ball_lost"]
    assert abs(res.array("truth_x")[-1]) < 0.02  # it brought the ball in from 100 mm


def test_cli_lists_the_plugin_with_its_parameters(plugin_path, capsys):
    assert main(["controllers"]) == 0
    out = capsys.readouterr().out
    assert "demo-pd  [plugin ballplate-demo-pd 0.1.0]" in out
    assert "lqr-rg  [built-in]" in out and "pid-paper  [built-in]" in out
    assert main(["controllers", "demo-pd", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc[0]["name"] == "demo-pd" and [p["name"] for p in doc[0]["params"]] == ["kp", "kd"]


def test_plugin_in_a_fresh_interpreter_balances_the_ball_via_balance(plugin_path, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin_path), os.environ.get("PYTHONPATH", "")]))
    metrics = tmp_path / "m.json"
    proc = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--sim", "--controller", "demo-pd",
                           "--param", "kp=8", "--duration", "1", "--metrics", str(metrics)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    m = json.loads(metrics.read_text())
    # the plugin itself ran the whole second and moved the ball in from 100 mm without losing it
    assert m["controller"] == "demo-pd" and m["stopped"] == "duration" and m["frames"] == 60
    assert m["ball_lost"] is False and m["max_tilt_deg"] > 1.0 and m["rms_error_mm"] < 100.0


def test_a_plugin_never_replaces_a_builtin(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    install_like_pip(site, EXAMPLE, {"lqr": "ballplate_demo_pd:DemoPD"})
    monkeypatch.syspath_prepend(str(site))
    assert registry.all_controllers()["lqr"].__module__ == "ballplate.control.controllers.lqr"
    sys.modules.pop("ballplate_demo_pd", None)


def test_broken_plugin_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    site = tmp_path / "site"
    site.mkdir()
    install_like_pip(site, EXAMPLE, {"broken": "no_such_module_xyz:Thing"})
    monkeypatch.syspath_prepend(str(site))
    with pytest.raises(ControllerError, match="broken"):
        registry.all_controllers()
    assert main(["controllers"]) == 2
    err = capsys.readouterr().err.strip()
    assert "failed to load" in err and "\n" not in err
    sys.modules.pop("ballplate_demo_pd", None)


def test_unknown_controller_listing_is_an_error(capsys):
    assert main(["controllers", "nope"]) == 2
    assert "unknown controller 'nope'" in capsys.readouterr().err
