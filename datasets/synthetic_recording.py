"""The one way a synthetic dataset is made: record a simulated run, label it, write its expectation.

Each ``make_*.py`` beside this file names its run and its labels; this stages the recording in a
temporary folder and replaces the dataset only once the whole of it (frames, labelled metadata,
``expected.jsonl``) was written, so a failed run never leaves a half-made dataset behind.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable

HERE = Path(__file__).resolve().parent


def run_ballplate(*args: str) -> None:
    """``ballplate ARGS`` in a child process; a failure ends the maker with its stderr."""
    done = subprocess.run([sys.executable, "-m", "ballplate", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"ballplate {' '.join(args)} failed ({done.returncode}): {done.stderr.strip()}")


def make_dataset(name: str, description: str, record: Callable[[Path, Path], list[str]], labels: dict,
                 batch_args: tuple[str, ...] = (), argv=None) -> int:
    """Record ``record(staged, tmp)``'s ``balance`` arguments, add ``labels`` to its meta.json, write
    its expectation with ``batch --update-expected`` (plus ``batch_args``), then move it to ``--out``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--out", default=str(HERE / name))
    ap.add_argument("--force", action="store_true", help="replace an existing dataset")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"{out} exists; pass --force to replace it", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        staged = Path(tmp) / out.name
        run_ballplate("balance", *record(staged, Path(tmp)))
        meta_path = staged / "meta.json"
        meta = json.loads(meta_path.read_text())
        meta.update(labels)
        meta_path.write_text(json.dumps(meta, indent=2) + "\n")
        run_ballplate("batch", str(staged), *batch_args, "--update-expected")
        if out.exists():
            shutil.rmtree(out)
        shutil.copytree(staged, out)
    print(f"wrote {out}")
    return 0
