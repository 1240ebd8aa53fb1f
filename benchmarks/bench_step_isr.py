"""What the 20 kHz step interrupt costs: port writes against digitalWrite, and the UNO R4's budget.

    python benchmarks/bench_step_isr.py [--seconds 2]

1. Builds the Uno R3 image twice with the profile pins (PROFILE=1): the board layer as shipped
   (single-instruction port writes) and PINS=digitalwrite (the same ISR through the Arduino core's
   digitalWrite, six of them per tick when all three motors step and change direction, as a first
   port to a new board would write it). Runs each in simavr with the three motors commanded at
   6000 steps/s, alternating direction every 0.25 s, and prints the ISR's cycles from the profile
   pin (A0), the share of the 800-cycle tick (16 MHz / 20 kHz) and the firmware's own worst
   timer-match-to-ISR-end.
2. With arm-none-eabi-g++ (make -C firmware r4): the UNO R4's budget at 48 MHz (2400 cycles per
   tick) and the size of its compiled ISR (instructions in step_isr and the step generator's tick,
   from the object's disassembly; no R4 runs here, so no cycle count is measured for it).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ballplate.link.link import FirmwareLink  # noqa: E402

FW = Path(__file__).resolve().parents[1] / "firmware"
AVR_HZ = 16_000_000
R4_HZ = 48_000_000
TICK_HZ = 20_000


def run_avr(pins: str, seconds: float) -> dict:
    env = ["PROFILE=1"] + (["PINS=digitalwrite"] if pins == "digitalwrite" else [])
    subprocess.run(["make", "-s", "-C", str(FW), "avr", *env], check=True, capture_output=True)
    subprocess.run(["make", "-s", "-C", str(FW), "simavr"], check=True, capture_output=True)
    suffix = "-profile" + ("-digitalwrite" if pins == "digitalwrite" else "")
    elf = FW / "build" / f"avr-uno{suffix}" / "ballplate_fw.elf"
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "ttyAVR")
        proc = subprocess.Popen([str(FW / "build/simavr/bp_simavr"), str(elf), "--link", path,
                                 "--profile", "C0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for line in proc.stdout:
            if line.startswith("pty "):
                break
        worst_fw = 0
        try:
            with FirmwareLink(path, timeout=1.0, identify_timeout=20) as link:
                link.request("SET_LIMITS", min_steps=[-60000] * 3, max_steps=[60000] * 3,
                             max_speed_steps_s=6000, max_accel_steps_s2=200000, safe_speed_steps_s=1000)
                link.request("SET_HOME", home_steps=[0, 0, 0])
                link.request("ZERO", steps=[0, 0, 0])
                link.request("ENABLE", on=1)
                t_end = None
                sign = 1
                flip_at = 0.0
                while True:
                    s = link.status
                    fw_t = s["t_us"] * 1e-6 if s else 0.0
                    if fw_t >= flip_at:  # reverse all three: the direction writes run too
                        sign, flip_at = -sign, fw_t + 0.25
                    link.send_nowait("SET_TARGETS", steps=[sign * 50000, -sign * 50000, sign * 50000])
                    if s:
                        worst_fw = max(worst_fw, s["isr_cycles_max"])
                        t_end = t_end or fw_t + seconds
                        if fw_t >= t_end:
                            break
                    time.sleep(0.02)
        finally:
            proc.terminate()
            _, err = proc.communicate(timeout=10)
    prof = re.search(r"profile C0: (\d+) pulses, mean ([\d.]+) cycles, max (\d+) cycles, period ([\d.]+)", err)
    if not prof:
        raise SystemExit(f"no profile line from bp_simavr: {err[-400:]}")
    return {"pulses": int(prof.group(1)), "mean": float(prof.group(2)), "max": int(prof.group(3)),
            "period": float(prof.group(4)), "fw_worst": worst_fw}


def r4_isr_size() -> str | None:
    if shutil.which("arm-none-eabi-objdump") is None:
        return None
    proc = subprocess.run(["make", "-s", "-C", str(FW), "r4"], capture_output=True, text=True)
    obj = FW / "build" / "r4" / "sketch" / "ballplate_fw.ino.o"
    if proc.returncode != 0 or not obj.exists():
        return None
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", "-C", str(obj)], capture_output=True, text=True).stdout
    funcs = {}
    for block in dis.split("\n\n"):
        head = re.match(r"[0-9a-f]+ <(.+)>:", block.strip())
        if head:
            funcs[head.group(1)] = sum(1 for ln in block.splitlines()[1:] if re.match(r"\s+[0-9a-f]+:\s", ln))
    isr = {k: v for k, v in funcs.items() if "step_isr" in k}
    tick = {k: v for k, v in funcs.items() if "StepGen::tick" in k or "tick()" in k}
    parts = [f"{k}: {v} instructions" for k, v in {**isr, **tick}.items()]
    return "; ".join(parts) if parts else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="AVR time with the motors moving per build")
    args = ap.parse_args()
    budget_avr = AVR_HZ / TICK_HZ
    print(f"AVR (ATmega328P 16 MHz in simavr, three motors at 6000 steps/s reversing every 0.25 s): "
          f"{budget_avr:.0f} cycles per 50 us tick")
    results = {}
    for pins in ("ports", "digitalwrite"):
        r = run_avr(pins, args.seconds)
        results[pins] = r
        print(f"  {pins:>12}: ISR body {r['mean']:.1f} cycles mean, {r['max']} max over {r['pulses']} ticks "
              f"({r['mean'] / budget_avr * 100:.1f} % / {r['max'] / budget_avr * 100:.1f} % of the tick); "
              f"firmware's worst timer-match-to-ISR-end {r['fw_worst']} cycles")
    d = results["digitalwrite"]["max"] - results["ports"]["max"]
    print(f"  digitalWrite costs {results['digitalwrite']['mean'] - results['ports']['mean']:.1f} cycles more "
          f"per tick on average, {d} more in the worst tick")
    budget_r4 = R4_HZ / TICK_HZ
    print(f"UNO R4 Minima (RA4M1 Cortex-M4F 48 MHz): {budget_r4:.0f} cycles per tick "
          f"({budget_r4 / budget_avr:.0f}x the AVR's); board layer: PCNTR3 port set/reset stores")
    size = r4_isr_size()
    print(f"  compiled R4 ISR: {size}" if size else "  (arm-none-eabi toolchain or r4 build not available)")


if __name__ == "__main__":
    main()
