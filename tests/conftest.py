"""Suite-wide set-up.

Several tests stop a child process (``sim-rig``, ``balance --live``) with Ctrl-C, as a user would.
A shell without job control starts a background command (``(pytest &)``, some CI runners) with
SIGINT ignored, every child inherits that, and Python then installs no KeyboardInterrupt handler:
the children would never see the Ctrl-C. Restore the default at the start so those tests test the
program, not how the suite was launched.
"""

import signal


def pytest_configure(config):
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
