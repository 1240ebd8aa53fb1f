"""The firmware tools: the exact commands per board, the tool's own error line, a failing command stops the rest."""

import sys
from pathlib import Path

import pytest

from ballplate.core.errors import DeviceError
from ballplate.link import firmware_tools as ft

FW = Path("/src/firmware")


def test_an_avr_board_is_one_make_upload_with_its_port_board_and_programmer():
    assert ft.flash_commands("uno", "/dev/ttyACM0", FW) == [
        ["make", "-s", "-C", "/src/firmware", "upload", "PORT=/dev/ttyACM0", "BOARD=uno"]]
    assert ft.flash_commands("mega", "/dev/ttyUSB1", FW, "usbasp")[0][-3:] == [
        "PORT=/dev/ttyUSB1", "BOARD=mega", "PROGRAMMER=usbasp"]


def test_the_r4_is_bundled_then_compiled_and_uploaded_by_arduino_cli():
    build, compile_, upload = ft.flash_commands("r4", "/dev/ttyACM0", FW)
    assert build == ["make", "-s", "-C", "/src/firmware", "bundle"]
    assert compile_[1:] == ["compile", "--fqbn", "arduino:renesas_uno:minima", "/src/firmware/build/bundle/ballplate_fw"]
    assert upload[1:5] == ["upload", "-p", "/dev/ttyACM0", "--fqbn"] and compile_[0] == upload[0]


def test_the_error_line_is_the_tools_first_error_not_the_serial_noise():
    out = ("avrdude: ioctl(\"TIOCMGET\"): Inappropriate ioctl for device: error\n"
           "avrdude: stk500_recv(): programmer is not responding\n"
           "avrdude error: unable to open port /dev/ttyACM9\n\nbye\n")
    assert ft.tool_error(out) == "avrdude error: unable to open port /dev/ttyACM9"
    assert ft.tool_error("compiling\nlinking failed\n") == "linking failed"
    assert ft.tool_error("  \n") == "no output"


def _py(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_a_failing_command_stops_the_rest_and_says_why_in_one_line():
    run = ft.run_tools([_py("print('avrdude -p m328p -c arduino')"),
                        _py("import sys; print('compile error: no such file', file=sys.stderr); sys.exit(3)"),
                        _py("open('/nonexistent/never-run', 'w')")])
    assert not run.ok
    assert run.lines[0] == "avrdude -p m328p -c arduino"  # avrdude's own command line, as it printed it
    assert run.detail == f"{Path(sys.executable).name} failed: compile error: no such file"
    assert len(run.lines) == 2  # the third command never ran


def test_commands_that_succeed_are_listed_as_run():
    cmds = [_py("pass"), _py("print('ok')")]
    run = ft.run_tools(cmds)
    assert run.ok and run.detail == "" and run.lines == [" ".join(c) for c in cmds]


def test_a_missing_tool_is_named_with_what_to_install(monkeypatch):
    monkeypatch.setattr(ft.shutil, "which", lambda name: None if name == "avrdude" else f"/usr/bin/{name}")
    with pytest.raises(DeviceError, match="needs avrdude: apt-get install avrdude"):
        ft.need_tools("uno")
    ft.need_tools("r4")  # arduino-cli is found: nothing to say
    monkeypatch.setattr(ft.shutil, "which", lambda name: None)
    with pytest.raises(DeviceError, match="arduino-cli, which is not installed"):
        ft.need_tools("r4")
