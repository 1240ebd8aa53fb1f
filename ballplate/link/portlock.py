"""One process per serial port: a lock file that names its holder, freed by the kernel when it dies.

Two commands driving one rig (a second ``balance --live``, a ``flash`` while ``rig jog`` runs) would
interleave their frames and the firmware would obey both. Every command that opens a live port holds
:class:`PortLock` for as long as it uses it: a :class:`ballplate.core.holder_lock.HolderLock` on
``ballplate-<port name>.lock`` in the shared lock directory, so the second process is refused with
one line that names the first (pid and command), and a holder killed with SIGKILL frees the port.

The port is named by its resolved path, so ``/dev/serial/by-id/...`` and the ``/dev/ttyACM0`` it points
to share one lock. ``sim-rig`` locks its link path under another role (``link``), so a client of
that link is not refused by the emulator that serves it. Within one process the lock is re-entrant
(``flash`` holds it across avrdude and the IDENTIFY checks inside it).
"""

from __future__ import annotations

import os

from ballplate.core.errors import DeviceError
from ballplate.core.holder_lock import LOCK_DIR_ENV, HolderLock, lock_dir, this_command  # noqa: F401 - re-exported


class PortInUseError(DeviceError):
    """Another live process holds the port (or the sim-rig link)."""


def port_key(port: str | os.PathLike) -> str:
    """The port's lock name: its resolved path with separators replaced (``dev_ttyACM0``)."""
    resolved = os.path.realpath(os.fspath(port))
    return resolved.strip(os.sep).replace(os.sep, "_") or "root"


def lock_path(port: str | os.PathLike, role: str = "port") -> str:
    """Where the lock file of ``port`` lives (``role="link"``: a sim-rig's link path, not resolved)."""
    if role == "port":
        name = port_key(port)
    else:
        name = f"{role}-" + os.path.abspath(os.fspath(port)).strip(os.sep).replace(os.sep, "_")
    return os.path.join(lock_dir(), f"ballplate-{name}.lock")


class PortLock(HolderLock):
    """The exclusive lock on one port for this process; a context manager, re-entrant in a process.

    Parameters
    ----------
    port : str
        The serial port (or, with ``role="link"``, the sim-rig link path).
    role : str
        ``"port"`` for a command using the port, ``"link"`` for the sim-rig that creates it.
    what : str
        How the refusal names the thing locked.
    """

    def __init__(self, port: str | os.PathLike, role: str = "port", what: str = "port"):
        self.port = os.fspath(port)
        self.role = role
        super().__init__(lock_path(self.port, role), self.port, busy=PortInUseError, what=what,
                         failed=DeviceError)

    def acquire(self) -> "PortLock":
        """Take the lock, or raise :class:`PortInUseError` naming the holder (pid and command)."""
        if not self.held:
            self.path = lock_path(self.port, self.role)  # resolved now: a link may not exist when we are made
        super().acquire()
        return self
