"""The optional USB source: clear errors without the vendor binding, same Observations with it.

The vendor binding (a SWIG module built from libpixyusb2 for a USB camera)
cannot exist on this machine; the tests give the source a small simulation of
its five calls, shaped as the vendor's demos use them (BlockArray elements with
m_signature ... m_age, ccc_get_blocks(max, array) -> count).
"""

import types

import pytest

from ballplate.core.errors import DeviceError
from ballplate.sources.pixy2_usb import Pixy2UsbSource, load_binding
from ballplate.vision.locate import BallLocator


class _Elem:
    def __init__(self, sig=0, x=0, y=0, w=0, h=0, angle=0, index=0, age=0):
        self.m_signature, self.m_x, self.m_y, self.m_width, self.m_height = sig, x, y, w, h
        self.m_angle, self.m_index, self.m_age = angle, index, age


def _binding(frames, init_rc=0):
    state = {"i": 0, "prog": None}

    def ccc_get_blocks(max_blocks, array):
        frame = frames[min(state["i"], len(frames) - 1)]
        state["i"] += 1
        for k, b in enumerate(frame[:max_blocks]):
            array[k] = _Elem(*b)
        return min(len(frame), max_blocks)

    return types.SimpleNamespace(
        init=lambda: init_rc, change_prog=lambda name: state.__setitem__("prog", name) or 0,
        BlockArray=lambda n: [_Elem() for _ in range(n)], ccc_get_blocks=ccc_get_blocks,
        get_frame_width=lambda: 316, get_frame_height=lambda: 208, state=state)


def test_missing_binding_is_one_clear_line():
    with pytest.raises(DeviceError, match="vendor binding 'pixy'") as e:
        Pixy2UsbSource().open()
    assert "\n" not in str(e.value)


def test_a_module_that_is_not_the_binding_is_refused(tmp_path, monkeypatch):
    (tmp_path / "notpixy_colours.py").write_text("def init():\n    return 0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(DeviceError, match="lacks change_prog"):
        load_binding("notpixy_colours")


def test_observations_through_the_binding():
    b = _binding([[(1, 100, 50, 10, 10, 0, 3, 7), (1, 20, 30, 30, 30, 0, 4, 2)], []])
    with Pixy2UsbSource(binding=b, max_blocks=8) as src:
        assert b.state["prog"] == "color_connected_components" and src.resolution == (316, 208)
        first, second = (BallLocator().locate(src.read()) for _ in range(2))
    assert first.pixel == (20.0, 30.0) and len(first.blocks) == 2 and first.blocks[0].index == 3
    assert second.pixel is None and second.frame_index == 1


def test_camera_not_found_on_usb():
    with pytest.raises(DeviceError, match="no Pixy2 on USB"):
        Pixy2UsbSource(binding=_binding([[]], init_rc=-1)).open()
