"""The jobs, one module each (balance, track, batch, calibrate, bench, simulate), taking options dataclasses.

Use them through :mod:`ballplate.api`, which gathers the public functions and
options in one place; the command line in :mod:`ballplate.commands` only turns
flags into these options and prints what comes back.
"""
