"""``ballplate track`` end to end on run1, the real clip, image folders and bad input."""

import csv
import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from ballplate.cli import main
from ballplate.pipeline.track_summary import TrackRow, summarize
from ballplate.sources.dataset_format import DatasetReader

ROOT = Path(__file__).resolve().parents[2]
RUN1 = ROOT / "datasets" / "run1"
CLIP = ROOT / "datasets" / "real-footage" / "clip_3200-4299.mp4"


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_replay_run1_meets_the_accuracy_targets(tmp_path, capsys):
    out, summ = tmp_path / "r1.csv", tmp_path / "s.json"
    assert main(["track", "--replay", str(RUN1), "--out", str(out), "--summary-json", str(summ),
                 "--mapping", "camera"]) == 0
    text = capsys.readouterr().out
    assert "accuracy vs truth" in text and "dropouts 0" in text
    rows = _csv(out)
    assert list(rows[0]) == ["frame", "t_s", "detected", "u_px", "v_px", "x_mm", "y_mm", "rejected"]
    assert len(rows) == 420 and all(r["detected"] == "1" for r in rows)
    s = json.loads(summ.read_text())
    assert s["rms_px"] < 0.3 and s["truth_detected"] / s["truth_frames"] >= 0.995
    assert s["false_detections"] == 0 and s["rms_mm"] < 1.0  # tilt-aware nominal camera mapping
    assert s["rest_frames"] > 0 and s["jitter_px"] < 0.5
    assert s["full_searches"] == 1


def test_default_mapping_is_the_rigs_camera_and_paper_linear_on_request(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["track", "--replay", str(RUN1), "--frames", "30", "--out", str(out)]) == 0
    assert "mapping nominal camera of the rig" in capsys.readouterr().out
    camera = _csv(out)
    out = tmp_path / "p.csv"
    assert main(["track", "--replay", str(RUN1), "--frames", "30", "--mapping", "paper-linear",
                 "--out", str(out)]) == 0
    assert "paper-linear" in capsys.readouterr().out
    rows = _csv(out)
    assert [r["u_px"] for r in rows] == [r["u_px"] for r in camera]
    assert float(rows[0]["x_mm"]) != pytest.approx(float(camera[0]["x_mm"]), abs=1.0)
    assert len(rows) == 30 and rows[0]["x_mm"] and rows[0]["y_mm"]
    # the sketch: x = (v - 104) / 208 * 480 mm
    # (v_px is written to 3 decimals: 0.0005 px is 0.0012 mm)
    assert float(rows[0]["x_mm"]) == pytest.approx((float(rows[0]["v_px"]) - 104) / 208 * 480, abs=2e-3)


