"""Bad input at the command line: one clear line on stderr, exit code 2, nothing lost.

The house rule (DESIGN.md, "Errors"): every mistake a user can make at the command
line -- a missing file, an empty folder, a text file where an image, video, TOML or
dataset is expected, a truncated or corrupt file, a malformed spec, an out-of-range
number, an unknown name, a port that is not there or is not a serial device, an
output path that cannot be written -- ends with ONE line on stderr and exit code 2,
never a Python traceback, and never leaves a half-written file behind or clobbers a
good one.

Each row of ``CASES`` is (id, argv, expected exit code, a substring of the error).
``{F}`` in argv is a shared folder of bad (and a few good) input files built once,
and ``{D}`` is the case's own folder (also its working directory and ``$HOME``, so a
default output such as ``./signature.json`` or ``~/.config/ballplate/calibration.toml``
lands there), which holds sentinel files that must survive untouched. Every case checks
the exit code, that there is no traceback, that stderr holds exactly one message line
(a tqdm progress bar aside) of the form ``ballplate COMMAND: error: ...`` naming what is
wrong, that it does not name an internal temporary file instead of the user's path, and
that ``{D}`` is byte-for-byte the same afterwards (nothing created, changed or removed).

Inputs on which the CLI currently breaks the rule (a traceback, exit 0 or 1, a
multi-line error, a clobbered file) are deliberately not in this table: they are
reported to the owners of the code at fault, and belong here once fixed.

The commands run as children of a fork server (``fork_server.py`` beside this file): one process
imports the CLI once and forks a child per case that runs ``python -m ballplate``'s ``__main__`` in the
case's folder and environment, its exit status the case's exit code; a few cases (``process=True``:
the ``-m`` entry point before any command, a library imported on the way in, a module that is not
installed, a relative path, a default path under ``$XDG_CONFIG_HOME``) run as a real ``python -m
ballplate`` process, and the fork server's answer on those same cases must be the real process's, byte
for byte. The cases are started together from a thread pool by
one session fixture, and each parametrized test then checks its own result.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from fork_server import ForkServer

REPO = Path(__file__).resolve().parents[2]
DATASETS = REPO / "datasets"
TIMEOUT_S = 120  # a hang, not a slow machine: cases that fit or simulate take 30 s at load 12 on 2 cores

# stderr lines that are a progress bar (tqdm), not a message
_PROGRESS = re.compile(r"(\d+(\.\d+)?(it|frame|view|step)s?/s|\?(it|frame|view)/s|\d+%\|)")
_ERROR_LINE = re.compile(r"^ballplate( [\w-]+)*: error: \S")
# a name from tempfile.mkstemp next to the target (".out.json.k3j9x_2q", ".adir.26xklppw.tmp", ".board-ib87s47x.png")
_TEMP_NAME = re.compile(r"/\.[^/\s:'\"]*[._-][a-z0-9_]{8}(\.[a-z]+)?(?=[\s:'\"]|$)")


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple
    code: int
    needle: str
    timeout: float = TIMEOUT_S
    process: bool = False  # a real `python -m ballplate` process, not a fork server's child


def C(id, argv, needle, code=2, timeout=TIMEOUT_S, process=False):  # noqa: N802 - a table row
    return Case(id, tuple(argv), code, needle, timeout, process)


# ----------------------------------------------------------------------------- the table

CASES = [
    # --- global / argparse
    C("global-unknown-command", ["frobnicate"], "invalid choice", process=True),

    # --- rig config (every command takes --rig; config show is the cheapest to exercise)
    C("config-rig-missing", ["config", "show", "--rig", "{F}/missing.toml"], "missing.toml"),
    C("config-rig-malformed-toml", ["config", "show", "--rig", "{F}/bad.toml"], "bad.toml"),
    C("config-rig-binary", ["config", "show", "--rig", "{F}/binary.toml"], "binary.toml"),
    C("config-rig-text-file", ["config", "show", "--rig", "{F}/notes.txt"], "notes.txt"),
    C("config-rig-directory", ["config", "show", "--rig", "{F}/empty"], "empty"),
    C("config-rig-nan", ["config", "show", "--rig", "{F}/nan.toml"], "rod_mm"),
    C("config-rig-wrong-type", ["config", "show", "--rig", "{F}/wrongtype.toml"], "rod_mm"),
    C("config-rig-unknown-key", ["config", "show", "--rig", "{F}/unknownkey.toml"], "rod_mmm"),
    C("config-rig-relative-to-cwd", ["config", "show", "--rig", "good.txt"], "not valid TOML",
      process=True),  # the case's folder is the working directory
    C("config-rig-impossible-geometry", ["config", "show", "--rig", "{F}/impossible.toml"], "unreachable"),
    C("ik-rig-malformed", ["ik", "--rig", "{F}/bad.toml"], "bad.toml"),
    C("track-rig-malformed", ["track", "--rig", "{F}/bad.toml", "--replay", "{F}/ds_good"], "bad.toml"),
    C("simrig-rig-malformed", ["sim-rig", "--rig", "{F}/bad.toml", "--duration", "0.2"], "bad.toml"),
    C("calibrate-rig-malformed", ["calibrate", "--rig", "{F}/bad.toml", "--board", "chessboard:9x6:30",
                                  "--images", "{F}/views6", "--out", "{D}/cal.toml"], "bad.toml"),

    # --- ik
    C("ik-roll-unreachable", ["ik", "--roll-deg", "80"], "outside the workspace"),
    C("ik-height-negative", ["ik", "--height-mm", "-1000"], "outside the workspace"),
    C("ik-roll-nan", ["ik", "--roll-deg", "nan"], "roll"),

    # --- design
    C("design-sample-time-zero", ["design", "--sample-time", "0"], "--sample-time"),
    C("design-sample-time-nan", ["design", "--sample-time", "nan"], "--sample-time"),
    C("design-gains-two", ["design", "--gains", "1,2"], "--gains"),
    C("design-gains-negative-eq", ["design", "--gains=-1,0,0"], "--gains"),
    C("design-gains-nan", ["design", "--gains", "nan,0,0"], "--gains"),
    C("design-report-is-file", ["design", "--report", "{D}/good.txt"], "--report"),
    C("design-tune-tilt-above-rig", ["design", "--tune", "--spec-tilt-deg", "12", "--out", "{D}/t.md"],
      "--spec-tilt-deg"),
    C("design-tune-tilt-nan", ["design", "--tune", "--spec-tilt-deg", "nan"], "--spec-tilt-deg"),
    C("design-tune-tilt-tiny", ["design", "--tune", "--spec-tilt-deg", "1e-300"], "--spec-tilt-deg"),

    # --- board
    C("board-spec-garbage", ["board", "nonsense", "--out", "{D}/b.png"], "nonsense"),
    C("board-spec-zero-cols", ["board", "chessboard:0x6:30", "--out", "{D}/b.png"], "chessboard:0x6:30"),
    C("board-spec-negative-square", ["board", "chessboard:9x6:-30", "--out", "{D}/b.png"], "chessboard:9x6:-30"),
    C("board-charuco-marker-too-big", ["board", "charuco:5x7:30:40:DICT_4X4_50", "--out", "{D}/b.png"], "charuco"),
    C("board-charuco-unknown-dict", ["board", "charuco:5x7:30:20:DICT_NOPE", "--out", "{D}/b.png"], "DICT_NOPE"),
    C("board-dpi-zero", ["board", "chessboard:9x6:30", "--out", "{D}/b.png", "--dpi", "0"], "--dpi"),
    C("board-dpi-huge", ["board", "chessboard:9x6:30", "--out", "{D}/b.png", "--dpi", "1e9"], "--dpi"),
    C("board-out-missing-dir-outside-cwd", ["board", "chessboard:9x6:30", "--out", "{F}/nodir/b.png"], "nodir"),
    C("board-out-is-dir", ["board", "chessboard:9x6:30", "--out", "{D}/adir"], "adir"),
    C("board-out-under-file", ["board", "chessboard:9x6:30", "--out", "{D}/good.txt/b.png"], "good.txt"),
    C("board-bad-spec-keeps-existing", ["board", "chessboard:9x6:0", "--out", "{D}/good.png"], "chessboard:9x6:0"),

    # --- teach
    C("teach-frame-missing", ["teach", "{F}/missing.png", "--roi", "1,1,5,5", "--out", "{D}/s.json"], "missing.png"),
    C("teach-frame-fake-png", ["teach", "{F}/fake.png", "--roi", "1,1,5,5", "--out", "{D}/s.json"], "fake.png",
      process=True),  # cv2 imported after the CLI quiets it; the fork server imported it before
    C("teach-frame-truncated-png", ["teach", "{F}/trunc.png", "--roi", "1,1,5,5", "--out", "{D}/s.json"], "trunc.png"),
    C("teach-frame-directory", ["teach", "{F}/empty", "--roi", "1,1,5,5", "--out", "{D}/s.json"], "empty"),
    C("teach-roi-three", ["teach", "{F}/ball.png", "--roi", "1,2,3", "--out", "{D}/s.json"], "--roi"),
    C("teach-roi-negative-eq", ["teach", "{F}/ball.png", "--roi=-5,-5,10,10", "--out", "{D}/s.json"], "roi"),
    C("teach-roi-outside", ["teach", "{F}/ball.png", "--roi", "10000,10000,5,5", "--out", "{D}/s.json"], "roi"),
    C("teach-bad-roi-keeps-existing", ["teach", "{F}/ball.png", "--roi", "0,0,0,0", "--out", "{D}/good.json"], "roi"),
    C("teach-bad-frame-keeps-default", ["teach", "{F}/notes.txt", "--roi", "1,1,5,5"], "notes.txt"),

    # --- track: sources
    C("track-replay-missing", ["track", "--replay", "{F}/missing", "--no-progress"], "missing"),
    C("track-replay-empty-dir", ["track", "--replay", "{F}/empty", "--no-progress"], "empty"),
    C("track-replay-text-file", ["track", "--replay", "{F}/notes.txt", "--no-progress"], "notes.txt"),
    C("track-replay-single-image", ["track", "--replay", "{F}/ball.png", "--no-progress"], "ball.png"),
    C("track-replay-dataset-bad-meta", ["track", "--replay", "{F}/ds_badmeta", "--no-progress"], "ds_badmeta"),
    C("track-replay-dataset-empty-jsonl", ["track", "--replay", "{F}/ds_emptyjsonl", "--no-progress"],
      "no frames"),
    C("track-replay-dataset-no-frames-jsonl", ["track", "--replay", "{F}/ds_nojsonl", "--no-progress"],
      "ds_nojsonl"),
    C("track-replay-dataset-future-version", ["track", "--replay", "{F}/ds_version99", "--no-progress"],
      "ds_version99"),
    C("track-pixy2-nonexistent", ["track", "--pixy2", "/dev/nonexistent", "--no-progress"], "/dev/nonexistent"),
    C("track-pixy2-dev-null", ["track", "--pixy2", "/dev/null", "--no-progress"], "/dev/null"),
    C("track-pixy2-regular-file", ["track", "--pixy2", "{F}/notes.txt", "--no-progress"], "notes.txt"),
    C("track-pixy2-usb-binding-missing", ["track", "--pixy2", "usb", "--no-progress"], "vendor binding 'pixy'",
      process=True),
    # --- track: numbers
    C("track-duration-negative", ["track", "--replay", "{F}/ds_good", "--duration", "-1"], "--duration"),
    C("track-height-paper-linear", ["track", "--replay", "{F}/ds_good", "--height", "--mapping", "paper-linear",
                                    "--out", "{D}/z.csv", "--no-progress"], "no camera"),
    C("track-height-no-mapping", ["track", "--replay", "{F}/ds_good", "--height", "--mapping", "none",
                                  "--out", "{D}/z.csv", "--no-progress"], "height"),
    C("track-fps-nan", ["track", "--replay", "{F}/views6", "--fps", "nan", "--no-progress"], "--fps"),
    C("track-min-radius-negative", ["track", "--replay", "{F}/ds_good", "--min-radius-px", "-1", "--no-progress"],
      "radius"),
    # --- track: signatures
    C("track-signature-unknown-name", ["track", "--replay", "{F}/ds_good", "--signature", "mauve"], "mauve"),
    C("track-signature-out-of-range", ["track", "--replay", "{F}/ds_good", "--signature", "10,0,0:300,255,255"],
      "signature"),
    C("track-signature-missing-file", ["track", "--replay", "{F}/ds_good", "--signature", "{F}/missing.json"],
      "missing.json"),
    C("track-signature-corrupt-json", ["track", "--replay", "{F}/ds_good", "--signature", "{F}/bad.json"],
      "bad.json"),
    # --- track: calibration
    C("track-calibration-missing", ["track", "--replay", "{F}/ds_good", "--calibration", "{F}/missing.toml"],
      "missing.toml"),
    C("track-calibration-malformed", ["track", "--replay", "{F}/ds_good", "--calibration", "{F}/bad.toml"],
      "bad.toml"),
    C("track-calibration-wrong-size", ["track", "--replay", "{F}/ds_good", "--calibration", "{F}/cal640.toml"],
      "640"),
    # --- track: outputs
    C("track-bad-source-keeps-out", ["track", "--replay", "{F}/notes.txt", "--out", "{D}/good.csv"], "notes.txt"),
    C("track-record-onto-file", ["track", "--replay", "{F}/ds_good", "--no-progress", "--frames", "5",
                                 "--record", "{D}/good.txt"], "good.txt"),
    C("track-record-onto-nonempty-dir", ["track", "--replay", "{F}/ds_good", "--no-progress", "--frames", "5",
                                         "--record", "{D}/fulldir"], "fulldir"),

    # --- batch
    C("batch-missing-dataset", ["batch", "{F}/missing"], "missing"),
    C("batch-text-file", ["batch", "{F}/notes.txt"], "notes.txt"),
    C("batch-not-a-dataset-dir", ["batch", "{F}/empty"], "not a dataset"),
    C("batch-bad-meta", ["batch", "{F}/ds_badmeta"], "ds_badmeta"),
    C("batch-corrupt-expected", ["batch", "{F}/ds_badexpected"], "expected"),
    C("batch-unknown-controller", ["batch", "--controller", "nosuch", "{F}/ds_good"], "nosuch"),
    C("batch-out-two-datasets", ["batch", "--out", "{D}/o.jsonl", "{F}/ds_good", "{F}/ds_good"], "--out"),
    C("batch-bad-dataset-keeps-out", ["batch", "--out", "{D}/good.jsonl", "{F}/ds_badmeta"], "ds_badmeta"),

    # --- outputs never eat inputs, nor each other
    C("batch-out-inside-dataset", ["batch", "{F}/ds_good", "--out", "{F}/ds_good/expected.jsonl"], "inside the input"),
    C("track-out-inside-replay", ["track", "--replay", "{F}/ds_good", "--out", "{F}/ds_good/t.csv"],
      "inside the input"),
    C("track-two-outputs-one-path", ["track", "--replay", "{F}/ds_good", "--out", "{D}/x.csv",
                                     "--summary-json", "{D}/x.csv"], "two outputs on one path"),
    C("track-record-over-replay", ["track", "--replay", "{F}/ds_good", "--record", "{F}/ds_good"], "--record"),
    C("teach-out-is-frame", ["teach", "{D}/good.png", "--roi", "1,1,5,5", "--out", "{D}/good.png"], "is the input"),
    C("balance-save-and-metrics-one-path", ["balance", "--sim", "--duration", "0.1", "--save", "{D}/a.rrd",
                                            "--metrics", "{D}/a.rrd"], "two outputs on one path"),
    C("calibrate-out-inside-images", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                      "--out", "{F}/views6/cal.toml"], "inside the input"),
    C("design-report-uncreatable", ["design", "--report", "/nonexistent-ballplate/rep"], "does not exist"),

    # --- no wrong input accepted silently
    C("balance-controller-empty", ["balance", "--sim", "--controller", ""], "--controller: must not be empty"),
    C("balance-metrics-empty-eq", ["balance", "--sim", "--metrics="], "--metrics: must not be empty"),
    C("teach-signature-name-empty", ["teach", "{F}/ball.png", "--roi", "{BALL_ROI}", "--name", ""], "--name"),
    C("balance-push-after-end", ["balance", "--sim", "--duration", "2", "--push", "5:0.3,0"], "after the run's end"),
    C("balance-step-after-end", ["balance", "--sim", "--duration", "1", "--trajectory", "step:50,0:3"],
      "after the run's end"),
    C("track-camera-negative", ["track", "--camera", "-1"], "must be 0 or more"),
    C("track-no-images-without-save", ["track", "--replay", "{F}/ds_good", "--no-images"], "--no-images"),
    C("balance-calibration-and-uncalibrated", ["balance", "--live", "--port", "/dev/null", "--calibration",
                                               "{D}/precious_cal.toml", "--uncalibrated"], "--uncalibrated"),

    C("calibrate-marks-binary", ["calibrate", "--points", "--marks", "{F}/binary.toml", "--blocks", "{F}/binary.toml",
                                 "--out", "{D}/c.toml"], "not a text CSV"),
    C("calibrate-blocks-binary", ["calibrate", "--points", "--blocks", "{F}/binary.toml", "--out", "{D}/c.toml"],
      "not a text CSV"),
    # --- a FIFO where a file is expected: refused, not waited on
    C("config-rig-fifo", ["config", "show", "--rig", "{F}/fifo.toml"], "not a regular file"),
    C("teach-frame-fifo", ["teach", "{F}/fifo.png", "--roi", "1,1,5,5", "--out", "{D}/s.json"], "not a regular file"),
    C("balance-trajectory-fifo", ["balance", "--sim", "--trajectory", "csv:{F}/fifo.csv"], "not a regular file"),
    C("calibrate-marks-fifo", ["calibrate", "--points", "--marks", "{F}/fifo.csv", "--blocks", "{F}/fifo.toml",
                               "--out", "{D}/c.toml"], "not a regular file"),

    # --- calibration show
    C("calibration-show-missing", ["calibration", "show", "{F}/missing.toml"], "missing.toml"),
    C("calibration-show-malformed", ["calibration", "show", "{F}/bad.toml"], "bad.toml"),
    C("calibration-show-text", ["calibration", "show", "{F}/notes.txt"], "notes.txt"),
    C("calibration-show-directory", ["calibration", "show", "{F}/empty"], "empty"),
    C("calibration-show-rig-file", ["calibration", "show", "{F}/rig_ok.toml"], "rig_ok.toml"),
    C("calibration-show-nan-matrix", ["calibration", "show", "{F}/cal_nan.toml"], "cal_nan.toml"),
    C("calibration-show-no-default", ["calibration", "show"], "calibration.toml",
      process=True),  # the default is under the case's $XDG_CONFIG_HOME

    # --- calibrate (board mode)
    C("calibrate-board-garbage", ["calibrate", "--board", "nonsense", "--images", "{F}/views6",
                                  "--out", "{D}/cal.toml"], "nonsense"),
    C("calibrate-no-views-at-all", ["calibrate", "--board", "chessboard:9x6:30", "--out", "{D}/cal.toml"], "nothing to calibrate"),
    C("calibrate-images-missing", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/missing",
                                   "--out", "{D}/cal.toml"], "missing"),
    C("calibrate-images-text-file", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/notes.txt",
                                     "--out", "{D}/cal.toml"], "notes.txt"),
    C("calibrate-images-folder-of-text", ["calibrate", "--board", "chessboard:9x6:30", "--images",
                                          "{F}/imgs_text", "--out", "{D}/cal.toml"], "imgs_text"),
    C("calibrate-images-folder-of-corrupt", ["calibrate", "--board", "chessboard:9x6:30", "--images",
                                             "{F}/imgs_corrupt", "--out", "{D}/cal.toml"], "imgs_corrupt"),
    C("calibrate-images-too-few", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views2",
                                   "--out", "{D}/cal.toml"], "too few"),
    C("calibrate-plate-images-without-intrinsics", ["calibrate", "--board", "chessboard:9x6:30", "--plate-images",
                                                    "{F}/trunc.png", "--out", "{D}/cal.toml"], "intrinsics"),
    C("calibrate-worse-keeps-existing", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                         "--out", "{D}/precious_cal.toml"], "kept the old file"),
    C("calibrate-offset-text", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                "--board-offset-mm", "left", "--out", "{D}/cal.toml"], "--board-offset-mm"),
    C("calibrate-thickness-negative", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                       "--board-thickness-mm", "-3", "--out", "{D}/cal.toml"],
      "--board-thickness-mm"),
    C("calibrate-save-not-rrd", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                 "--save", "{D}/x.txt", "--out", "{D}/cal.toml"], "--save"),
    C("calibrate-out-is-dir", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                               "--out", "{D}/adir"], "adir"),
    C("calibrate-report-is-file", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                   "--report", "{D}/good.txt", "--out", "{D}/cal.toml"], "--report"),
    C("calibrate-out-existing-corrupt", ["calibrate", "--board", "chessboard:9x6:30", "--images", "{F}/views6",
                                         "--out", "{D}/good.toml"], "good.toml"),
    C("calibrate-bad-images-keeps-existing", ["calibrate", "--board", "chessboard:9x6:30", "--images",
                                              "{F}/imgs_corrupt", "--out", "{D}/good.toml", "--force"],
      "imgs_corrupt"),
    # --- calibrate (point mode)
    C("calibrate-points-no-source", ["calibrate", "--points", "--out", "{D}/cal.toml"], "--blocks"),
    C("calibrate-points-blocks-missing", ["calibrate", "--points", "--blocks", "{F}/missing.csv",
                                          "--out", "{D}/cal.toml"], "missing.csv"),
    C("calibrate-points-blocks-text", ["calibrate", "--points", "--blocks", "{F}/notes.txt",
                                       "--out", "{D}/cal.toml"], "notes.txt"),
    C("calibrate-points-blocks-bad-csv", ["calibrate", "--points", "--blocks", "{F}/blocks_bad.csv",
                                          "--out", "{D}/cal.toml"], "blocks_bad.csv"),
    C("calibrate-points-marks-bad", ["calibrate", "--points", "--marks", "{F}/marks_bad.csv",
                                     "--blocks", "{F}/blocks_bad.csv", "--out", "{D}/cal.toml"], "marks_bad.csv"),
    C("calibrate-points-port-nonexistent", ["calibrate", "--points", "--port", "/dev/nonexistent",
                                            "--out", "{D}/cal.toml"], "/dev/nonexistent"),
    C("calibrate-points-port-dev-null", ["calibrate", "--points", "--port", "/dev/null",
                                         "--out", "{D}/cal.toml"], "/dev/null"),
    C("calibrate-points-samples-zero", ["calibrate", "--points", "--port", "/dev/nonexistent", "--samples", "0",
                                        "--out", "{D}/cal.toml"], "--samples"),
    C("calibrate-points-default-out-untouched", ["calibrate", "--points", "--blocks", "{F}/notes.txt"],
      "notes.txt"),

    # --- balance: numbers and specs
    C("balance-duration-negative", ["balance", "--duration", "-1"], "--duration"),
    C("balance-duration-nan", ["balance", "--duration", "nan"], "--duration"),
    C("balance-controller-unknown", ["balance", "--controller", "nosuch", "--duration", "0.2"], "nosuch"),
    C("balance-param-no-equals", ["balance", "--param", "kp", "--duration", "0.2"], "--param"),
    C("balance-param-unknown-key", ["balance", "--param", "nosuchgain=1", "--duration", "0.2"], "nosuchgain"),
    C("balance-param-nan", ["balance", "--param", "kp=nan", "--duration", "0.2"], "kp"),
    C("balance-param-lqr-unknown", ["balance", "--controller", "lqr", "--param", "kp=1", "--duration", "0.2"],
      "kp"),
    C("balance-trajectory-unknown-kind", ["balance", "--trajectory", "zigzag:1:2", "--duration", "0.2"], "zigzag"),
    C("balance-trajectory-missing-field", ["balance", "--trajectory", "circle:80", "--duration", "0.2"], "circle"),
    C("balance-trajectory-negative-period", ["balance", "--trajectory", "circle:80:-4", "--duration", "0.2"],
      "circle"),
    C("balance-trajectory-nan-radius", ["balance", "--trajectory", "circle:nan:4", "--duration", "0.2"], "circle"),
    C("balance-trajectory-off-plate", ["balance", "--trajectory", "circle:5000:4", "--duration", "0.2"], "circle"),
    C("balance-trajectory-csv-missing", ["balance", "--trajectory", "csv:{F}/missing.csv", "--duration", "0.2"],
      "missing.csv"),
    C("balance-trajectory-csv-text", ["balance", "--trajectory", "csv:{F}/notes.txt", "--duration", "0.2"],
      "notes.txt"),
    C("balance-trajectory-csv-bad-rows", ["balance", "--trajectory", "csv:{F}/traj_bad.csv", "--duration", "0.2"],
      "traj_bad.csv"),
    C("balance-trajectory-csv-nonmonotonic", ["balance", "--trajectory", "csv:{F}/traj_back.csv",
                                              "--duration", "0.2"], "traj_back.csv"),
    C("balance-start-text", ["balance", "--start-mm", "abc", "--duration", "0.2"], "--start-mm"),
    C("balance-start-nan", ["balance", "--start-mm", "nan,0", "--duration", "0.2"], "start"),
    C("balance-start-off-plate", ["balance", "--start-mm", "9999,0", "--duration", "0.2"], "--start-mm"),
    C("balance-push-nan", ["balance", "--push", "0.1:nan,0", "--duration", "0.2"], "push"),
    C("balance-sim-and-live", ["balance", "--sim", "--live"], "not allowed"),
    # --- balance: files
    C("balance-sim-calibration-refused", ["balance", "--calibration", "{F}/missing.toml", "--duration", "0.2"],
      "--calibration"),
    C("balance-live-calibration-missing", ["balance", "--live", "--port", "/dev/nonexistent",
                                           "--calibration", "{F}/missing.toml", "--duration", "0.2"], "missing.toml"),
    C("balance-live-calibration-wrong-size", ["balance", "--live", "--port", "/dev/nonexistent",
                                              "--calibration", "{F}/cal640.toml", "--duration", "0.2"], "640"),
    C("balance-bad-spec-keeps-metrics", ["balance", "--duration", "0.2", "--trajectory", "nope",
                                         "--metrics", "{D}/good.json"], "nope"),
    C("balance-record-onto-file", ["balance", "--duration", "0.2", "--record", "{D}/good.txt"], "good.txt"),
    C("balance-record-under-file", ["balance", "--duration", "0.2", "--record", "{D}/good.txt/rec"], "good.txt"),
    # --- balance --live: ports
    C("balance-live-no-port", ["balance", "--live", "--uncalibrated", "--duration", "0.2"], "port"),
    C("balance-live-port-nonexistent", ["balance", "--live", "--uncalibrated", "--port", "/dev/nonexistent",
                                        "--duration", "0.2"], "/dev/nonexistent"),
    C("balance-live-port-dev-null", ["balance", "--live", "--uncalibrated", "--port", "/dev/null",
                                     "--duration", "0.2"], "/dev/null"),
    C("balance-live-port-regular-file", ["balance", "--live", "--uncalibrated", "--port", "{F}/notes.txt",
                                         "--duration", "0.2"], "notes.txt"),
    C("balance-live-uncalibrated-needed", ["balance", "--live", "--port", "/dev/nonexistent",
                                           "--duration", "0.2"], "--uncalibrated"),

    # --- the first day's list (issue 11): Rerun outputs, missing folders, --force, mode flags
    # (--connect to the default 127.0.0.1:9876 is not a row: another user's viewer may be listening there)
    C("balance-connect-closed-port", ["balance", "--connect", "--url", "rerun+http://127.0.0.1:9/proxy",
                                      "--duration", "0.5"], "127.0.0.1:9"),
    C("balance-spawn-no-display", ["balance", "--spawn", "--duration", "0.5"], "--spawn"),
    C("balance-save-and-stdout", ["balance", "--save", "{D}/x.rrd", "--stdout", "--duration", "0.5"], "--stdout"),
    C("balance-seed-negative-randomize", ["balance", "--seed", "-1", "--randomize", "--duration", "0.2"], "--seed"),
    C("balance-metrics-missing-dir-outside-cwd", ["balance", "--duration", "0.2", "--metrics",
                                                  "{F}/nodir/m.json"], "does not exist"),
    C("balance-port-without-live", ["balance", "--port", "/dev/ttyACM0", "--duration", "0.2"], "--port"),
    C("balance-uncalibrated-without-live", ["balance", "--uncalibrated", "--duration", "0.2"], "--uncalibrated"),
    C("balance-pixy2-without-live", ["balance", "--pixy2", "/dev/ttyUSB0", "--duration", "0.2"], "--pixy2"),
    C("track-save-missing-dir-outside-cwd", ["track", "--replay", "{F}/ds_good", "--no-progress",
                                             "--save", "{F}/nodir/x.rrd"], "does not exist"),
    C("track-out-is-dir", ["track", "--replay", "{F}/ds_good", "--no-progress", "--out", "{D}/adir"], "adir"),
    C("track-save-is-dir", ["track", "--replay", "{F}/ds_good", "--no-progress", "--save", "{D}/adir"], "adir"),
    C("track-fps-on-dataset", ["track", "--replay", "{F}/ds_good", "--no-progress", "--fps", "30"], "--fps"),
    C("teach-out-is-dir", ["teach", "{F}/ball.png", "--roi", "{BALL_ROI}", "--out", "{D}/adir"], "adir"),
    C("teach-finds-nothing-keeps-existing", ["teach", "{F}/ball.png", "--roi", "70,55,25,20",
                                             "--out", "{D}/good.json"], "--force"),
    C("teach-frame-on-an-image", ["teach", "{F}/ball.png", "--frame", "2", "--roi", "{BALL_ROI}",
                                  "--out", "{D}/s.json"], "--frame"),
    C("calibrate-save-missing-dir-outside-cwd", ["calibrate", "--board", "chessboard:9x6:30", "--images",
                                                 "{F}/views6", "--save", "{F}/nodir/x.rrd",
                                                 "--out", "{D}/cal.toml"], "does not exist"),
    C("calibration-show-other-image-size", ["calibration", "show", "{F}/cal640.toml"], "640x480"),
    C("batch-update-expected-truncated", ["batch", "{F}/ds_truncated", "--update-expected"], "--force"),
    C("batch-force-without-update", ["batch", "{F}/ds_good", "--force"], "--force"),
    C("bench-out-missing-dir-outside-cwd", ["bench", "control", "--quick", "--out", "{F}/nodir/b.md"],
      "does not exist"),
    C("ik-roll-huge", ["ik", "--roll-deg", "1e308"], "--roll-deg"),
    C("balance-record-missing-dir-outside-cwd", ["balance", "--duration", "0.2", "--record", "{F}/nodir/rec"],
      "does not exist"),
    C("track-record-missing-dir-outside-cwd", ["track", "--replay", "{F}/ds_good", "--no-progress", "--frames", "5",
                                               "--record", "{F}/nodir/rec"], "does not exist"),
    C("calibrate-spec-one-column-short", ["calibrate", "--board", "chessboard:8x6:25", "--images", "{F}/photos4",
                                          "--out", "{D}/cal.toml"], "larger board"),
    C("calibrate-truncated-jpegs", ["calibrate", "--board", "chessboard:9x6:25", "--images", "{F}/imgs_truncjpg",
                                    "--out", "{D}/cal.toml"], "truncated"),

    # --- sim-rig
    C("simrig-baud-zero", ["sim-rig", "--baud", "0", "--duration", "0.2"], "--baud"),
    C("simrig-duration-negative", ["sim-rig", "--duration", "-1"], "--duration"),
    C("simrig-start-nan", ["sim-rig", "--start-x-mm", "nan", "--duration", "0.2"], "start"),
    C("simrig-start-off-plate", ["sim-rig", "--start-x-mm", "99999", "--duration", "0.2"], "start"),
    C("simrig-start-mm-above-camera", ["sim-rig", "--start-mm", "0,0,99999", "--duration", "0.2"],
      "off the workspace"),
    C("simrig-start-mm-below-plate", ["sim-rig", "--start-mm", "0,0,-5", "--duration", "0.2"], "off the workspace"),
    C("simrig-start-mm-four-numbers", ["sim-rig", "--start-mm", "0,0,10,5", "--duration", "0.2"], "--start-mm"),
    C("simrig-start-mm-not-numbers", ["sim-rig", "--start-mm", "a,b", "--duration", "0.2"], "--start-mm"),
    C("simrig-link-existing-file", ["sim-rig", "--link", "{D}/good.txt", "--duration", "0.2"], "good.txt"),
    C("simrig-link-existing-dir", ["sim-rig", "--link", "{D}/adir", "--duration", "0.2"], "adir"),

    # --- ports
    C("ports-unknown-option", ["ports", "--port", "/dev/nonexistent"], "unrecognized arguments"),
]

# ----------------------------------------------------------------------------- fixtures

SENTINELS = {
    "good.txt": b"a good file the user wants to keep\n",
    "good.png": b"\x89PNG\r\n\x1a\n not really, but precious\n",
    "good.json": b'{"keep": "me"}\n',
    "good.jsonl": b'{"keep": "me"}\n',
    "good.csv": b"frame,t_s\n0,0.0\n",
    "good.toml": b"# a precious hand-edited calibration\n[camera]\nwidth = 316\n",
    "adir/keep.txt": b"inside a folder\n",
    "fulldir/keep.txt": b"inside a non-empty folder\n",
}

# a calibration file as `ballplate calibrate` writes it
_CAL = ('# ballplate calibration (see docs/reference/calibration-file.md)\nformat = 1\nboard = "chessboard:9x6:30"\n'
        'source = "hand-made"\ndate = "2026-01-01T00:00:00+00:00"\n\n[camera]\nwidth = {w}\nheight = {h}\n'
        "matrix = [[276.0, 0.0, 160.3], [0.0, 275.2, 101.6], [0.0, 0.0, 1.0]]\n"
        "distortion = [-0.21, 0.09, 0.0007, -0.0005, -0.02]\nrms_px = {rms}\n")
# a better calibration than any new one, so a new run must keep it
SENTINELS["precious_cal.toml"] = _CAL.format(w=316, h=208, rms=0.001).encode()


def _png(width: int, height: int, rgb_at) -> bytes:
    """A tiny PNG writer (no cv2 in the test process)."""
    raw = b"".join(b"\x00" + b"".join(bytes(rgb_at(x, y)) for x in range(width)) for y in range(height))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (len(data).to_bytes(4, "big") + kind + data
                + zlib.crc32(kind + data).to_bytes(4, "big"))

    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


BALL_ROI = "40,30,20,20"  # the orange disk in ball.png


def _ball(x: int, y: int):
    if (x - 50) ** 2 + (y - 40) ** 2 <= 64:
        return (255, 120, 20)
    return (30, 90, 30)


def _copy_dataset(dst: Path, frames: bool = True) -> Path:
    """A copy of datasets/run1 (without its JPEG frames when the case fails before reading them)."""
    shutil.copytree(DATASETS / "run1", dst, ignore=None if frames else shutil.ignore_patterns("*.jpg"))
    return dst


def _build_inputs(F: Path) -> None:
    """The shared bad (and a few good) inputs; cases only read them."""
    F.mkdir(parents=True, exist_ok=True)
    (F / "empty").mkdir()
    (F / "notes.txt").write_text("this is a text file, not an image, a video, a TOML or a dataset\n")
    (F / "fake.png").write_text("not a PNG at all\n")
    for name in ("fifo.toml", "fifo.png", "fifo.csv"):  # reading one would wait forever
        os.mkfifo(F / name)
    (F / "ball.png").write_bytes(_png(100, 80, _ball))
    png = (DATASETS / "board1" / "intrinsics" / "view00.png").read_bytes()
    (F / "trunc.png").write_bytes(png[: len(png) // 4])

    # image folders
    (F / "imgs_text").mkdir()
    (F / "imgs_text" / "readme.txt").write_text("no images here\n")
    (F / "imgs_corrupt").mkdir()
    (F / "imgs_corrupt" / "a.jpg").write_text("text pretending to be a JPEG\n")
    (F / "imgs_corrupt" / "b.png").write_bytes(png[: len(png) // 4])
    (F / "imgs_corrupt" / "c.png").write_bytes(b"")
    (F / "imgs_truncjpg").mkdir()
    jpg = (DATASETS / "opencv-chessboard-left" / "left01.jpg").read_bytes()
    for k, frac in enumerate((2, 3)):
        (F / "imgs_truncjpg" / f"cut{k}.jpg").write_bytes(jpg[: len(jpg) // frac])
    (F / "photos4").mkdir()  # real photos of a 9x6 board (OpenCV's samples)
    for name in ("left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg"):
        shutil.copy(DATASETS / "opencv-chessboard-left" / name, F / "photos4" / name)
    views = sorted((DATASETS / "board1" / "intrinsics").glob("*.png"))
    for name, n in (("views6", 6), ("views2", 2)):
        (F / name).mkdir()
        for v in views[:n]:
            shutil.copy(v, F / name / v.name)

    # TOML: rig configs and calibrations
    (F / "bad.toml").write_text("[geometry\nrod_mm = 100\n")
    (F / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (F / "nan.toml").write_text("[geometry]\nrod_mm = nan\n")
    (F / "wrongtype.toml").write_text('[geometry]\nrod_mm = "long"\n')
    (F / "unknownkey.toml").write_text("[geometry]\nrod_mmm = 100.0\n")
    (F / "impossible.toml").write_text("[geometry]\nrod_mm = 1.0\ncrank_mm = 1.0\n")
    (F / "rig_ok.toml").write_text('name = "ok"\n[geometry]\nrod_mm = 100.0\n')
    (F / "cal_nan.toml").write_text(
        "[camera]\nwidth = 316\nheight = 208\n"
        "matrix = [[nan, 0.0, 160.0], [0.0, 275.0, 100.0], [0.0, 0.0, 1.0]]\n"
        "distortion = [0.0, 0.0, 0.0, 0.0, 0.0]\n")
    (F / "cal640.toml").write_text(_CAL.format(w=640, h=480, rms=0.05))

    # JSON / CSV
    (F / "bad.json").write_text('{"name": "orange", "hsv_lower": [4, 120')
    (F / "blocks_bad.csv").write_text("frame,t_s,u_px,v_px,mark\n0,0.0,abc,def,centre\n1,0.1\n")
    (F / "marks_bad.csv").write_text("name,x_mm,y_mm\ncentre,zero,zero\n")
    (F / "traj_bad.csv").write_text("t_s,x_mm,y_mm\n0,0,0\n1,abc,0\n")
    (F / "traj_back.csv").write_text("t_s,x_mm,y_mm\n0,0,0\n2,10,0\n1,20,0\n")

    # datasets
    _copy_dataset(F / "ds_good")
    bad = _copy_dataset(F / "ds_badmeta", frames=False)
    (bad / "meta.json").write_text('{"format": "ballplate-dataset", "format_version": 1,')
    e = _copy_dataset(F / "ds_emptyjsonl", frames=False)
    (e / "frames.jsonl").write_bytes(b"")
    n = _copy_dataset(F / "ds_nojsonl", frames=False)
    (n / "frames.jsonl").unlink()
    v = _copy_dataset(F / "ds_version99", frames=False)
    meta = (v / "meta.json").read_text()
    assert '"format_version": 1' in meta
    (v / "meta.json").write_text(meta.replace('"format_version": 1', '"format_version": 99', 1))
    tr = _copy_dataset(F / "ds_truncated", frames=False)
    jl = (tr / "frames.jsonl").read_bytes()
    (tr / "frames.jsonl").write_bytes(jl[: len(jl) // 2])  # cut mid-row, as a killed writer leaves it
    b = _copy_dataset(F / "ds_badexpected")
    exp = (b / "expected.jsonl").read_bytes()
    (b / "expected.jsonl").write_bytes(exp[: len(exp) // 3])


def _snapshot(root: Path) -> dict:
    """{relative path: content hash, 'dir' or the symlink target}; library caches under $HOME aside."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        rel = os.path.relpath(dirpath, root)
        if rel == "home":
            dirnames[:] = [d for d in dirnames if d != ".cache"]
        out[rel + "/"] = "dir"
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            key = os.path.relpath(p, root)
            if p.is_symlink():
                out[key] = "symlink -> " + os.readlink(p)
            elif p.is_file():
                out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _fill(arg: str, F: Path, D: Path) -> str:
    return arg.replace("{F}", str(F)).replace("{D}", str(D)).replace("{BALL_ROI}", BALL_ROI)


