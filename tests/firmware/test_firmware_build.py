"""The firmware builds and its host unit tests pass; the AVR image runs in simavr.

Needs g++/make (host tests), gcc-avr + arduino-mk + arduino-core-avr (AVR image) and
simavr + libsimavr-dev (smoke test): scripts/install.sh installs them. A missing tool
fails with what to install; nothing is skipped.
"""

import fcntl
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ballplate.core.config import load_rig
from ballplate.geometry.kinematics import Kinematics
from ballplate.link import protocol_table
from ballplate.link.envelope import Envelope
from ballplate.link.link import FirmwareLink

FW = Path(__file__).resolve().parents[2] / "firmware"
NEEDS = {"make": "make", "g++": "g++", "avr-gcc": "gcc-avr avr-libc",
         "avr-size": "binutils-avr", "simavr": "simavr"}


def need(*tools):
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        pkgs = " ".join(sorted({NEEDS[t] for t in missing}))
        pytest.fail(f"missing {', '.join(missing)}: apt-get install {pkgs} (scripts/install.sh)")
    if "avr-gcc" in tools and not Path("/usr/share/arduino/Arduino.mk").exists():
        pytest.fail("missing arduino-mk: apt-get install arduino-mk arduino-core-avr")
    if "simavr" in tools and not Path("/usr/include/simavr/sim_avr.h").exists():
        pytest.fail("missing simavr headers: apt-get install libsimavr-dev")


