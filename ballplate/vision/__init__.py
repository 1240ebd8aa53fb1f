"""Perception: sources of frames or blocks, the OpenCV colour tracker, the renderer.

Every source emits :class:`ballplate.core.types.Observation`; the OpenCV
tracker turns frames into the same :class:`ballplate.core.types.Block`
structures the Pixy2 reports, so nothing downstream cares which camera it was.
Submodules import cv2 themselves; importing this package stays cheap.
"""
