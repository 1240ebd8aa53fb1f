"""The tilt-aware pixel -> plate mapping against the camera model's truth, level and at the tilt limit."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.calibration.mapping_eval import AffineMapper, mapping_errors
from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera, pixel_to_plate
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper

RIG = RigConfig()


def lens_camera():
    cam = PinholeCamera.nominal(RIG)
    cam.dist = np.array([-0.2, 0.05, 0.001, -0.002, 0.01])
    cam.K[0, 1] = 0.2
    return cam


@settings(max_examples=60, deadline=None)
@given(u=st.floats(0, 315), v=st.floats(0, 207), roll=st.floats(-0.18, 0.18), pitch=st.floats(-0.18, 0.18),
       height=st.floats(0.03, 0.045))
def test_scalar_path_equals_camera_model(u, v, roll, pitch, height):
    cam = lens_camera()
    m = CameraMapper(RIG, cam)
    ref = pixel_to_plate(cam, RIG, np.array([[u, v]]), (height, roll, pitch), RIG.ball.radius)[0]
    assert np.allclose(m.to_plate(u, v, (height, roll, pitch)), ref, atol=1e-12)
    x, y = m.to_plate(u, v, (height, roll, pitch))
    assert np.allclose(m.to_pixel(x, y, (height, roll, pitch)), (u, v), atol=1e-6)


def test_ours_under_half_a_millimetre_where_linear_maps_err_by_millimetres():
    cam = lens_camera()
    rows = mapping_errors(RIG, cam, {"paper": PaperLinearMapper(RIG), "affine": AffineMapper(RIG, cam),
                                     "ours": CameraMapper(RIG, cam)}, step_mm=20.0)
    by = {(r.mapper, r.pose): r for r in rows}
    tilt = f"{RIG.loop.max_tilt_deg:g} deg"
    for pose in ("level", f"roll {tilt}", f"pitch {tilt}", f"diagonal {tilt}"):
        assert by[("ours", pose)].max_mm < 0.5
        assert by[("paper", pose)].mean_mm > 10.0  # the sketch's constants
        assert by[("affine", pose)].max_mm > 2.0  # even the best linear fit: the lens, then the tilt
    assert by[("affine", f"roll {tilt}")].mean_mm > 3.0


def test_paper_mapper_is_the_sketch():
    m = PaperLinearMapper(RIG)
    assert m.to_plate(158, 104) == (0.0, 0.0)
    x, y = m.to_plate(158 + 316 / 2, 104 + 208 / 2)  # a half frame right and down = one radius each
    assert math.isclose(x, 0.240) and math.isclose(y, 0.240)
