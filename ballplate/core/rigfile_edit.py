"""Editing a rig file's text in place: the keys changed, every other line and comment kept.

A rig file is the builder's own notes as much as settings; rewriting it from the parsed values
would lose its comments and order, so the commands that save into it (``rig level``,
``rig identify``) edit its lines.
"""

from __future__ import annotations

import re
from typing import Any

from ballplate.core.config import _toml_value

_TRAILING_COMMENT = re.compile(r"""^[^#"']*=\s*(?:"[^"]*"|'[^']*'|[^#"']*?)\s*(#.*)$""")


def _table_header(name: str) -> re.Pattern:
    return re.compile(rf"\s*\[\s*{re.escape(name)}\s*\]\s*(#.*)?$")


def _keep_comment(old_line: str, new_line: str) -> str:
    """``new_line`` with the trailing comment ``old_line`` had (``x = 1  # measured`` keeps its note)."""
    hit = _TRAILING_COMMENT.match(old_line)
    return f"{new_line}  {hit.group(1)}" if hit else new_line


def set_table_keys(text: str, table: str, literals: dict[str, str]) -> str:
    """The rig file's text with ``[table]``'s keys set to TOML ``literals`` (the rest of the file kept).

    A key already in the table is replaced on its own line (its trailing comment kept); a missing
    key goes right under the table's header; a missing table is appended at the end.
    """
    lines = text.splitlines()
    header = _table_header(table)
    start = next((k for k, ln in enumerate(lines) if header.match(ln)), None)
    if start is None:
        body = [f"{k} = {v}" for k, v in literals.items()]
        return text.rstrip("\n") + ("\n\n" if text.strip() else "") + f"[{table}]\n" + "\n".join(body) + "\n"
    end = next((k for k in range(start + 1, len(lines)) if re.match(r"\s*\[", lines[k])), len(lines))
    for key, v in literals.items():
        hit = next((k for k in range(start + 1, end) if re.match(rf"\s*{re.escape(key)}\s*=", lines[k])), None)
        if hit is None:
            lines.insert(start + 1, f"{key} = {v}")
            end += 1
        else:
            lines[hit] = _keep_comment(lines[hit], f"{key} = {v}")
    return "\n".join(lines) + "\n"


def set_values(text: str, values: dict[str, dict[str, Any]]) -> str:
    """The rig file's text with ``{table: {key: value}}`` set (Python values written as TOML)."""
    for table, keys in values.items():
        text = set_table_keys(text, table, {k: _toml_value(v) for k, v in keys.items()})
    return text


def keys_set_in(text: str, table: str, keys) -> list[str]:
    """Which of ``keys`` the file's text sets in ``[table]`` (a file's own choice, not a default)."""
    import tomllib

    section = tomllib.loads(text).get(table, {})
    return [k for k in keys if isinstance(section, dict) and k in section]


def set_level_offsets(text: str, roll_deg: float, pitch_deg: float) -> str:
    """The rig file's text with ``[plate]`` level offsets set (the rest of the file, comments too, kept)."""
    return set_table_keys(text, "plate", {"level_offset_roll_deg": f"{roll_deg:.3f}",
                                          "level_offset_pitch_deg": f"{pitch_deg:.3f}"})
