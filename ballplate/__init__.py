"""ballplate: software for a ball-balancing 3-RPS Stewart platform.

Kept import-light on purpose: ``ballplate --help`` must answer fast, so
nothing heavy (cv2, rerun, control) is imported at package level.
"""

__version__ = "0.1.0"
