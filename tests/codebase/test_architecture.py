"""The architecture holds: one-way layers, no import cycle anywhere, a light ``--help``.

The graph is read from the source by ``scripts/import_graph.py`` (every import
statement, function-level ones included), so a lazy import inside a function
cannot hide a cycle or an import of the CLI from the library.
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "scripts" / "import_graph.py")
graph = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(graph)

MODS = graph.modules()
EDGES = graph.imports(MODS)


def test_no_module_imports_another_in_a_cycle():
    assert graph.cycles(list(MODS), EDGES) == []


def test_every_import_points_down_the_layers():
    assert graph.unknown_parts(MODS) == [], "a new part needs a rank in scripts/import_graph.py"
    assert graph.layer_breaks(EDGES) == []


def test_nothing_below_the_cli_imports_it():
    below = [(src, dst) for src, targets in EDGES.items() for dst in targets
             if graph.part_of(dst) == "cli" and graph.part_of(src) not in ("cli", "__main__")]
    assert below == []


def test_function_level_imports_are_part_of_the_graph():
    # the pipeline imports tqdm's progress bar inside a method; the sim camera the renderer at use
    assert "ballplate.sim.opencv_camera" in EDGES["ballplate.evaluation.simulate"]


def test_the_checks_catch_what_they_are_for():
    """The analysis itself: a cycle (direct or long), an upward import, an unranked part."""
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d2"}, "d2": set()}
    assert graph.cycles(list(edges), edges) == [["a", "b", "c"]]
    assert graph.layer_breaks({"ballplate.core.types": {"ballplate.pipeline.loop"}}) == [
        ("ballplate.core.types", "ballplate.pipeline.loop")]
    assert graph.layer_breaks({"ballplate.link.link": {"ballplate.sim.rig"}})  # sim sits above link
    assert graph.layer_breaks({"ballplate.link.devices": {"ballplate.emulation.virtual_rig"}})
    assert not graph.layer_breaks({"ballplate.emulation.virtual_rig": {"ballplate.sim.rig"}})
    assert graph.layer_breaks({"ballplate.app.track": {"ballplate.commands.track"}})
    assert graph.unknown_parts({"ballplate.widgets.x": None}) == ["widgets"]


def test_the_gym_part_sits_beside_app_and_nothing_below_imports_it():
    assert graph.layer_breaks({"ballplate.gym.balance": {"ballplate.evaluation.simulate"}}) == []
    assert graph.layer_breaks({"ballplate.evaluation.simulate": {"ballplate.gym.balance"}})
    assert graph.layer_breaks({"ballplate.gym.balance": {"ballplate.app.bench"}})  # peers do not import
    assert graph.layer_breaks({"ballplate.app.bench": {"ballplate.gym.balance"}})


def test_relative_and_function_level_imports_are_resolved(tmp_path, monkeypatch):
    pkg = tmp_path / "ballplate"
    (pkg / "core").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "core" / "__init__.py").write_text("")
    (pkg / "core" / "a.py").write_text("def f():\n    from . import b\n")
    (pkg / "core" / "b.py").write_text("from ballplate.core.a import f\n")
    monkeypatch.setattr(graph, "ROOT", tmp_path)
    monkeypatch.setattr(graph, "PACKAGE", pkg)
    mods = graph.modules()
    assert graph.cycles(list(mods), graph.imports(mods)) == [["ballplate.core.a", "ballplate.core.b"]]


@pytest.mark.parametrize("argv", [["--help"], ["track", "--help"], ["balance", "--help"]])
def test_help_imports_nothing_heavy(argv):
    code = ("import sys\nfrom ballplate.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "heavy = {'numpy', 'cv2', 'rerun', 'control', 'scipy', 'matplotlib', 'serial', 'tqdm'}\n"
            "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}), file=sys.stderr)\n")
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=ROOT)
    assert done.stderr.strip().splitlines()[-1] == "[]", done.stderr
