"""Candidate serial ports for the firmware, from pyserial's port listing."""

from __future__ import annotations

from dataclasses import dataclass

# USB vendor ids of boards and USB-serial bridges the rig is likely to use
KNOWN_VIDS = {
    0x2341: "Arduino", 0x2A03: "Arduino", 0x1A86: "CH340 USB-serial", 0x0403: "FTDI USB-serial",
    0x10C4: "CP210x USB-serial", 0x239A: "Adafruit", 0x1B4F: "SparkFun",
}


@dataclass(frozen=True)
class PortInfo:
    device: str
    description: str
    vid: int | None
    pid: int | None
    serial_number: str | None
    likely: bool  # an Arduino or a common USB-serial bridge

    @property
    def kind(self) -> str:
        return KNOWN_VIDS.get(self.vid, "") if self.vid is not None else ""


def list_ports(include_all: bool = False) -> list[PortInfo]:
    """Ports pyserial sees; by default only USB ones and ttyACM/ttyUSB, likely first."""
    from serial.tools import list_ports as lp

    out = []
    for p in lp.comports():
        likely = p.vid in KNOWN_VIDS
        usb = p.vid is not None or any(k in p.device for k in ("ttyACM", "ttyUSB", "usbmodem",
                                                                "usbserial", "COM"))
        if include_all or usb:
            out.append(PortInfo(p.device, p.description or "", p.vid, p.pid, p.serial_number, likely))
    out.sort(key=lambda q: (not q.likely, q.device))
    return out
