"""Regenerate datasets/drop1: a ball dropped from 80 mm onto the simulated plate, recorded as Pixy2 blocks.

The run is ``ballplate balance --sim --start-mm 0,0,80 --duration 3 --record DIR``
(the default rig and its controller, the Pixy2 sim camera, seed 0): the ball is
released 80 mm above the plate's centre, falls, bounces with the rig's
coefficient of restitution (``[ball] restitution``) and settles to rolling; each
row holds the blocks the simulated Pixy2 reports (the ball's block grows while it
is in the air), the loop's estimate and commands, and the simulator's vertical
truth (``z_mm``, ``vz_mm_s``, ``mode``, ``impacts``). No images. Its metadata
gets a ``provenance`` note; its ``expected.jsonl`` is then made with
``ballplate batch DIR --update-expected``. Deterministic for the seed (the
``created_utc`` stamp aside).

    python datasets/make_drop1.py [--out datasets/drop1] [--force]
"""

from __future__ import annotations

from pathlib import Path

from synthetic_recording import make_dataset

START_MM = "0,0,80"
DURATION_S = "3"
SEED = "0"
PROVENANCE = ("SYNTHETIC: recorded by datasets/make_drop1.py from `ballplate balance --sim --start-mm 0,0,80 "
              "--duration 3 --seed 0 --record DIR` (default rig and controller, Pixy2 sim blocks, no images): a ball "
              "dropped from 80 mm (its lowest point above the plate) onto the level plate, bouncing with the rig's "
              "restitution until it rolls. Truth z_mm is the ball centre's height above the plate surface.")


def record(staged: Path, tmp: Path) -> list[str]:
    return ["--sim", "--start-mm", START_MM, "--duration", DURATION_S, "--seed", SEED, "--record", str(staged)]


def main(argv=None) -> int:
    return make_dataset("drop1", __doc__.splitlines()[0], record,
                        {"label": "SYNTHETIC: a simulated drop, not rig footage", "provenance": PROVENANCE},
                        argv=argv)


if __name__ == "__main__":
    raise SystemExit(main())