_NEEDS_MISSING = {"track-pixy2-usb-binding-missing": "pixy"}  # case id -> the module it needs absent


def _unrunnable(case: Case) -> str | None:
    """Why a case cannot run here (None: it can)."""
    module = _NEEDS_MISSING.get(case.id)
    if module and importlib.util.find_spec(module) is not None:
        return f"the module {module!r} is installed here"
    return None


def _base_env(F: Path) -> dict:
    """The environment every case shares (its own HOME aside): no rig or lock settings of the user's."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("BALLPLATE_")}
    env.update(PYTHONUNBUFFERED="1", COLUMNS="100", MPLBACKEND="Agg", MPLCONFIGDIR=str(F.parent / (F.name + "-mpl")))
    env.pop("DISPLAY", None)
    return env


def _case_env(F: Path, D: Path) -> dict:
    """A case's environment: the shared one, with ``$HOME`` and the config folder inside its own folder D."""
    return _base_env(F) | {"HOME": str(D / "home"), "XDG_CONFIG_HOME": str(D / "home" / ".config")}


def _run_process(argv: list[str], D: Path, env: dict, timeout: float) -> tuple:
    """(exit code, stdout, stderr) of a real ``python -m ballplate`` process."""
    try:
        proc = subprocess.run([sys.executable, "-m", "ballplate", *argv], cwd=D, env=env, stdin=subprocess.DEVNULL,
                              capture_output=True, timeout=timeout)
        return proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        return "timeout", exc.stdout or b"", exc.stderr or b""


