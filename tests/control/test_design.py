"""The design report: the paper's equations recomputed with python-control."""

import math

import numpy as np
import pytest

from ballplate.cli import main
from ballplate.control import design


def test_zoh_of_eq32_is_eq35_up_to_the_rounding_of_5g_over_7():
    zoh = design.plant_zoh(0.2)
    printed = design.plant_eq35(0.2)
    num = np.ravel(zoh.num[0][0])
    assert np.allclose(np.ravel(zoh.den[0][0]), [1, -2, 1])
    assert num[0] == pytest.approx(num[1])
    assert num[0] / 0.04 == pytest.approx(5 * 9.81 / 7 / 2, rel=1e-9)
    assert np.ravel(printed.num[0][0])[0] / 0.04 == pytest.approx(3.5)


def test_pid_eq36_matches_its_three_terms_at_a_point():
    kp, ki, kd, T = 0.3, 0.02, 0.1, 0.05
    c = design.pid_eq36(kp, ki, kd, T)
    z = 0.7 + 0.2j
    expected = kp + ki * T / (z - 1) + kd * (z - 1) / T
    assert complex(c(z)) == pytest.approx(expected)


def test_eq37_is_eq35_plus_eq36_and_its_gains_rebuild_it():
    s = design.eq37_structure()
    assert s["max_dev_from_(z-1)^3"] < 1e-3 and abs(s["num_at_z=-1"]) < 1e-4
    assert s["dc_gain"] == pytest.approx(1.4, abs=1e-3)  # the rounding defect of the printed form
    kp, ki, kd = design.implied_gains(0.2)
    rebuilt = design.closed_loop(design.pid_eq36(kp, ki, kd, 0.2), design.plant_eq35(0.2))
    num = np.ravel(rebuilt.num[0][0])
    num = num / np.ravel(rebuilt.den[0][0])[0]
    printed = np.array(design.EQ37_NUM) / design.EQ37_DEN[0]
    # same closed loop up to the printed 4 significant digits (and a common factor)
    assert np.allclose(np.trim_zeros(num, "f")[-4:], printed, atol=5e-4)


def test_rebuilt_eq37_gives_the_slow_tune_and_printed_eq37_does_not():
    rebuilt = design.step_metrics(design.eq37_repaired())
    slow = design.PAPER_TUNES["slow"]
    for key in ("rise_s", "settling_s", "peak_time_s"):
        assert rebuilt[key] == pytest.approx(slow[key], abs=0.1)
    assert rebuilt["overshoot_pct"] == pytest.approx(slow["overshoot_pct"], abs=0.05)
    assert rebuilt["settling_min"] == pytest.approx(slow["settling_min"], abs=5e-4)
    printed = design.step_metrics(design.eq37_printed(), horizon_s=600)
    assert printed["final"] == pytest.approx(1.4, abs=1e-3)
    assert printed["settling_s"] > 50


def test_step_metrics_flags_an_unstable_loop():
    loop = design.closed_loop(design.pid_eq36(50.0, 0.0, 0.0, 0.2), design.plant_eq35(0.2))
    m = design.step_metrics(loop)
    assert not m["stable"] and math.isnan(m["settling_s"])


def test_cli_design_writes_report_and_pngs(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["design", "--report", str(out), "--sample-time", "0.02"]) == 0
    text = capsys.readouterr().out
    assert "eq 37 rebuilt vs slow tune" in text and "does not" in text and "reproduces" in text
    md = (out / "report.md").read_text()
    assert "| check | paper |" in md and "T = 0.02 s" in md
    for png in ("step_response.png", "root_locus.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert not [p for p in out.iterdir() if p.name.startswith("tmp")]


@pytest.mark.parametrize("argv", [["design", "--gains", "1,x,2"], ["design", "--gains", "1,2"],
                                  ["design", "--sample-time", "0"], ["design", "--gains", "1,-1,1"]])
def test_cli_bad_input_is_one_line_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ballplate design: error:") and "\n" not in err


def test_report_file_in_place_of_directory_is_an_error(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["design", "--report", str(f)]) == 2
