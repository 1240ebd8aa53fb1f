"""The live loop on a bad line: corruption, drops, duplicates and stalls between `balance --live` and `sim-rig`.

    python benchmarks/bench_faults.py [--seeds 1,2] [--duration 10] [--quick]

For each fault (applied by ``python -m ballplate.emulation.fault_relay`` to one direction of
the line) and each seed: ``ballplate sim-rig --seed N`` in its own process (the firmware's
own core, the simulated plant and Pixy2), the relay in its own process (in this one it
would share the interpreter with the loop and stall the line whenever the loop is busy),
and ``balance --live`` through the Python API for ``--duration`` seconds, once with the health monitor at its defaults
and once with its stopping rules off (``HealthLimits`` that never trip), to show what
the monitor changes. Per run it records the exit code, why the run stopped, whether the
ball was still on the plate when the rig disabled its motors (the rig's own truth, from
its log), the camera frames lost on the line (firmware frame counter) and the host's
frames that never reached the firmware (its STATUS counter). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from ballplate.app.balance import BalanceOptions, balance  # noqa: E402
from ballplate.emulation.fault_relay import Faults  # noqa: E402
from ballplate.pipeline.health import HealthLimits  # noqa: E402
from sim_rig_process import nominal_calibration, stop_sim_rig  # noqa: E402

OFF = HealthLimits(min_frame_share=0.0, min_detection=0.0, max_link_loss=1.01, lost_after_s=1e9)

CONDITIONS = [
    ("clean line", Faults(), Faults()),
    ("1 % corrupted, to the firmware", Faults(corrupt=0.01), Faults()),
    ("2 % corrupted, to the firmware", Faults(corrupt=0.02), Faults()),
    ("5 % corrupted, to the firmware", Faults(corrupt=0.05), Faults()),
    ("1 % corrupted, from the firmware", Faults(), Faults(corrupt=0.01)),
    ("2 % corrupted, from the firmware", Faults(), Faults(corrupt=0.02)),
    ("5 % corrupted, from the firmware", Faults(), Faults(corrupt=0.05)),
    ("1 % dropped + 1 % doubled, both ways", Faults(drop=0.01, duplicate=0.01), Faults(drop=0.01, duplicate=0.01)),
    ("300 ms stall to the firmware (once, mid-run)", Faults(stall_s=0.3, stall_first_s=5.0), Faults()),
    ("400 ms stall from the firmware (once, mid-run: a camera gap)", Faults(), Faults(stall_s=0.4, stall_first_s=5.0)),
]


class Child:
    """A child process (sim-rig, the relay); its log read without buffering surprises."""

    def __init__(self, args: list[str]):
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, env=env)
        self.buf = b""
        self.lines: list[str] = []
        self.wait_for(r"^pty ", 30)

    def _pump(self, timeout: float) -> None:
        ready, _, _ = select.select([self.proc.stdout.fileno()], [], [], timeout)
        if ready:
            chunk = os.read(self.proc.stdout.fileno(), 4096)
            self.buf += chunk
            while b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                self.lines.append(line.decode())

    def wait_for(self, pattern: str, timeout: float) -> int:
        end = time.monotonic() + timeout
        i = 0
        while time.monotonic() < end:
            while i < len(self.lines):
                if re.search(pattern, self.lines[i]):
                    return i
                i += 1
            self._pump(0.05)
        raise RuntimeError(f"sim-rig never printed {pattern!r}: {self.lines[-5:]}")

    def stop(self) -> None:
        stop_sim_rig(self.proc, timeout=10)


def relay_args(way: str, f: Faults) -> list[str]:
    flag = way.replace("_", "-")
    return [f"--corrupt-{flag}", str(f.corrupt), f"--drop-{flag}", str(f.drop), f"--duplicate-{flag}", str(f.duplicate),
            f"--stall-{flag}", str(f.stall_s), f"--stall-every-{flag}", str(f.stall_every_s),
            f"--stall-first-{flag}", str(f.stall_first_s)]


def one_run(tmp: Path, cal: Path, seed: int, to_fw: Faults, from_fw: Faults, duration: float, limits) -> dict:
    rig_path, relay_path = str(tmp / "rig"), str(tmp / "relay")
    rig = Child(["-m", "ballplate", "sim-rig", "--link", rig_path, "--seed", str(seed), "--duration", "120"])
    relay = Child(["-m", "ballplate.emulation.fault_relay", "--upstream", rig_path, "--link", relay_path, "--seed",
                   str(seed), *relay_args("to_fw", to_fw), *relay_args("from_fw", from_fw)])
    try:
        report = balance(BalanceOptions(mode="live", port=relay_path, calibration=str(cal), duration_s=duration,
                                        health=limits))
        code, stop, m = report.exit_code, report.result.stop, report.metrics
        try:
            i = rig.wait_for(r"IDLE disabled", 10)
            ball_line = rig.lines[rig.wait_for(r" ball ", 5)] if i is not None else ""
        except RuntimeError:
            ball_line = "ball unknown"
    except Exception as exc:  # noqa: BLE001 - a setup failure is a result too
        code, stop, m, ball_line = 2, None, {}, f"ball unknown ({exc})"
    finally:
        relay.stop()
        rig.stop()
    kept = bool(re.search(r"ball \((-?[\d.]+), (-?[\d.]+)\) mm", ball_line))
    cam = m.get("camera") or {}
    frames, lost = cam.get("frames", 0), cam.get("frames_lost", 0)
    link, fw = m.get("link") or {}, m.get("firmware") or {}
    sent = link.get("frames_out", 0)
    got = fw.get("rx_frames")
    return {"code": code, "reason": stop.reason.value if stop else "setup failed",
            "message": stop.message if stop else ball_line, "kept": kept, "duration": m.get("duration_s") or 0.0,
            "camera_lost": lost / (frames + lost) if frames + lost else math.nan,
            "commands_lost": (1 - got / sent) if got is not None and sent else math.nan}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="the clean line and 5 % only, monitor on")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    conditions = [c for c in CONDITIONS if not args.quick or c[0].startswith(("clean", "5 %"))]
    modes = [("on", HealthLimits())] + ([] if args.quick else [("off", OFF)])
    print(f"| fault | health monitor | ball kept | exit codes | stopped (at s) | camera frames lost | "
          f"host frames lost | ({len(seeds)} seeds, {args.duration:g} s runs)")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as d:
        tmp = Path(d)
        cal = nominal_calibration(tmp / "cal.toml")
        for name, to_fw, from_fw in conditions:
            for mode, limits in modes:
                runs = []
                for seed in seeds:
                    run_dir = tmp / f"r{len(runs)}"
                    run_dir.mkdir(exist_ok=True)
                    runs.append(one_run(run_dir, cal, seed, to_fw, from_fw, args.duration, limits))
                    print(f"  {name} / {mode} / seed {seed}: {runs[-1]}", file=sys.stderr, flush=True)
                kept = sum(r["kept"] for r in runs)
                codes = ", ".join(str(r["code"]) for r in runs)
                stops = "; ".join(f"{r['reason']} ({r['duration']:.1f})" for r in runs)
                cl = [r["camera_lost"] for r in runs if not math.isnan(r["camera_lost"])]
                hl = [r["commands_lost"] for r in runs if not math.isnan(r["commands_lost"])]
                fmt = lambda v: f"{min(v) * 100:.0f}-{max(v) * 100:.0f} %" if v else "n/a"  # noqa: E731
                print(f"| {name} | {mode} | {kept} of {len(runs)} | {codes} | {stops} | {fmt(cl)} | {fmt(hl)} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
