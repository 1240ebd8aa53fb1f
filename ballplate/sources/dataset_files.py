"""Datasets on disk: which folders are ballplate datasets, and how many whole frames one holds.

A folder is a dataset when its ``meta.json`` says ``"format": "ballplate-dataset"`` (a board's
image set beside them is not); a frame counts when its ``frames.jsonl`` line is whole JSON, so a
recording cut off mid-line (a power cut, a full disk) is counted for what it really holds.
"""

from __future__ import annotations

import json
from pathlib import Path


def datasets_under(root: str | Path) -> list[Path]:
    """Every ballplate-format dataset directly under ``root`` (board image sets are skipped)."""
    found = []
    for meta in sorted(Path(root).glob("*/meta.json")):
        try:
            if json.loads(meta.read_text()).get("format") == "ballplate-dataset":
                found.append(meta.parent)
        except (OSError, json.JSONDecodeError):
            continue
    return found


def default_datasets_root() -> Path:
    """``./datasets`` when run from a checkout, else the repository's own next to the package."""
    here = Path("datasets")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[2] / "datasets"


def complete_rows(path: Path) -> int:
    """Whole JSON lines in a dataset's frames.jsonl (a cut-off last line does not count)."""
    try:
        data = (path / "frames.jsonl").read_bytes()
    except OSError:
        return 0
    rows = 0
    for line in data.split(b"\n"):
        if line.strip():
            try:
                json.loads(line)
            except ValueError:
                continue
            rows += 1
    return rows


def declared_frames(path: Path) -> int | None:
    """The frame count a dataset's meta.json declares (None when it declares none, or cannot be read)."""
    try:
        declared = json.loads((path / "meta.json").read_text()).get("frames")
    except (OSError, ValueError, AttributeError):
        return None
    return declared if isinstance(declared, int) else None
