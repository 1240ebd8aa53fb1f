"""The one atomic-write helper: complete or absent, the umask's mode, no temporary left behind."""

import json
import os
import stat

import pytest

from ballplate.core.errors import BallplateError
from ballplate.core.files import atomic_file, atomic_path, write_json_atomic, write_text_atomic


@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_mode_follows_the_umask(tmp_path, umask, mask, mode):
    umask(mask)
    for name, write in (("a.json", lambda p: write_json_atomic(p, {"x": 1})),
                        ("b.txt", lambda p: write_text_atomic(p, "hi\n"))):
        write(tmp_path / name)
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode, name
    with atomic_path(tmp_path / "c.png", suffix=".png") as tmp:
        assert tmp.endswith(".png")
        with open(tmp, "wb") as fh:
            fh.write(b"png")
    assert stat.S_IMODE((tmp_path / "c.png").stat().st_mode) == mode


def test_a_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_file(target) as fh:
            fh.write("half a new fi")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old\n"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            open(tmp, "w").write("x")
            raise KeyboardInterrupt
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_json_is_strict_and_numpy_friendly(tmp_path):
    import numpy as np

    write_json_atomic(tmp_path / "m.json", {"a": np.float64(1.5), "b": np.arange(3), "c": float("nan"),
                                            "d": (1, float("inf"))})
    assert json.loads((tmp_path / "m.json").read_text()) == {"a": 1.5, "b": [0, 1, 2], "c": None, "d": [1, None]}


def test_an_unwritable_place_is_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path / "..")  # a missing folder outside the current directory is not created
    (tmp_path / "file").write_text("x")
    with pytest.raises(BallplateError, match="cannot (write|create)"):
        write_text_atomic(tmp_path / "file" / "x.txt", "x")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    with pytest.raises(BallplateError, match="does not exist"):
        write_text_atomic(tmp_path / "missing" / "x.txt", "x")
    assert not (tmp_path / "missing").exists()


def test_a_missing_folder_inside_the_current_directory_is_created(tmp_path, monkeypatch):
    from ballplate.core.files import check_writable

    monkeypatch.chdir(tmp_path)
    check_writable("out/sub/m.json", "--metrics")  # allowed: it will be created
    assert not (tmp_path / "out").exists()  # ... when written, not before
    write_text_atomic("out/sub/m.json", "x")
    assert (tmp_path / "out" / "sub" / "m.json").read_text() == "x"
    with pytest.raises(BallplateError, match="does not exist"):
        check_writable(tmp_path.parent / "nowhere_ballplate" / "m.json", "--metrics")


def test_outputs_apart_sees_through_spellings_and_symlinks(tmp_path, monkeypatch):
    """An output named another way (relative, via a symlink) is still the input it would overwrite."""
    from ballplate.core.files import check_outputs_apart

    monkeypatch.chdir(tmp_path)
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "meta.json").write_text("{}")
    (tmp_path / "link").symlink_to(ds)
    for out in ("ds/meta.json", "./ds/../ds/meta.json", "link/meta.json", str(ds / "meta.json")):
        with pytest.raises(BallplateError, match="--out"):
            check_outputs_apart({"--replay": str(ds)}, {"--out": out})
    with pytest.raises(BallplateError, match="holds the input"):
        check_outputs_apart({"--replay": "ds/meta.json"}, {"--record": "ds"})
    with pytest.raises(BallplateError, match="two outputs on one path"):
        check_outputs_apart({}, {"--out": "a.csv", "--summary-json": "./a.csv"})
    # apart: nothing raised; profile names and missing inputs are not paths to protect
    check_outputs_apart({"--replay": str(ds), "--rig": "default"}, {"--out": "out/a.csv", "--save": "out/a.rrd",
                                                                   "--metrics": None})