def test_rerun_file_verifies(tmp_path, capsys):
    rrd = tmp_path / "t.rrd"
    assert main(["track", "--replay", str(RUN1), "--frames", "40", "--save", str(rrd)]) == 0
    assert rrd.is_file() and not list(tmp_path.glob(".*partial"))
    done = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    printed = subprocess.run(["rerun", "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    for entity in ("/camera/image", "/mask/image", "/camera/ball", "/camera/blocks", "/plate/ball", "/camera/truth"):
        assert entity in printed


def test_real_clip_green_and_mm_left_empty_for_a_foreign_frame_size(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["track", "--replay", str(CLIP), "--signature", "green", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "x_mm, y_mm left empty" in captured.err and "(100.00%)" in captured.out
    rows = _csv(out)
    assert len(rows) == 394 and rows[5]["x_mm"] == "" and rows[5]["u_px"]


def test_record_then_replay_frames_and_blocks(tmp_path, capsys):
    rec, blocks = tmp_path / "rec", tmp_path / "blocks"
    assert main(["track", "--replay", str(CLIP), "--signature", "green", "--frames", "20",
                 "--record", str(rec)]) == 0
    r = DatasetReader(rec)
    assert r.complete and r.meta["synthetic"] is False and r.meta["frames"] == 20
    assert len(list((rec / "frames").iterdir())) == 20
    assert main(["track", "--replay", str(rec), "--signature", "green", "--record", str(blocks),
                 "--record-frames", "none", "--mapping", "none"]) == 0
    assert main(["track", "--replay", str(blocks), "--out", str(tmp_path / "b.csv")]) == 0
    rows = _csv(tmp_path / "b.csv")
    assert len(rows) == 20 and all(r["detected"] == "1" for r in rows)  # from the stored blocks
    capsys.readouterr()


def test_image_folder_with_a_broken_file_and_bounds(tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(8):
        shutil.copy(RUN1 / "frames" / f"{i:06d}.jpg", folder / f"img{i:02d}.jpg")
    (folder / "img03.jpg").write_bytes((folder / "img03.jpg").read_bytes()[:500])
    assert main(["track", "--replay", str(folder), "--out", str(tmp_path / "a.csv")]) == 0
    captured = capsys.readouterr()
    assert "skipped (unreadable) 1" in captured.out and "img03.jpg" in captured.err
    assert [r["frame"] for r in _csv(tmp_path / "a.csv")] == ["0", "1", "2", "4", "5", "6", "7"]
    assert main(["track", "--replay", str(folder), "--fps", "10", "--duration", "0.25",
                 "--out", str(tmp_path / "b.csv")]) == 0
    assert len(_csv(tmp_path / "b.csv")) == 3  # t = 0, 0.1, 0.2


def test_tracker_flags_change_the_result(tmp_path, capsys):
    summ = tmp_path / "s.json"
    assert main(["track", "--replay", str(RUN1), "--frames", "10", "--max-radius-px", "6",
                 "--summary-json", str(summ)]) == 0
    assert json.loads(summ.read_text())["detected"] == 0
    assert main(["track", "--replay", str(RUN1), "--frames", "10", "--no-window", "--summary-json", str(summ)]) == 0
    s = json.loads(summ.read_text())
    assert s["detected"] == 10 and s["window_searches"] == 0
    capsys.readouterr()


def test_realtime_paces_the_replay(capsys):
    t0 = time.monotonic()
    assert main(["track", "--replay", str(RUN1), "--frames", "16", "--realtime"]) == 0
    assert time.monotonic() - t0 >= 15 / 60  # 16 frames at 60 fps span 0.25 s
    capsys.readouterr()


@pytest.mark.parametrize("argv, message", [
    (["--replay", "no/such/path"], "no such file"),
    (["--replay", "EMPTY"], "no PNG or JPEG"),
    (["--replay", str(RUN1), "--signature", "mauve"], "--signature mauve"),
    (["--replay", str(RUN1), "--min-fill", "2"], "min-fill"),
    (["--camera", "97"], "--camera 97"),
    (["--replay", str(RUN1), "--frames", "-3"], "--frames -3"),
    (["--replay", str(RUN1), "--record", "FULL", "--out", "OUT"], "not empty"),
    (["--replay", str(RUN1), "--calibration", "no/such.toml"], "no/such.toml"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "empty").mkdir()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    subst = {"EMPTY": str(tmp_path / "empty"), "FULL": str(tmp_path / "full"), "OUT": str(tmp_path / "o.csv")}
    assert main(["track"] + [subst.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o.csv").exists() and not list(tmp_path.glob(".o.csv*"))


def test_summary_counts_dropouts_and_false_detections():
    P, N = (10.0, 10.0), None
    pix = [N, P, P, N, N, P, N, P, P, P, N]
    rows = [TrackRow(i, i / 10, p, None, {"visible": p is not None, "u_px": 10.0, "v_px": 10.0})
            for i, p in enumerate(pix)]
    rows.append(TrackRow(11, 1.1, P, None, {"ball": False, "visible": False}))
    s = summarize(rows, 10.0, rest_window_s=0.5)
    assert s.detected == 7 and s.dropouts == 3 and s.longest_dropout == 2  # leading miss is no dropout
    assert s.false_detections == 1 and s.no_ball_frames == 1 and s.rms_px == 0.0


def test_simulated_pixy2_truth_is_understood(tmp_path, capsys):
    rec = tmp_path / "bal"
    assert main(["balance", "--sim", "--duration", "1", "--record", str(rec)]) == 0
    capsys.readouterr()
    summ = tmp_path / "s.json"
    assert main(["track", "--replay", str(rec), "--mapping", "camera", "--summary-json", str(summ)]) == 0
    s = json.loads(summ.read_text())
    assert s["truth_frames"] == s["frames"] == 60 and s["truth_detected"] == 60
    assert 0.1 < s["rms_px"] < 1.5  # the Pixy2 model reports whole pixels plus noise


def _summary(tmp_path, argv, capsys, name="s.json"):
    path = tmp_path / name
    assert main([*argv, "--summary-json", str(path), "--no-progress"]) == 0
    return json.loads(path.read_text()), capsys.readouterr().out


def test_balance_record_then_replay_agrees_with_the_truth_on_the_recorded_rig(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no ./calibration.toml to find
    monkeypatch.delenv("BALLPLATE_CALIBRATION", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    rec = tmp_path / "rec"
    assert main(["balance", "--rig", "paper", "--controller", "lqr-rg", "--duration", "1.5",
                 "--record", str(rec)]) == 0
    capsys.readouterr()
    s, out = _summary(tmp_path, ["track", "--replay", str(rec)], capsys)
    assert "as recorded in the dataset" in out
    # the Pixy2 model's whole-pixel blocks: about a millimetre, not the 24 mm of the linear map
    assert s["rms_mm"] < 2.0, s
    # the recorded rig (paper) is used; naming another camera height on the command line moves the mapping
    other = tmp_path / "other.toml"
    other.write_text('profile = "paper"\n[camera]\nheight_mm = 500.0\n')
    s2, _ = _summary(tmp_path, ["track", "--replay", str(rec), "--rig", str(other)], capsys, "s2.json")
    assert s2["rms_mm"] > s["rms_mm"] + 3.0


def test_replay_uses_the_recorded_calibration_then_the_default_one(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("BALLPLATE_CALIBRATION", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    assert main(["calibration", "nominal", "--out", str(tmp_path / "nominal.toml")]) == 0
    ds = tmp_path / "ds"
    shutil.copytree(RUN1, ds)
    meta = json.loads((ds / "meta.json").read_text())
    meta.update(mapping={"kind": "calibration", "description": "calibration nominal.toml",
                                          "calibration": str(tmp_path / "nominal.toml")})
    (ds / "meta.json").write_text(json.dumps(meta))
    capsys.readouterr()
    _, out = _summary(tmp_path, ["track", "--replay", str(ds), "--frames", "20"], capsys)
    assert f"calibration {tmp_path / 'nominal.toml'} (the dataset's, as recorded)" in out
    # gone: said, and the default calibration file is next
    (tmp_path / "nominal.toml").rename(tmp_path / "calibration.toml")
    assert main(["track", "--replay", str(ds), "--frames", "20", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "is not there any more" in captured.err
    assert f"mapping calibration {tmp_path / 'calibration.toml'}\n" in captured.out


def test_image_folder_rate_from_fps_txt_or_flag_and_said(tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for p in sorted((RUN1 / "frames").glob("*.jpg"))[:6]:
        shutil.copy(p, folder / p.name)
    out = tmp_path / "a.csv"
    assert main(["track", "--replay", str(folder), "--out", str(out), "--no-progress"]) == 0
    assert "30 fps (assumed" in capsys.readouterr().out
    assert float(_csv(out)[1]["t_s"]) == pytest.approx(1 / 30, abs=1e-6)
    (folder / "fps.txt").write_text("60\n")
    assert main(["track", "--replay", str(folder), "--out", str(out), "--no-progress"]) == 0
    assert "60 fps (from" in capsys.readouterr().out
    assert float(_csv(out)[1]["t_s"]) == pytest.approx(1 / 60, abs=1e-6)
    assert main(["track", "--replay", str(folder), "--out", str(out), "--fps", "120", "--no-progress"]) == 0
    assert "120 fps (--fps)" in capsys.readouterr().out
    assert float(_csv(out)[1]["t_s"]) == pytest.approx(1 / 120, abs=1e-6)


def test_a_still_orange_find_on_the_real_clip_is_called_out_and_green_suggested(tmp_path, capsys):
    assert main(["track", "--replay", str(CLIP), "--no-progress"]) == 0  # orange: the default
    err = capsys.readouterr().err
    assert "the 'ball' never moves" in err and "try --signature green" in err
    assert main(["track", "--replay", str(CLIP), "--signature", "green", "--no-progress"]) == 0
    assert "never moves" not in capsys.readouterr().err
