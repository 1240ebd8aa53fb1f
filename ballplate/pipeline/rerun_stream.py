"""Where a run's Rerun recording goes: the script flags, checked before a run starts, the stream opened and closed.

A library user's run can send its recording to a file, a viewer or stdout the way the
command line does; Rerun is imported only when a recording is asked for.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from ballplate.core.errors import BallplateError
from ballplate.core.files import check_writable, ensure_parent


@dataclass
class RerunOptions:
    """Rerun's usual script flags (as ``rr.script_add_args``).

    Attributes
    ----------
    save : str, optional
        Write the recording to this ``.rrd`` file.
    spawn, connect, serve, stdout : bool
        Spawn a viewer, stream to a running one (at ``url``), host a web viewer,
        or write the recording to standard output.
    url : str, optional
        The viewer's address for ``connect``.
    headless : bool
        Never open a GUI.
    """

    save: str | None = None
    spawn: bool = False
    connect: bool = False
    url: str | None = None
    serve: bool = False
    stdout: bool = False
    headless: bool = False

    @property
    def wanted(self) -> bool:
        return bool(self.save or self.spawn or self.connect or self.serve or self.stdout or self.url)

    def prepare(self) -> None:
        """Check the options and make the ``--save`` file's folder: before a recording opens, here or in a writer."""
        self.check()
        if self.save:
            ensure_parent(self.save)

    def check(self) -> None:
        """Refuse a bad output before a run starts.

        Rerun sends a recording to one place: two of --save, --stdout, --spawn,
        --connect and --serve would leave all but one silently unused.
        """
        chosen = [flag for flag, on in (("--save", self.save), ("--stdout", self.stdout), ("--spawn", self.spawn),
                                        ("--connect", self.connect), ("--serve", self.serve)) if on]
        if len(chosen) > 1:
            raise BallplateError(f"{' and '.join(chosen)}: Rerun writes a recording to one place; choose one "
                                 "(open a saved file later with `rerun FILE.rrd`)")
        if self.url and not (self.connect or self.serve):
            raise BallplateError("--url applies to --connect (the viewer's address)")
        if self.headless and self.spawn:
            raise BallplateError("--headless and --spawn: --spawn opens a viewer window")
        if self.save:
            if Path(self.save).suffix != ".rrd":
                raise BallplateError(f"--save {self.save}: expected a .rrd file name")
            check_writable(self.save, "--save")
        if self.spawn and sys.platform.startswith("linux") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise BallplateError("--spawn needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set): "
                                 "use --save FILE.rrd, or --serve for a web viewer")
        if self.connect:
            viewer_reachable(self.url)


VIEWER_TIMEOUT_S = 3.0
DEFAULT_VIEWER = ("127.0.0.1", 9876)


def viewer_reachable(url: str | None, timeout_s: float = VIEWER_TIMEOUT_S) -> None:
    """Fail in ``timeout_s`` with one line when no Rerun viewer listens at ``url``.

    Rerun's own connect retries in the background while the recording piles up,
    and its flush at exit then waits on a viewer that is not there.
    """
    import socket
    from urllib.parse import urlsplit

    host, port = DEFAULT_VIEWER
    if url:
        parts = urlsplit(url if "://" in url else f"rerun+http://{url}")
        try:
            host, port = parts.hostname or host, parts.port or port
        except ValueError:
            raise BallplateError(f"--url {url}: not a viewer address (e.g. rerun+http://127.0.0.1:9876/proxy)") from None
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        where = url or f"{host}:{port}"
        raise BallplateError(f"--connect: no Rerun viewer answers at {where} within {timeout_s:g} s "
                             f"({exc.strerror or exc}); start one with `rerun`, or use --save FILE.rrd") from None


def open_rerun(options: RerunOptions, application_id: str = "ballplate", blueprint=None):
    """A recording stream for the Rerun options, or None when none was asked for."""
    if not options.wanted:
        return None
    import rerun as rr

    options.prepare()
    # a viewer opens only on --spawn (rr.script_setup would spawn one by default), never with --headless
    ns = argparse.Namespace(headless=options.headless or not options.spawn, connect=options.connect,
                            serve=options.serve, url=options.url, save=options.save, stdout=options.stdout)
    if blueprint is None:
        from ballplate.pipeline.rerun_sink import balance_blueprint

        blueprint = balance_blueprint()
    return rr.script_setup(ns, application_id, default_blueprint=blueprint)


def close_rerun(options: RerunOptions, recording) -> None:
    if recording is None:
        return
    import rerun as rr

    ns = argparse.Namespace(headless=True, connect=options.connect, serve=options.serve, url=options.url,
                            save=options.save, stdout=options.stdout)
    try:
        # a viewer that went away must not hold the run's end (or Ctrl-C) forever
        recording.flush(timeout_sec=10.0 if (options.connect or options.spawn) else 1e9)
    except RuntimeError as exc:
        print(f"warning: the Rerun viewer did not take the whole recording: {exc}", file=sys.stderr)
    rr.script_teardown(ns)
