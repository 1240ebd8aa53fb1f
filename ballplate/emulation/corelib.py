"""The firmware's own C++ core, built for the host (firmware/build/host/libbpcore.so), via ctypes.

The library is built with ``make -C firmware lib`` on first use (or when a source is
newer than it). ``BALLPLATE_FIRMWARE_DIR`` points at another firmware tree.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import shutil
import subprocess
import threading
from pathlib import Path

from ballplate.core.errors import DeviceError, ProtocolError
from ballplate.link import protocol_table

_LOCK = threading.Lock()
_LIB: ctypes.CDLL | None = None


def firmware_dir() -> Path:
    env = os.environ.get("BALLPLATE_FIRMWARE_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "firmware"


def _stale(lib: Path, fw: Path) -> bool:
    if not lib.exists():
        return True
    built = lib.stat().st_mtime
    sources = [p for d in ("core", "host") for p in (fw / d).glob("*.[ch]*")]
    return any(p.stat().st_mtime > built for p in sources)


def build_library() -> Path:
    """Build (if needed) and return the path of libbpcore.so."""
    fw = firmware_dir()
    lib = fw / "build" / "host" / "libbpcore.so"
    if not (fw / "Makefile").exists():
        raise DeviceError(f"no firmware sources at {fw} (set BALLPLATE_FIRMWARE_DIR)")
    if not _stale(lib, fw):
        return lib
    missing = [t for t in ("make", "g++") if shutil.which(t) is None]
    if missing:
        raise DeviceError(f"building the host firmware needs {' and '.join(missing)}: "
                          "apt-get install build-essential")
    # Several processes may start at once (tests, a sim-rig beside a balance): one builds,
    # the others wait on the lock and then find the library fresh.
    lib.parent.mkdir(parents=True, exist_ok=True)
    with open(lib.parent / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if _stale(lib, fw):
            proc = subprocess.run(["make", "-s", "-C", str(fw), "lib"], capture_output=True,
                                  text=True)
            if proc.returncode != 0:
                lines = (proc.stderr or proc.stdout).strip().splitlines()
                tail = [ln for ln in lines if "error" in ln][:1] or lines[-1:] or ["?"]
                raise DeviceError(f"make -C {fw} lib failed: {tail[0]}")
    return lib


def load() -> ctypes.CDLL:
    """The loaded library, with its function signatures declared; checks its table hash."""
    global _LIB
    with _LOCK:
        if _LIB is not None:
            return _LIB
        lib = ctypes.CDLL(str(build_library()))
        P, U8, U32, I32 = ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint32, ctypes.c_int32
        sigs = {
            "bp_rig_new": (P, []), "bp_rig_free": (None, [P]),
            "bp_rig_rx": (None, [P, ctypes.c_char_p, U32]),
            "bp_rig_tx": (U32, [P, ctypes.c_char_p, U32]),
            "bp_rig_advance": (None, [P, U32]), "bp_rig_time_us": (U32, [P]),
            "bp_rig_state": (U8, [P]), "bp_rig_reason": (U8, [P]), "bp_rig_drivers": (U8, [P]),
            "bp_rig_tx_drops": (U32, [P]),
            "bp_rig_refused": (U32, [P]), "bp_rig_capped": (U32, [P]), "bp_envelope_hash": (U32, []),
            "bp_envelope_accepts": (ctypes.c_int, [ctypes.POINTER(I32), ctypes.POINTER(I32), ctypes.c_uint16]),
            "bp_envelope_home_ok": (ctypes.c_int, [ctypes.POINTER(I32)]),
            "bp_rig_table_hash": (U32, []), "bp_rig_protocol_version": (U32, []),
            "bp_rig_positions": (None, [P, ctypes.POINTER(I32)]),
            "bp_rig_targets": (None, [P, ctypes.POINTER(I32)]),
            "bp_rig_pixy_frame": (None, [P, ctypes.POINTER(I32), U32]),
            "bp_rig_pixy_corrupt_next": (None, [P]),
            "bp_rig_pixy_raw": (None, [P, ctypes.c_char_p, U32]),
            "bp_rig_pixy_checksum_errors": (U32, [P]),
            "bp_rig_next_event": (ctypes.c_int, [P, ctypes.POINTER(U32), ctypes.POINTER(U8),
                                                 ctypes.POINTER(U8)]),
        }
        for name, (res, args) in sigs.items():
            fn = getattr(lib, name)
            fn.restype = res
            fn.argtypes = args
        if lib.bp_rig_table_hash() != protocol_table.TABLE_HASH:
            raise ProtocolError("the host-built firmware is stale (table hash differs): "
                                f"run make -C {firmware_dir()} lib")
        _LIB = lib
        return lib


def envelope_accepts(home, steps, max_tilt_cdeg: int) -> bool:
    """The firmware's compiled envelope test itself (for checking the host's mirror)."""
    lib = load()
    a = (ctypes.c_int32 * 3)(*[int(v) for v in home])
    b = (ctypes.c_int32 * 3)(*[int(v) for v in steps])
    return bool(lib.bp_envelope_accepts(a, b, int(max_tilt_cdeg)))


def envelope_home_ok(home) -> bool:
    lib = load()
    return bool(lib.bp_envelope_home_ok((ctypes.c_int32 * 3)(*[int(v) for v in home])))


def envelope_hash() -> int:
    return int(load().bp_envelope_hash())


class CoreRig:
    """One instance of the firmware core in virtual time (the C++ HostRig)."""

    def __init__(self) -> None:
        self._lib = load()
        self._h = self._lib.bp_rig_new()
        self._buf = ctypes.create_string_buffer(4096)
        self._i32 = (ctypes.c_int32 * 3)()

    def close(self) -> None:
        if self._h:
            self._lib.bp_rig_free(self._h)
            self._h = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order
        try:
            self.close()
        except Exception:
            pass

    def _handle(self):
        if not self._h:
            raise DeviceError("the firmware core was closed")
        return self._h

    def rx(self, data: bytes) -> None:
        if data:
            self._lib.bp_rig_rx(self._handle(), data, len(data))

    def tx(self, max_bytes: int = 4096) -> bytes:
        n = self._lib.bp_rig_tx(self._handle(), self._buf, min(max_bytes, len(self._buf)))
        return self._buf.raw[:n]

    def advance(self, dt_us: int) -> None:
        self._lib.bp_rig_advance(self._handle(), int(dt_us))

    @property
    def time_us(self) -> int:
        return self._lib.bp_rig_time_us(self._handle())

    @property
    def state(self) -> int:
        return self._lib.bp_rig_state(self._handle())

    @property
    def reason(self) -> int:
        return self._lib.bp_rig_reason(self._handle())

    @property
    def drivers_enabled(self) -> bool:
        return bool(self._lib.bp_rig_drivers(self._handle()))

    @property
    def tx_drops(self) -> int:
        return self._lib.bp_rig_tx_drops(self._handle())

    @property
    def refused(self) -> int:
        """Targets the firmware refused (outside its envelope)."""
        return self._lib.bp_rig_refused(self._handle())

    @property
    def capped(self) -> int:
        """Targets the firmware moved back (a step bigger than the speed limit allows)."""
        return self._lib.bp_rig_capped(self._handle())

    def positions(self) -> tuple[int, int, int]:
        self._lib.bp_rig_positions(self._handle(), self._i32)
        return tuple(self._i32)

    def targets(self) -> tuple[int, int, int]:
        self._lib.bp_rig_targets(self._handle(), self._i32)
        return tuple(self._i32)

    def pixy_frame(self, blocks) -> None:
        """A new camera frame: blocks as (signature, x, y, width, height, angle, index, age)."""
        flat = [int(v) for b in blocks for v in b]
        arr = (ctypes.c_int32 * max(len(flat), 1))(*flat)
        self._lib.bp_rig_pixy_frame(self._handle(), arr, len(flat) // 8)

    def pixy_raw(self, data: bytes) -> None:
        """Answer the firmware's next getBlocks with exactly these bytes."""
        self._lib.bp_rig_pixy_raw(self._handle(), data, len(data))

    @property
    def pixy_checksum_errors(self) -> int:
        return self._lib.bp_rig_pixy_checksum_errors(self._handle())

    def pixy_corrupt_next(self) -> None:
        self._lib.bp_rig_pixy_corrupt_next(self._handle())

    def events(self) -> list[tuple[int, int, int]]:
        """State changes since the last call: (t_us, state, reason)."""
        out = []
        t, s, r = ctypes.c_uint32(), ctypes.c_uint8(), ctypes.c_uint8()
        while self._lib.bp_rig_next_event(self._handle(), ctypes.byref(t), ctypes.byref(s), ctypes.byref(r)):
            out.append((t.value, s.value, r.value))
        return out
