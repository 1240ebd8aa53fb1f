"""The rig config's key table in docs/reference/config.md is generated from the fields' declarations and current."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_key_table_is_current():
    out = subprocess.run([sys.executable, "scripts/config_reference.py", "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_every_key_the_loader_knows_is_in_the_table():
    from ballplate.core.config import declared_keys

    text = (ROOT / "docs" / "reference" / "config.md").read_text(encoding="utf-8")
    missing = [key for key, *_ in declared_keys() if f"| `{key}` |" not in text]
    assert missing == []
