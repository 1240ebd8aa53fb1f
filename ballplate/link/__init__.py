"""Host side of the firmware protocol: framing, messages, the serial link, and what the loop uses.

``FirmwareLink`` (link.py) owns the port; ``FirmwareActuator`` and
``FirmwareBlockSource`` (devices.py) are what ``balance --live`` plugs in;
``RigSession`` (session.py) is every command's one way onto the live rig: connect,
identify, check the envelope, configure, home, enable, and on the way out level,
disable and close. The tools that build and flash the firmware image are
``firmware_tools``.
"""
