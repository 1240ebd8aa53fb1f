"""The perspective offset model against the renderer's ray-cast silhouettes."""

import math

import pytest

from ballplate.core.config import load_rig
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper, SilhouetteCorrectedMapper, corrected
from ballplate.geometry.silhouette import centre_pixel, silhouette_centre
from ballplate.vision.render import RenderOptions, RigRenderer

RIG = load_rig(None)
HOME = RIG.geometry.home_height
R = RIG.ball.radius


@pytest.mark.parametrize("distortion", [None, (-0.3, 0.08, 0.0, 0.0, 0.0)])
def test_model_matches_rendered_silhouettes_and_inverts(distortion):
    r = RigRenderer(RIG, options=RenderOptions(noise_std=0.0, supersample=8), distortion=distortion)
    for xy, pose in (((0.15, -0.2), (HOME, 0.08, -0.05)), ((-0.1, 0.18), (HOME, -0.06, 0.1)), ((0.0, 0.0), None)):
        pose = pose or (HOME, 0.0, 0.0)
        _, t = r.render(xy, pose)
        s = silhouette_centre(r.camera, r.ball_centre_base(xy, pose), R)
        assert math.hypot(s[0] - t["u_px"], s[1] - t["v_px"]) < 0.02
        c = centre_pixel(r.camera, RIG, (t["u_px"], t["v_px"]), pose, R)
        assert math.hypot(c[0] - t["centre_u_px"], c[1] - t["centre_v_px"]) < 0.02


@pytest.mark.parametrize("distortion", [None, (-0.3, 0.08, 0.0, 0.0, 0.0)])
def test_corrected_mapping_recovers_the_plate_position(distortion):
    r = RigRenderer(RIG, options=RenderOptions(noise_std=0.0, supersample=8), distortion=distortion)
    raw = CameraMapper(RIG, r.camera)
    fixed = corrected(raw)
    # closed form inside the mapper without distortion, the traced outline with it
    assert isinstance(fixed, CameraMapper if distortion is None else SilhouetteCorrectedMapper)
    pose = (HOME, 0.07, -0.07)
    _, t = r.render((0.15, -0.19), pose)
    x0, y0 = raw.to_plate(t["u_px"], t["v_px"], pose)
    x1, y1 = fixed.to_plate(t["u_px"], t["v_px"], pose)
    err_raw = math.hypot(x0 * 1000 - t["x_mm"], y0 * 1000 - t["y_mm"])
    err_fixed = math.hypot(x1 * 1000 - t["x_mm"], y1 * 1000 - t["y_mm"])
    assert err_fixed < 0.02 and err_fixed < err_raw / 2
    assert err_raw > (0.1 if distortion is None else 0.04)  # barrel distortion squeezes the offset
    u, v = fixed.to_pixel(0.15, -0.19, pose)
    assert math.hypot(u - t["u_px"], v - t["v_px"]) < 0.02
    paper = PaperLinearMapper(RIG)
    assert corrected(paper) is paper  # no camera: nothing to correct


def test_closed_form_agrees_with_the_traced_outline_on_an_undistorted_camera():
    raw = CameraMapper(RIG)
    fast, traced = raw.with_silhouette(), SilhouetteCorrectedMapper(raw)
    for (u, v), pose in (((20.0, 15.0), (HOME, 0.1, -0.08)), ((300.0, 200.0), (HOME, -0.12, 0.05)),
                         ((158.0, 104.0), (HOME, 0.0, 0.0))):
        assert fast.to_plate(u, v, pose) == pytest.approx(traced.to_plate(u, v, pose), abs=2e-7)
        assert fast.to_pixel(0.1, -0.12, pose) == pytest.approx(traced.to_pixel(0.1, -0.12, pose), abs=1e-3)
    with pytest.raises(ValueError, match="undistorted"):
        CameraMapper(RIG, RigRenderer(RIG, distortion=(-0.2, 0, 0, 0, 0)).camera, silhouette=True)
