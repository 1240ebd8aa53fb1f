"""``ballplate ports``: pyserial's listing, and probing a port that runs the firmware."""

import json

from ballplate.cli import main
from ballplate.commands.ports import _probe
from ballplate.link import protocol_table
from ballplate.link.ports import list_ports
from ballplate.emulation.virtual_port import VirtualFirmware


def test_ports_json_lists_what_pyserial_sees(capsys):
    assert main(["ports", "--all", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["device"] for r in rows] == [p.device for p in list_ports(include_all=True)]


def test_ports_text_output(capsys, monkeypatch):
    from ballplate.link import ports

    monkeypatch.setattr(ports, "list_ports", lambda include_all=False: [])
    assert main(["ports"]) == 0
    assert capsys.readouterr().out.startswith("no candidate serial ports")
    found = [ports.PortInfo("/dev/ttyACM0", "Arduino Uno", 0x2341, 0x0043, "A1", True),
             ports.PortInfo("/dev/ttyUSB3", "", None, None, None, False)]
    monkeypatch.setattr(ports, "list_ports", lambda include_all=False: found)
    assert main(["ports"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "* /dev/ttyACM0           Arduino Uno [2341:0043]",
        "  /dev/ttyUSB3           ",
        "* = an Arduino or a common USB-serial bridge"]


def test_probe_recognises_the_firmware(tmp_path):
    with VirtualFirmware(tmp_path / "ttyV") as vf:
        assert _probe(vf.path).startswith(f"ballplate firmware v{protocol_table.PROTOCOL_VERSION} (host, BOOT)")
    assert _probe(str(tmp_path / "none")).startswith("no firmware: cannot open")


def test_virtual_port_never_replaces_a_real_file(tmp_path):
    import pytest

    from ballplate.core.errors import DeviceError

    victim = tmp_path / "ttyREAL"
    victim.write_text("keep me")
    with pytest.raises(DeviceError, match="not a symlink"):
        VirtualFirmware(victim).start()
    assert victim.read_text() == "keep me"
