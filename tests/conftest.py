"""Suite-wide set-up.

Several tests stop a child process (``sim-rig``, ``balance --live``) with Ctrl-C, as a user would.
A shell without job control starts a background command (``(pytest &)``, some CI runners) with
SIGINT ignored, every child inherits that, and Python then installs no KeyboardInterrupt handler:
the children would never see the Ctrl-C. Restore the default at the start so those tests test the
program, not how the suite was launched.

Each test process (each xdist worker) takes its own lock directory, inherited by the commands it starts:
the port locks are named after the pty, and a pty number freed by one worker's test can be handed to
another's while the first still holds its lock; nor should a suite see a real rig's locks on this machine.

Tests marked ``realtime`` (wall-time runs against a virtual rig) are rerun when a machine stall, not the
code, failed them: ``realtime_runs.py``.

Under ``-n auto`` a worker a core computes and a lane of its own runs the real-time files, and the files go
out longest first: ``worker_lanes.py`` (a plugin from here, not from ``pytest_configure``: xdist counts its
workers before that).
"""

import os
import shutil
import signal
import tempfile

import realtime_runs

pytest_plugins = ["worker_lanes"]


def pytest_configure(config):
    config.pluginmanager.register(realtime_runs, "realtime-runs")
    # a directory this suite made (the xdist controller's, inherited by its workers) is replaced in each worker
    if not os.environ.get("BALLPLATE_LOCK_DIR") or os.environ.get("BALLPLATE_TEST_LOCKS_BY") not in (None, str(os.getpid())):
        before = {key: os.environ.get(key) for key in ("BALLPLATE_LOCK_DIR", "BALLPLATE_TEST_LOCKS_BY")}
        locks = tempfile.mkdtemp(prefix="ballplate-test-locks-")
        os.environ["BALLPLATE_LOCK_DIR"] = locks
        os.environ["BALLPLATE_TEST_LOCKS_BY"] = str(os.getpid())

        def restore():
            # the session's directory goes, and the environment is as it was: a second session in this
            # process (mutmut runs pytest many times in one) makes its own
            shutil.rmtree(locks, ignore_errors=True)
            for key, value in before.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value

        config.add_cleanup(restore)
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
