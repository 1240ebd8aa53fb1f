"""Calibration: boards, intrinsics, plate pose, and the pixel -> plate mapping."""
