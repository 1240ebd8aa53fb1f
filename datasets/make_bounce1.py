"""Regenerate datasets/bounce1: a steady 30 mm bounce on the simulated bounce rig, recorded as camera blocks.

The run is ``ballplate balance --sim --bounce 30 --rig bounce --sim-camera opencv --plant PLANT
--duration 5 --seed 0 --record DIR``: the ball is dropped from 30 mm onto the plate's centre and
the bounce controller holds it bouncing; the OpenCV sim camera (rendered frames through the
tracker) gives sub-pixel sizes, so the recorded heights are a few mm good, and each row keeps the
block it became (no images). The plant is the default one with a restitution of 0.87, which the
controller is not told (its prior is 0.8), recorded in the metadata as ``plant_restitution``:
the truth ``identify``'s restitution is checked against. Its ``expected.jsonl`` is then made with
``ballplate batch DIR --rig bounce --controller bounce --update-expected`` (plain ``batch``
then replays it so, as its expectation names). Deterministic for the seed (the ``created_utc`` stamp
aside); about a minute.

    python datasets/make_bounce1.py [--out datasets/bounce1] [--force]
"""

from __future__ import annotations

from pathlib import Path

from synthetic_recording import make_dataset

BOUNCE_MM = "30"
DURATION_S = "5"
SEED = "0"
RESTITUTION = 0.87
PROVENANCE = ("SYNTHETIC: recorded by datasets/make_bounce1.py from `ballplate balance --sim --bounce 30 --rig bounce "
              "--sim-camera opencv --plant PLANT --duration 5 --seed 0 --record DIR` (the default plant with restitution "
              f"{RESTITUTION}, rendered frames through the tracker, kept as blocks, no images): a ball dropped from 30 mm "
              "onto the plate's centre, held bouncing at 30 mm by the bounce controller. Truth z_mm is the ball centre's "
              "height above the plate surface.")


def record(staged: Path, tmp: Path) -> list[str]:
    plant = tmp / "plant.toml"
    plant.write_text(f"[plant]\nrestitution = {RESTITUTION}\n")
    return ["--sim", "--bounce", BOUNCE_MM, "--rig", "bounce", "--sim-camera", "opencv", "--plant", str(plant),
            "--duration", DURATION_S, "--seed", SEED, "--record", str(staged)]


def main(argv=None) -> int:
    return make_dataset("bounce1", __doc__.splitlines()[0], record,
                        {"label": "SYNTHETIC: a simulated bounce, not rig footage", "plant_restitution": RESTITUTION,
                         "provenance": PROVENANCE},
                        batch_args=("--rig", "bounce", "--controller", "bounce"), argv=argv)


if __name__ == "__main__":
    raise SystemExit(main())
