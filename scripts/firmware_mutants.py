#!/usr/bin/env python3
"""Hand-written mutants of the firmware core, each applied to a copy of firmware/ and run through
``make -C <copy> test`` (the host unit tests, fuzz included, under ASan/UBSan): every mutant must
make the tests fail. Not part of CI (a build per mutant, about a minute each on one core).

    python scripts/firmware_mutants.py            # all mutants, a table on stdout
    python scripts/firmware_mutants.py --list     # what they are
    python scripts/firmware_mutants.py -k cobs    # the ones whose name contains "cobs"

Exit code 0 when every mutant was caught, 1 when one survived (or did not apply).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str  # inside firmware/
    old: str  # must occur exactly once
    new: str
    why: str  # the bug it stands for


MUTANTS = [
    # COBS
    Mutant("cobs-encode-block-254", "core/cobs.cpp", "if (++code == 0xFF) {", "if (++code == 0xFE) {",
           "the encoder closes a block one byte early"),
    Mutant("cobs-decode-zero-after-full-block", "core/cobs.cpp", "if (code != 0xFF && i < len) out[o++] = 0;",
           "if (i < len) out[o++] = 0;", "a zero inserted after a full 254-byte block"),
    Mutant("cobs-decode-accepts-zero-data", "core/cobs.cpp", "if (b == 0) return -1;", "if (false) return -1;",
           "a zero inside a block accepted"),
    Mutant("cobs-decode-bounds", "core/cobs.cpp", "static_cast<uint16_t>(i + code) > len) return -1;",
           "static_cast<uint16_t>(i + code) > len + 1) return -1;", "a block running past the input read"),
    # framing
    Mutant("framer-no-crc-check", "core/framer.cpp",
           "if (crc32(body_, static_cast<uint16_t>(len - kCrcBytes)) != got) {",
           "if (false && crc32(body_, static_cast<uint16_t>(len - kCrcBytes)) != got) {",
           "the receiver's CRC check removed"),
    Mutant("framer-short-frame", "core/framer.cpp", "if (len < 2 + kCrcBytes ||", "if (len < 2 ||",
           "a frame shorter than seq + msg + CRC accepted"),
    # (ignoring the overflow flag is an equivalent mutant: a full buffer of kRawMax COBS bytes
    # decodes to more than MAX_FRAME bytes, which the length check refuses anyway)
    Mutant("framer-overflow-sticks", "core/framer.cpp", "  n_ = 0;\n  overflow_ = false;\n", "  n_ = 0;\n",
           "the overflow flag never cleared: every frame after an overlong one lost"),
    Mutant("framer-crc-over-short-body", "core/framer.cpp",
           "const uint32_t crc = crc32(body, static_cast<uint16_t>(len + 2));",
           "const uint32_t crc = crc32(body, static_cast<uint16_t>(len + 1));",
           "the writer's CRC leaves out the last payload byte"),
    # motion
    Mutant("motion-no-speed-limit", "core/motion.cpp", "if (v_des > speed_limit) v_des = speed_limit;",
           "if (false) v_des = speed_limit;", "the speed limit ignored"),
    Mutant("motion-double-accel", "core/motion.cpp", "v = (v + dv < v_des) ? v + dv : v_des;",
           "v = (v + 2 * dv < v_des) ? v + 2 * dv : v_des;", "speeding up at twice the acceleration limit"),
    Mutant("motion-late-braking", "core/motion.cpp", "fabsf(static_cast<float>(d)) - fabsf(v) * dt * 0.5f;",
           "fabsf(static_cast<float>(d)) + fabsf(v) * dt * 0.5f;", "braking half a step late"),
    Mutant("motion-direction", "core/motion.cpp", "  if (v > 0) {\n    gen.dir_mask", "  if (v < 0) {\n    gen.dir_mask",
           "the direction pin inverted"),
    # firmware state machine and limits
    Mutant("fw-watchdog-500ms", "core/firmware.cpp", "now_us - last_cmd_us_ > kWatchdogUs)",
           "now_us - last_cmd_us_ > 2 * kWatchdogUs)", "the watchdog at 500 ms instead of 250"),
    Mutant("fw-retransmission-redone", "core/firmware.cpp", "if (have_last_ && f.seq == last_seq_ && f.msg == last_msg_) {",
           "if (false) {", "a retransmitted command executed again"),
    Mutant("fw-estop-not-latched", "core/firmware.cpp", "  if (latched) return CODE_IN_ESTOP;\n",
           "  (void)latched;\n", "commands obeyed in ESTOP/FAULT"),
    Mutant("fw-no-upper-travel-clamp", "core/firmware.cpp",
           "    if (t[i] > limits_.max_steps[i]) { t[i] = limits_.max_steps[i]; clamped = true; }\n  }\n  // 3.",
           "  }\n  // 3.", "targets above the travel limit not clamped"),
    Mutant("fw-no-step-cap", "core/firmware.cpp", "const bool capped = biggest > target_step_;",
           "const bool capped = false;", "a big step not capped by the speed limit"),
    Mutant("fw-no-position-fault", "core/firmware.cpp",
           "if (p < limits_.min_steps[i] - kTravelMargin || p > limits_.max_steps[i] + kTravelMargin) {",
           "if (p < limits_.min_steps[i] - kTravelMargin) {", "a position past the upper travel not a FAULT"),
]


def run_one(m: Mutant, src: Path, timeout: float) -> tuple[str, float, str]:
    """('caught' | 'SURVIVED' | 'did not apply' | 'did not compile', seconds, last lines of the output)."""
    with tempfile.TemporaryDirectory(prefix="fwmut-") as tmp:
        copy = Path(tmp) / "firmware"
        shutil.copytree(src, copy, ignore=shutil.ignore_patterns("build"))
        target = copy / m.path
        text = target.read_text()
        if text.count(m.old) != 1:
            return "did not apply", 0.0, f"{m.path}: the original text occurs {text.count(m.old)} times"
        target.write_text(text.replace(m.old, m.new))
        t0 = time.monotonic()
        try:
            out = subprocess.run(["make", "-s", "-C", str(copy), "test"], capture_output=True, text=True,
                                 timeout=timeout)
        except subprocess.TimeoutExpired:
            return "caught", time.monotonic() - t0, "timed out (a hang counts as caught)"
        took = time.monotonic() - t0
        tail = (out.stdout + out.stderr).strip().splitlines()
        if not (copy / "build" / "host" / "test_core").exists():  # a mutant the compiler refuses tests nothing
            errors = [line for line in tail if "error" in line]
            return "did not compile", took, "; ".join(errors[:2])
        failed = [line for line in tail if "FAILED" in line or "failed" in line]
        if out.returncode == 0:
            return "SURVIVED", took, "\n".join(tail[-2:])
        return "caught", took, "; ".join(failed[:3]) or "\n".join(tail[-2:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-k", default="", help="only mutants whose name contains this")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if args.k in m.name]
    if args.list:
        for m in chosen:
            print(f"{m.name:36s} {m.path:20s} {m.why}")
        return 0
    src = ROOT / "firmware"
    survived = 0
    print(f"| mutant | file | bug | result | failing tests |\n|---|---|---|---|---|")
    for m in chosen:
        result, took, detail = run_one(m, src, args.timeout)
        survived += result != "caught"
        print(f"| {m.name} | {m.path} | {m.why} | {result} ({took:.0f} s) | {detail.replace('|', '/')} |", flush=True)
    print(f"\n{len(chosen) - survived} of {len(chosen)} mutants caught by `make -C firmware test`")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
