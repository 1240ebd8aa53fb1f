#!/usr/bin/env python3
"""Mutation testing of the modules where a silent bug costs most, with mutmut, one module at a time.

For each module, a scratch copy of the project gets a ``[tool.mutmut]`` section that mutates that
module only and runs only the fast tests that cover it (on 2 shared cores a whole-suite run per
mutant is out of the question); ``mutmut run`` runs there with one worker, and the score and the
surviving mutants (with their diffs) are printed. Not part of CI: minutes per module.

    python scripts/mutation.py --list                 # the modules and their tests
    python scripts/mutation.py metrics safety         # these modules (keys or paths, see --list)
    python scripts/mutation.py --all                  # every module (an hour or more)
    python scripts/mutation.py metrics --json out.json --keep /tmp/mut   # keep the scratch copy
    python scripts/mutation.py framing --recheck out.json    # only the survivors of an earlier run

The score is killed / (killed + survived); mutants that time out count as killed (mutmut's
"timeout" and "suspicious" are a test that did not finish), mutants no selected test reaches are
listed as "no tests". docs/benchmarks/mutation.md has the latest scores and what each survivor is.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# module key: (the file mutated, the fast tests that cover it)
MODULES: dict[str, tuple[str, list[str]]] = {
    "kinematics": ("ballplate/geometry/kinematics.py", ["tests/geometry/test_kinematics.py", "tests/geometry/test_kinematics_exact.py",
                                                       "tests/geometry/test_heave_kinematics.py"]),
    "fastkin": ("ballplate/geometry/fastkin.py", ["tests/sim/test_fastkin_params.py", "tests/geometry/test_kinematics.py",
                                              "tests/geometry/test_fastkin_exact.py"]),
    "ball": ("ballplate/sim/ball.py", ["tests/sim/test_physics.py", "tests/sim/test_ball_model.py"]),
    "steppers": ("ballplate/sim/steppers.py", ["tests/sim/test_steppers.py", "tests/sim/test_steppers_exact.py"]),
    "estimator": ("ballplate/control/estimator.py",
                  ["tests/control/test_estimator_exact.py", "tests/control/test_estimator.py",
                   "tests/control/test_estimator_timing.py"]),
    "pid": ("ballplate/control/controllers/pid.py",
            ["tests/control/test_pid_exact.py", "tests/control/test_directions.py"]),
    "pid-paper": ("ballplate/control/controllers/pid_paper.py",
                  ["tests/control/test_pid_exact.py", "tests/control/test_directions.py"]),
    "lqr": ("ballplate/control/controllers/lqr.py",
            ["tests/control/test_lqr_exact.py", "tests/control/test_lqr.py", "tests/control/test_directions.py"]),
    "lqr-rg": ("ballplate/control/controllers/lqr_rg.py",
               ["tests/control/test_lqr_rg_exact.py", "tests/control/test_lqr_rg.py",
                "tests/control/test_directions.py"]),
    "safety": ("ballplate/pipeline/safety.py", ["tests/pipeline/test_metrics_safety.py", "tests/pipeline/test_heave_safety.py"]),
    "health": ("ballplate/pipeline/health.py", ["tests/pipeline/test_health.py"]),
    "metrics": ("ballplate/pipeline/metrics.py",
                ["tests/pipeline/test_metrics_safety.py", "tests/pipeline/test_metrics_exact.py",
                 "tests/pipeline/test_first_day.py"]),
    "framing": ("ballplate/link/framing.py", ["tests/link/test_protocol.py", "tests/link/test_framing_exact.py",
                                              "tests/link/test_framing_fuzz.py"]),
    "messages": ("ballplate/link/messages.py", ["tests/link/test_protocol.py", "tests/link/test_framing_exact.py"]),
    "pixy2-protocol": ("ballplate/sources/pixy2_protocol.py",
                       ["tests/sources/test_pixy2_protocol.py", "tests/sources/test_pixy2_protocol_exact.py",
                        "tests/sources/test_pixy2_fuzz.py"]),
    # the views rendered at 640x480 take seconds each: the selection detects on the stored image files instead
    "boards": ("ballplate/calibration/boards.py",
               ["tests/calibration/test_boards.py", "tests/calibration/test_boards_exact.py",
                "--deselect", "tests/calibration/test_boards.py::test_chessboard_detection_is_subpixel_and_oriented",
                "--deselect", "tests/calibration/test_boards.py::test_charuco_full_and_partial_views",
                "--deselect", "tests/calibration/test_boards.py::test_a_view_turned_by_180_degrees_gives_the_same"]),
    "mapping": ("ballplate/geometry/mapping.py",
                ["tests/calibration/test_mapping.py", "tests/calibration/test_mapping_exact.py",
                 "tests/geometry/test_height_geometry.py"]),
    # the progress test runs identify in a child process, where no mutant is seen to be caught
    "identification": ("ballplate/calibration/identification.py",
                       ["tests/calibration/test_identification_exact.py", "tests/calibration/test_identify_solve.py",
                        "tests/app/test_identify.py",
                        "tests/app/test_identify_drive.py",
                        "--deselect", "tests/app/test_identify.py::test_identify_shows_its_progress_on_a_terminal"]),
    # the SIGKILL tests run the writer in a child process, where no mutant is seen to be caught (and the
    # track/batch one cannot start under mutmut): they stay in the suite, out of this selection
    "dataset": ("ballplate/sources/dataset_format.py",
                ["tests/sources/test_record_dataset.py", "tests/sources/test_dataset_crash_safety.py", "tests/sources/test_dataset_exact.py",
                 "--deselect", "tests/sources/test_record_dataset.py::test_killed_writer_keeps_everything_up_to_its_last_second",
                 "--deselect", "tests/sources/test_record_dataset.py::test_a_recording_faster_than_real_time_killed_early",
                 "--deselect", "tests/sources/test_record_dataset.py::test_track_and_batch_replay_malformed_rows",
                 "--deselect", "tests/sources/test_dataset_crash_safety.py::test_a_slow_source_killed_while_idle"]),
}

STATUS_RE = re.compile(r"^\s*(\S+): (killed|survived|timeout|suspicious|no tests|skipped|"
                       r"check was interrupted by user|segfault|not checked|caught by type check)\s*$")


def scratch_copy(dest: Path, module: str, tests: list[str]) -> None:
    """The project (code, tests, data) in ``dest`` with a [tool.mutmut] section for one module."""
    for name in ("ballplate", "tests", "datasets", "benchmarks", "scripts", "docs"):
        if (ROOT / name).exists():
            shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns("__pycache__", "mutants"))
    fw_lib = ROOT / "firmware" / "build" / "host"
    shutil.copytree(ROOT / "firmware", dest / "firmware", ignore=shutil.ignore_patterns("build"))
    if fw_lib.exists():
        shutil.copytree(fw_lib, dest / "firmware" / "build" / "host")
    text = (ROOT / "pyproject.toml").read_text()
    text = re.sub(r"\n\[tool\.mutmut\].*?(?=\n\[|\Z)", "\n", text, flags=re.S)
    text += ("\n[tool.mutmut]\n"
             f"source_paths = [\"ballplate\"]\n"
             f"only_mutate = [{json.dumps(module)}]\n"
             f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
             "pytest_add_cli_args = [\"-p\", \"no:cacheprovider\", \"-x\", \"-q\"]\n"
             "also_copy = [\"datasets\", \"firmware\", \"benchmarks\", \"scripts\", \"docs\"]\n")
    (dest / "pyproject.toml").write_text(text)


def run_module(key: str, keep: Path | None, timeout: float, previous: dict | None = None) -> dict:
    """One module's run; with ``previous`` (this module's entry of an earlier --json), only that
    run's survivors are run again and the counts are the earlier ones updated."""
    module, tests = MODULES[key]
    work = Path(tempfile.mkdtemp(prefix=f"mut-{key}-", dir=keep))
    scratch_copy(work, module, tests)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("PYTHONPATH", None)
    t0 = time.monotonic()
    names = [x["name"] for x in previous["survivors"]] if previous else []
    run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", "1", *names], cwd=work,
                         env=env, capture_output=True, text=True, timeout=timeout)
    took = time.monotonic() - t0
    res = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=env,
                         capture_output=True, text=True)
    counts: dict[str, int] = {}
    survivors: list[dict] = []
    for line in res.stdout.splitlines():
        m = STATUS_RE.match(line)
        if not m:
            continue
        name, status = m.groups()
        if previous and name not in names:
            continue  # not run again: its earlier result stands
        counts[status] = counts.get(status, 0) + 1
        if status in ("survived", "no tests"):
            diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, env=env,
                                  capture_output=True, text=True).stdout
            survivors.append({"name": name, "status": status, "diff": diff.strip()})
    killed = counts.get("killed", 0) + counts.get("timeout", 0) + counts.get("suspicious", 0) + \
        counts.get("segfault", 0)
    survived = counts.get("survived", 0)
    if previous:  # the earlier run's kills, and its total
        killed += previous["killed"]
        counts = {"killed": killed, "survived": survived, "no tests": counts.get("no tests", 0)}
    out = {"module": module, "tests": tests, "counts": counts, "killed": killed, "survived": survived,
           "no_tests": counts.get("no tests", 0),
           "score_pct": round(100.0 * killed / (killed + survived), 1) if killed + survived else None,
           "seconds": round(took), "survivors": survivors, "returncode": run.returncode}
    if run.returncode != 0 and not counts:
        out["error"] = (run.stdout + run.stderr)[-3000:]
    if keep is None:
        shutil.rmtree(work, ignore_errors=True)
    else:
        out["scratch"] = str(work)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modules", nargs="*", help="module keys or parts of their paths")
    ap.add_argument("--all", action="store_true", help="every module")
    ap.add_argument("--list", action="store_true", help="list the modules and their tests")
    ap.add_argument("--json", type=Path, help="also write the results (survivors' diffs included) here")
    ap.add_argument("--keep", type=Path, help="keep the scratch copies under this folder")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per module")
    ap.add_argument("--recheck", type=Path, help="an earlier --json: run only its survivors again")
    args = ap.parse_args(argv)
    if args.list:
        for key, (module, tests) in MODULES.items():
            print(f"{key:15s} {module:45s} {' '.join(Path(t).name for t in tests)}")
        return 0
    unknown = [w for w in args.modules if w not in MODULES and w not in {m for m, _ in MODULES.values()}]
    if unknown:
        ap.error(f"unknown module(s) {', '.join(unknown)} (see --list)")
    keys = list(MODULES) if args.all else [k for k in MODULES if k in args.modules or MODULES[k][0] in args.modules]
    if not keys:
        ap.error("name modules (see --list) or give --all")
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    results = []
    print("| module | mutants | killed | survived | no tests | score | time |")
    print("|---|---|---|---|---|---|---|")
    earlier = {r["module"]: r for r in json.loads(args.recheck.read_text())} if args.recheck else {}
    for key in keys:  # one at a time: never two mutmut runs at once on a shared machine
        r = run_module(key, args.keep, args.timeout, earlier.get(MODULES[key][0]))
        results.append(r)
        total = sum(r["counts"].values())
        score = f"{r['score_pct']:.1f} %" if r["score_pct"] is not None else "-"
        print(f"| {r['module']} | {total} | {r['killed']} | {r['survived']} | {r['no_tests']} | {score} "
              f"| {r['seconds']} s |", flush=True)
        if "error" in r:
            print(r["error"], file=sys.stderr)
        if args.json:
            args.json.write_text(json.dumps(results, indent=2) + "\n")
    for r in results:
        for s in r["survivors"]:
            print(f"\n## {s['status']}: {s['name']}\n{s['diff']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
