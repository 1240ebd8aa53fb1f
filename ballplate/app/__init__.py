"""The jobs, one module each (balance, track, teach, batch, calibrate, bench, identify, rig bring-up,
rig identify, flash): an options dataclass, its checks, the job and its report.

Use them through :mod:`ballplate.api`, which gathers the public functions and
options in one place; the command line in :mod:`ballplate.commands` only turns
flags into these options and prints what comes back. What a job computes lives
in the parts below, where a library user can call it without the job.
"""
