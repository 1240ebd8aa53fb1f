"""Calibration: boards, intrinsics, plate pose, the pixel -> plate mapping, and the rig file the
measurements are saved into (``rig_file``: loaded and checked all the way down, edited keeping its comments)."""