def _run(case: Case, F: Path, D: Path, server: ForkServer) -> dict:
    """Run one case in its fresh folder D; the result with D's snapshot before and after."""
    for rel, data in SENTINELS.items():
        (D / rel).parent.mkdir(parents=True, exist_ok=True)
        (D / rel).write_bytes(data)
    (D / "home").mkdir()
    before = _snapshot(D)
    argv, env = [_fill(a, F, D) for a in case.argv], _case_env(F, D)
    if case.process:
        code, out, err = _run_process(argv, D, env, case.timeout)
    else:
        forked = server.run(argv, D, env, case.timeout)
        code, out, err = forked.code, forked.stdout, forked.stderr
    return {"F": F, "D": D, "argv": [sys.executable, "-m", "ballplate", *argv], "code": code,
            "stdout": out.decode("utf-8", "replace"), "stderr": err.decode("utf-8", "replace"),
            "before": before, "after": _snapshot(D)}


@pytest.fixture(scope="session")
def bad_inputs(tmp_path_factory) -> Path:
    """The shared folder {F} of bad (and a few good) inputs, built once."""
    F = tmp_path_factory.mktemp("bad_inputs")
    _build_inputs(F)
    return F


@pytest.fixture(scope="session")
def fork_server(bad_inputs, tmp_path_factory):
    """One server for every case: the CLI and its libraries imported once."""
    home = tmp_path_factory.mktemp("fork_server_home")
    with ForkServer(_case_env(bad_inputs, home), cwd=str(home)) as server:
        yield server


