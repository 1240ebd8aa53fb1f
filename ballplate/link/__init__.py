"""Host side of the firmware protocol: framing, messages, the serial link, and what the loop uses.

``FirmwareLink`` (link.py) owns the port; ``FirmwareActuator`` and
``FirmwareBlockSource`` (devices.py) are what ``balance --live`` plugs in.
"""