def make(*targets, **env):
    """``make -C firmware`` one build at a time: this file and tests/firmware/test_flash.py share build/simavr and the AVR
    objects, and under ``pytest -n auto`` they run in two workers at once."""
    (FW / "build").mkdir(exist_ok=True)
    with open(FW / "build" / ".tests.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.run(["make", "-C", str(FW), *targets, *[f"{k}={v}" for k, v in env.items()]],
                              capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc.stdout


def test_host_unit_tests_and_decoder_fuzz_pass():
    need("make", "g++")
    out = make("test")
    assert re.search(r"\d+ tests, \d+ checks, 0 failures", out), out[-1500:]
    fuzz = re.search(r"fuzz: (\d+) valid \((\d+) received, 0 missed\), (\d+) mutated, (\d+) garbage.*"
                     r"false accepts 0", out)
    assert fuzz, out
    assert sum(int(fuzz.group(i)) for i in (1, 3, 4)) >= 100_000


def _avr_image() -> Path:
    need("make", "avr-gcc", "avr-size")
    out = make("avr", PROFILE=1)
    prog = re.search(r"Program:\s+(\d+) bytes", out)
    data = re.search(r"Data:\s+(\d+) bytes", out)
    elf = FW / "build" / "avr-uno-profile" / "ballplate_fw.elf"
    if prog is None:  # up to date: ask avr-size
        size = subprocess.run(["avr-size", "--mcu=atmega328p", "-C", "--format=avr", str(elf)],
                              capture_output=True, text=True).stdout
        prog = re.search(r"Program:\s+(\d+) bytes", size)
        data = re.search(r"Data:\s+(\d+) bytes", size)
    assert int(prog.group(1)) < 32256  # flash minus the Optiboot bootloader
    assert int(data.group(1)) < 1536  # leaves 512 bytes of the 2 KB RAM for the stack
    return elf


def test_avr_image_builds_and_fits_an_uno():
    assert _avr_image().exists()


def test_avr_image_builds_and_fits_a_mega():
    """The image ``ballplate flash --board mega`` uploads: the same sketch for the atmega2560."""
    need("make", "avr-gcc", "avr-size")
    make("avr", BOARD="mega")
    elf = FW / "build" / "avr-mega" / "ballplate_fw.elf"
    assert elf.with_suffix(".hex").exists()
    size = subprocess.run(["avr-size", "--mcu=atmega2560", "-C", "--format=avr", str(elf)],
                          capture_output=True, text=True).stdout
    assert int(re.search(r"Program:\s+(\d+) bytes", size).group(1)) < 253952  # 256 KB minus the 8 KB bootloader
    assert int(re.search(r"Data:\s+(\d+) bytes", size).group(1)) < 8192


def test_avr_image_in_simavr_identify_move_watchdog(tmp_path):
    elf = _avr_image()
    need("simavr")
    make("simavr")
    link_path = tmp_path / "ttyAVR"
    proc = subprocess.Popen([str(FW / "build" / "simavr" / "bp_simavr"), str(elf), "--link",
                             str(link_path), "--profile", "C0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            if line.startswith("pty "):
                break
        # simavr is slower than the real chip here: generous host timeouts
        link = FirmwareLink(str(link_path), timeout=1.0, identify_timeout=20).open()
        assert link.identity["board"] == 1 and link.identity["table_hash"] == protocol_table.TABLE_HASH
        env = Envelope.from_rig(load_rig())
        assert link.identity["envelope_hash"] == env.hash  # the AVR image carries the same envelope
        home = list(env.nominal_home)
        link.request("SET_LIMITS", min_steps=list(env.low), max_steps=list(env.high),
                     max_speed_steps_s=6000, max_accel_steps_s2=30000, safe_speed_steps_s=1000,
                     max_tilt_cdeg=1000)
        link.request("SET_HOME", home_steps=home)
        link.request("ZERO", steps=home)
        link.request("ENABLE", on=1)
        # outside the envelope: refused by the AVR's own check (float maths on an 8-bit core)
        assert link.request("SET_TARGETS", steps=[env.high[0], home[1], home[2]],
                            ok_codes=(protocol_table.BY_CODE_NAME["OUTSIDE_ENVELOPE"],))["code"] == protocol_table.BY_CODE_NAME["OUTSIDE_ENVELOPE"]
        target = [int(v) for v in Kinematics(load_rig()).solve(load_rig().geometry.home_height, 0.0,
                                                              math.radians(9.0)).steps]
        end = time.monotonic() + 30
        while time.monotonic() < end and not (link.status and link.status["position"] == target):
            link.send_nowait("SET_TARGETS", steps=target)
            time.sleep(0.03)
        assert link.status["position"] == target
        t_quiet = link.request("PING", token=7)["fw_time_us"]  # the last command the firmware saw
        link.wait_status(lambda s: s["state"] == protocol_table.BY_STATE_NAME["HOLD"], 20)
        hold = [e for e in link.events if e["state"] == protocol_table.BY_STATE_NAME["HOLD"]]
        assert hold and hold[0]["reason"] == protocol_table.BY_CODE_NAME["WATCHDOG"]
        assert 0.250 <= (hold[0]["t_us"] - t_quiet) * 1e-6 <= 0.260
        link.wait_status(lambda s: s["position"] == home, 60)  # levelled at the safe speed
        assert link.status["isr_cycles_max"] < 800  # the step ISR fits its 50 us tick
        link.close()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    prof = re.search(r"profile C0: (\d+) pulses, mean ([\d.]+) cycles, max (\d+) cycles", err)
    assert prof, err
    assert int(prof.group(3)) < 800


@pytest.mark.parametrize("board,mcu", [("uno", "atmega328p"), ("mega", "atmega2560")])
def test_pixy2_passthrough_sketch_builds(board, mcu):
    """The Arduino pass-through for a Pixy2 on the board's UART pins (SoftwareSerial on an Uno)."""
    need("make", "avr-gcc", "avr-size")
    make("passthrough", BOARD=board)
    hexfile = FW / "build" / f"passthrough-{board}" / "pixy2_passthrough.hex"
    elf = hexfile.with_suffix(".elf")
    assert hexfile.exists() and elf.exists()
    syms = subprocess.run(["avr-nm", "-C", str(elf)], capture_output=True, text=True).stdout
    # the Uno has one hardware UART (USB), so the camera goes through SoftwareSerial; the Mega uses Serial1
    assert ("SoftwareSerial" in syms) == (board == "uno")


def test_pixy2_passthrough_image_in_simavr_carries_the_camera_protocol(tmp_path):
    """The Mega build in simavr between the host's Pixy2 reader and a Pixy2 stand-in on Serial1.

    The reader talks to the pass-through's USB UART exactly as to a camera on a USB-serial
    adapter; the sketch moves the bytes to and from the stand-in at the camera's 19200 baud.
    """
    from pixy2_standin import DEFAULT_VERSION, Pixy2Standin

    from ballplate.core.types import Block
    from ballplate.sources.pixy2_serial import Pixy2Serial

    need("make", "avr-gcc", "avr-size", "simavr")
    make("passthrough", BOARD="mega")
    make("simavr")
    elf = FW / "build" / "passthrough-mega" / "pixy2_passthrough.elf"
    ball = Block(1, 120, 80, 25, 25, 0.0, 3, 17)
    frames = [[ball], [], [Block(2, 30, 40, 10, 12, 0.0, 4, 1), ball]]
    with Pixy2Standin(frames, resolution=(316, 208), fps_value=60, baud=19200) as camera:
        link = tmp_path / "ttyPT"
        proc = subprocess.Popen([str(FW / "build" / "simavr" / "bp_simavr"), str(elf), "--mcu", "atmega2560",
                                 "--baud", "19200", "--uart1", camera.port, "--link", str(link)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            for line in proc.stdout:
                if line.startswith("pty "):
                    break
            # generous timeouts: every byte crosses two simulated 19200 baud UARTs
            with Pixy2Serial(str(link), 19200, reply_timeout_s=1.0, handshake_s=20.0, frame_timeout_s=5.0) as pixy:
                assert pixy.version == DEFAULT_VERSION and pixy.resolution == (316, 208)
                assert pixy.get_fps() == 60
                got = [pixy.get_blocks() for _ in range(3)]
                pixy.set_lamp(True, False)
            assert [[(b.signature, b.x, b.y, b.width, b.height) for b in f] for f in got] == \
                [[(1, 120, 80, 25, 25)], [], [(1, 120, 80, 25, 25), (2, 30, 40, 10, 12)]]
            assert camera.lamp == (1, 0)
        finally:
            proc.terminate()
            _, err = proc.communicate(timeout=10)
    assert "simulated" in err, err


def test_host_library_builds_once_when_many_processes_start_together(tmp_path):
    """CI saw two commands race on libbpcore.so; the build is now locked and atomic."""
    need("make", "g++")
    fw = tmp_path / "firmware"
    shutil.copytree(FW, fw, ignore=shutil.ignore_patterns("build"))
    env = dict(os.environ, BALLPLATE_FIRMWARE_DIR=str(fw))
    code = "from ballplate.emulation import corelib; corelib.load(); print('ok')"
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [err[-500:] for _, err in results]
    assert all(out.strip() == "ok" for out, _ in results)
    assert not list((fw / "build" / "host").glob("*.tmp"))


def _r4_core() -> Path | None:
    """The UNO R4 core the r4 build uses by default: the vendored one beside the repository, else arduino-cli's."""
    vendored = FW.parents[1] / "shared" / "vendor" / "arduino-renesas"
    if (vendored / "boards.txt").exists():
        return vendored
    installed = sorted((Path.home() / ".arduino15/packages/arduino/hardware/renesas_uno").glob("*/boards.txt"))
    return installed[-1].parent if installed else None


def need_r4():
    """The r4 build's toolchain and core. CI installs both; a developer machine without them skips."""
    missing = []
    if shutil.which("arm-none-eabi-g++") is None:
        missing.append("arm-none-eabi-g++ (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                       "libstdc++-arm-none-eabi-newlib, as scripts/install.sh does)")
    if _r4_core() is None:
        missing.append("an UNO R4 core (../shared/vendor/arduino-renesas or arduino-cli core install "
                       "arduino:renesas_uno)")
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI must build the UNO R4 firmware; missing {'; '.join(missing)}")
        pytest.skip(f"UNO R4 build not possible on this machine: missing {'; '.join(missing)}")
    need("make")


def test_r4_build_compiles_sketch_and_core_and_checks_the_board_layer_against_the_core():
    """make -C firmware r4: the sketch (which failed on BP_POLL_BEGIN before), firmware/core and the core."""
    need_r4()
    out = make("r4")
    ours = re.search(r"r4: our objects \(sketch \+ firmware/core\): (\d+) text, (\d+) data, (\d+) bss", out)
    assert ours, out
    text, data, bss = (int(v) for v in ours.groups())
    assert 1000 < text + data < 256 * 1024 and data + bss < 32 * 1024
    api = re.search(r"r4: API check: all (\d+) symbols our objects use are defined by the core's objects", out)
    assert api, out
    assert re.search(r"r4: Arduino core \+ variant \+ SPI objects: \d+ text", out)
    core = _r4_core()
    if (core / "variants/MINIMA/libs/libfsp.a").exists():
        assert "r4: fits the UNO R4 Minima" in out and (FW / "build/r4/ballplate_fw.bin").exists()
    else:
        assert "r4: NOT LINKED" in out and "libfsp.a is missing" in out
    # the board layer calls the FspTimer API the core defines (mangled names carry the signatures)
    sketch = FW / "build/r4/sketch/ballplate_fw.ino.o"
    used = subprocess.run(["arm-none-eabi-nm", "-u", "-C", str(sketch)], capture_output=True, text=True).stdout
    for api_call in ("FspTimer::begin(", "FspTimer::setup_overflow_irq(", "FspTimer::open()", "FspTimer::start()",
                     "FspTimer::get_available_timer(", "_SerialUSB::availableForWrite()", "g_pin_cfg"):
        assert api_call in used, api_call
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", "-C", str(sketch)], capture_output=True, text=True).stdout
    isr = dis.split("step_isr(", 1)[1].split("\n\n", 1)[0]
    assert "digitalWrite" not in isr and "R_IOPORT" not in isr  # port registers only in the 20 kHz ISR


def test_our_warnings_are_errors_on_r4_and_avr_but_not_the_cores(tmp_path):
    """A warning in our sketch stops both builds; the cores' own warnings (Print.cpp on AVR) do not."""
    need_r4()
    need("avr-gcc")
    fw = tmp_path / "firmware"
    shutil.copytree(FW, fw, ignore=shutil.ignore_patterns("build"), symlinks=True)
    sketch = fw / "ballplate_fw" / "ballplate_fw.ino"
    sketch.write_text(sketch.read_text() + "\nvoid bp_warning_probe() { int unused_probe = 1; }\n")
    r4 = subprocess.run(["make", "-C", str(fw), "-f", "r4.mk", "build/r4/sketch/ballplate_fw.ino.o",
                         f"ARDUINO_RENESAS={_r4_core()}"], capture_output=True, text=True, timeout=300)
    assert r4.returncode != 0 and "unused_probe" in r4.stderr and "-Werror" in r4.stderr, r4.stderr[-1500:]
    avr = subprocess.run(["make", "-C", str(fw / "ballplate_fw"), "-f", "../avr.mk",
                          "../build/avr-uno/ballplate_fw.ino.o"], capture_output=True, text=True, timeout=300)
    assert avr.returncode != 0 and "unused_probe" in avr.stderr and "-Werror" in avr.stderr, avr.stderr[-1500:]