@pytest.fixture(scope="session")
def bad_input_results(request, bad_inputs, fork_server, tmp_path_factory):
    """Run every selected case once, concurrently; {case id: result}."""
    selected = []
    for item in request.session.items:
        callspec = getattr(item, "callspec", None)
        if callspec is not None and item.module.__name__ == __name__ and item.originalname == "test_bad_input":
            selected.append(callspec.params["case"])
    root = tmp_path_factory.mktemp("bad_input_cases")

    def run(case: Case, folder: str | None = None) -> dict:
        D = root / (folder or case.id)
        D.mkdir()
        return _run(case, bad_inputs, D, fork_server)

    with ThreadPoolExecutor(max_workers=max(4, (os.cpu_count() or 2) * 2)) as pool:
        jobs = {case.id: pool.submit(run, case) for case in selected if not _unrunnable(case)}
        results = {k: f.result() for k, f in jobs.items()}
    results["_run"] = run  # for a case the collection above missed
    return results


def _message_lines(stderr: str) -> list[str]:
    """stderr lines that are not a progress bar (tqdm redraws with \\r)."""
    lines = []
    for line in re.split(r"[\r\n]", stderr):
        if line.strip() and not _PROGRESS.search(line):
            lines.append(line.rstrip())
    return lines


def _problems(case: Case, r: dict) -> list[str]:
    """What is wrong with one run (empty when the house rule holds)."""
    problems = []
    if "Traceback" in r["stderr"] or "Traceback" in r["stdout"]:
        problems.append("a Python traceback")
    if r["code"] != case.code:
        problems.append(f"exit code {r['code']}, expected {case.code}")
    lines = _message_lines(r["stderr"])
    if len(lines) != 1:
        problems.append(f"{len(lines)} message lines on stderr, expected exactly one")
    last = lines[-1] if lines else ""
    if not _ERROR_LINE.match(last):
        problems.append("the last stderr line is not 'ballplate COMMAND: error: ...'")
    needle = _fill(case.needle, r["F"], r["D"])
    if needle.lower() not in last.lower():
        problems.append(f"{needle!r} not in the error line")
    if _TEMP_NAME.search(last):
        problems.append("the error names an internal temporary file, not the user's path")
    changed = sorted(k for k in set(r["before"]) | set(r["after"]) if r["before"].get(k) != r["after"].get(k))
    if changed:
        problems.append("files created, changed or removed: " + ", ".join(changed))
    return problems


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, bad_input_results):
    if _unrunnable(case):
        pytest.skip(_unrunnable(case))
    r = bad_input_results.get(case.id) or bad_input_results["_run"](case)
    problems = _problems(case, r)
    tail = "\n".join((r["stderr"].strip().splitlines() or [""])[-8:])
    assert not problems, (f"{'; '.join(problems)}\n$ ballplate {' '.join(r['argv'][3:])}\nexit {r['code']}\n"
                          f"stderr tail:\n{tail}\nstdout tail:\n{r['stdout'][-400:]}")


