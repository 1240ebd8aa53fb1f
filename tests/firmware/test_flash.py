"""``ballplate flash``: avrdude, the bootloader and the IDENTIFY checks, on a simulated Uno.

The Uno is bp_simavr with Optiboot built from Debian's source (``make -C firmware optiboot``) at
the top of a blank flash, resetting whenever a program opens its port (the Uno's DTR auto-reset):
the real avrdude writes and verifies the image through the real bootloader, the chip resets into
it, and ballplate checks what answers. A board with a newer firmware cannot exist here: a small
stand-in on a pty answers IDENTIFY with the next protocol version.
"""

import os
import struct
import subprocess
import sys
import threading

import pytest

from ballplate.link import protocol_table
from ballplate.link.framing import FrameDecoder, encode_frame
from cli_in_process import run_main
from test_firmware_build import FW, make, need


def ballplate(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "ballplate", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def simulated_uno(tmp_path):
    need("make", "avr-gcc", "avr-size", "simavr")
    make("optiboot", "simavr")
    link = tmp_path / "ttyUNO"
    proc = subprocess.Popen([str(FW / "build/simavr/bp_simavr"), "--bootloader",
                             str(FW / "build/optiboot/optiboot_atmega328.hex"), "--reset-on-open",
                             "--link", str(link)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("pty "):
            break
    yield str(link)
    proc.terminate()
    proc.communicate(timeout=10)


def test_flash_a_blank_uno_then_again_over_this_build(simulated_uno):
    first = ballplate("flash", "--port", simulated_uno, "--identify-timeout", "3")
    assert first.returncode == 0, first.stdout + first.stderr
    lines = first.stdout.splitlines()
    assert lines[0] == f"before: no ballplate firmware answered on {simulated_uno}"
    hexfile = FW / "build" / "avr-uno" / "ballplate_fw.hex"
    assert lines[1] == (f"avrdude -p atmega328p -c arduino -P {simulated_uno} -b 115200 -D "
                        f"-U flash:w:{hexfile}:i")
    assert lines[2] == f"after: protocol v{protocol_table.PROTOCOL_VERSION}, table 0x{protocol_table.TABLE_HASH:08x}, board avr: this build's firmware"
    # the board now runs this build: it is identified before flashing, and flashed again
    again = ballplate("flash", "--port", simulated_uno, "--identify-timeout", "3")
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.splitlines()[0] == f"before: protocol v{protocol_table.PROTOCOL_VERSION}, table 0x{protocol_table.TABLE_HASH:08x}, board avr"


class NewerFirmware:
    """A pty that answers IDENTIFY as a firmware one protocol version ahead; records every byte."""

    def __init__(self):
        self.master, slave = os.openpty()
        import tty

        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave = slave
        self.received = b""
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import select

        dec = FrameDecoder()
        while not self.stop:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            data = os.read(self.master, 4096)
            self.received += data
            for f in dec.feed(data):
                if f.msg == protocol_table.BY_NAME["IDENTIFY"].id:
                    payload = struct.pack("<BHIIHHIBB", f.seq, protocol_table.PROTOCOL_VERSION + 1, 0x12345678, 20000, 250,
                                          8000, 200000, 1, 1)
                    os.write(self.master, encode_frame(0, protocol_table.BY_NAME["IDENTIFY_REPLY"].id, payload))

    def close(self):
        self.stop = True
        self.thread.join(2)
        os.close(self.master)
        os.close(self._slave)


def test_flash_refuses_a_board_with_a_newer_protocol_and_runs_nothing():
    need("make", "avr-gcc")
    board = NewerFirmware()
    try:
        proc = ballplate("flash", "--port", board.path, "--identify-timeout", "3")
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert f"runs ballplate firmware protocol v{protocol_table.PROTOCOL_VERSION + 1}, newer than this build's " \
               f"v{protocol_table.PROTOCOL_VERSION}" in proc.stderr
        # only IDENTIFY frames reached the board, no STK500 sync ("0 ") from avrdude
        assert board.received and all(f.msg == protocol_table.BY_NAME["IDENTIFY"].id for f in FrameDecoder().feed(board.received))
        assert b"0 " not in board.received
        # --force goes on to avrdude (here with a programmer id avrdude does not know, so it stops at once)
        forced = ballplate("flash", "--port", board.path, "--identify-timeout", "3", "--force",
                           "--programmer", "nosuchprogrammer")
        assert forced.returncode == 1, forced.stdout + forced.stderr
        assert "avrdude -p atmega328p -c nosuchprogrammer" in forced.stdout
        assert "ballplate flash: flash failed: avrdude" in forced.stdout
    finally:
        board.close()


def test_flash_dry_run_prints_the_exact_commands_and_bad_input_is_one_line(tmp_path):
    # through main() in this process: the two tests above run flash as a real process
    need("make")

    def flash(*args):
        code, out, err = run_main(["flash", *args])
        return subprocess.CompletedProcess(args, code, out, err)

    for board, mcu, prog in (("uno", "atmega328p", "arduino"), ("mega", "atmega2560", "wiring")):
        proc = flash("--port", "/dev/ttyACM0", "--board", board, "--dry-run")
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == (f"avrdude -p {mcu} -c {prog} -P /dev/ttyACM0 -b 115200 -D "
                                       f"-U flash:w:{FW / 'build' / f'avr-{board}' / 'ballplate_fw.hex'}:i")
    proc = flash("--port", "/dev/ttyACM0", "--board", "uno", "--programmer", "usbasp", "--dry-run")
    assert "-c usbasp" in proc.stdout
    r4 = flash("--port", "/dev/ttyACM0", "--board", "r4", "--dry-run")
    assert "compile --fqbn arduino:renesas_uno:minima" in r4.stdout
    assert f"upload -p /dev/ttyACM0 --fqbn arduino:renesas_uno:minima {FW}/build/bundle/ballplate_fw" in r4.stdout
    for args, words in ((["--port", str(tmp_path / "nothing")], "no such port"),
                        (["--port", "/dev/ttyACM0", "--board", "r4", "--programmer", "usbasp"], "only for the AVR"),
                        (["--port", "/dev/ttyACM0", "--identify-timeout", "0"], "must be positive")):
        bad = flash(*args)
        assert bad.returncode == 2 and words in bad.stderr and bad.stderr.count("\n") == 1, bad.stderr
    if subprocess.run(["sh", "-c", "command -v arduino-cli"], capture_output=True).returncode != 0:
        port = tmp_path / "port"
        port.write_text("")
        no_cli = flash("--port", str(port), "--board", "r4")
        assert no_cli.returncode == 2 and "arduino-cli, which is not installed" in no_cli.stderr


def test_make_upload_without_a_port_says_so():
    need("make")
    proc = subprocess.run(["make", "-C", str(FW), "upload"], capture_output=True, text=True)
    assert proc.returncode != 0 and "PORT is required" in proc.stderr