def test_table_ids_are_unique():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))


def _as_written(r: dict) -> tuple:
    """A result with its case folder written as {D}: two runs in two folders compare equal."""
    D = str(r["D"])
    return r["code"], r["stdout"].replace(D, "{D}"), r["stderr"].replace(D, "{D}")


@pytest.mark.parametrize("case", [c for c in CASES if c.process], ids=[c.id for c in CASES if c.process])
def test_the_fork_server_answers_as_python_m_does(case: Case, bad_input_results):
    """The real-process cases again on the fork server: the same exit code, stdout and stderr."""
    if _unrunnable(case):
        pytest.skip(_unrunnable(case))
    real = bad_input_results.get(case.id) or bad_input_results["_run"](case)
    forked = bad_input_results["_run"](Case(case.id, case.argv, case.code, case.needle, case.timeout),
                                       folder=case.id + "-forked")
    assert _as_written(forked) == _as_written(real)


def test_a_case_that_hangs_is_killed_at_its_timeout_and_the_server_serves_on(fork_server, bad_inputs, tmp_path):
    """The virtual rig runs until stopped: at the case's timeout it is killed, reaped, and the next case runs."""
    env = _case_env(bad_inputs, tmp_path) | {"BALLPLATE_LOCK_DIR": str(tmp_path)}
    t0 = time.monotonic()
    hung = fork_server.run(["sim-rig", "--link", str(tmp_path / "rig")], tmp_path, env, timeout=3.0)
    waited = time.monotonic() - t0
    assert hung.code == "timeout"
    assert 3.0 <= waited < 15.0
    with pytest.raises(ProcessLookupError):  # killed and reaped, not left running
        os.kill(hung.pid, 0)
    after = fork_server.run(["config", "show", "--rig", str(bad_inputs / "missing.toml")], tmp_path, env, 60.0)
    assert after.code == 2 and b"missing.toml" in after.stderr


def test_a_case_that_crashes_is_that_case_failing_with_its_signal(fork_server, bad_inputs, tmp_path):
    """A child killed by SIGSEGV, as a native crash kills it, is its own case's failure, the signal its exit code."""
    env = _case_env(bad_inputs, tmp_path) | {"BALLPLATE_LOCK_DIR": str(tmp_path)}
    running = fork_server.start(["sim-rig", "--link", str(tmp_path / "rig")], tmp_path, env)
    os.kill(running.pid, signal.SIGSEGV)
    crashed = running.result(timeout=30.0)
    assert crashed.code == -signal.SIGSEGV
    case = Case("crashed", ("sim-rig",), 2, "error")
    r = {"F": bad_inputs, "D": tmp_path, "code": crashed.code, "stdout": "", "stderr": "", "before": {}, "after": {}}
    assert f"exit code {-signal.SIGSEGV}, expected 2" in _problems(case, r)


def test_the_server_refuses_a_preload_that_prints(bad_inputs, tmp_path):
    """`import this` prints: a forked child would never show that output, so the server does not start."""
    with pytest.raises(RuntimeError, match="printed"):
        ForkServer(_case_env(bad_inputs, tmp_path), cwd=str(tmp_path), preload=("this",))


def test_a_forked_case_costs_a_fraction_of_a_process(fork_server, bad_inputs, tmp_path):
    """The point of the server: the same case without the interpreter's start and the imports (about 0.3 CPU-s
    as a process, a few hundredths forked)."""
    argv, env = ["config", "show", "--rig", str(bad_inputs / "missing.toml")], _case_env(bad_inputs, tmp_path)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    code, _, _ = _run_process(argv, tmp_path, env, 60.0)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    process_cpu_s = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    forked = fork_server.run(argv, tmp_path, env, 60.0)
    assert code == forked.code == 2
    assert forked.cpu_s < 0.5 * process_cpu_s, (forked.cpu_s, process_cpu_s)
