"""The docs hold together and stay current: every relative link and image in README.md and docs/ names a
file that exists (and, with a ``#fragment``, a heading of that page), every page of docs/ is in mkdocs.yml's
nav and every nav entry has its page, every snippet a page includes exists, the README keeps the two set-up
commands near its top, the commands and metrics references match the parser and a real run, every docs page
a file names exists, and the docs' Python examples import what exists. These checks need no mkdocs; where
mkdocs and its plugins are installed the site is also built with ``--strict``, which fails on the same
faults as mkdocs sees them."""

import importlib.util
import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
TEST_COMMAND = "scripts/install.sh --dev && . .venv/bin/activate && python -m pytest -n auto"
MAIN_JOB = re.compile(r"scripts/install\.sh && \. \.venv/bin/activate && ballplate balance --sim\b")

_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
_CODE_SPAN = re.compile(r"(`+)(?!`).*?(?<!`)\1(?!`)", re.S)
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)
_SNIPPET = re.compile(r"^--8<--\s+\"([^\"]+)\"\s*$", re.M)


def pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md"))


def prose(text: str) -> str:
    """The text outside fenced blocks and code spans, where a ``[x](y)`` is a link."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def slug(heading: str) -> str:
    """Python-Markdown's toc slug (mkdocs' anchors) of a heading's text, after its inline markup is gone."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    text = text.replace("`", "").replace("**", "").replace("*", "")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    """The ids mkdocs gives the headings of a page (a repeated slug gets ``_1``, ``_2``, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for _, text in _HEADING.findall(_FENCE.sub("", page.read_text(encoding="utf-8"))):
        s = slug(text)
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}_{n}")
    return out


def relative_links(page: Path) -> list[str]:
    return [t for t in _LINK.findall(prose(page.read_text(encoding="utf-8")))
            if not re.match(r"^[a-z][a-z0-9+.-]*:", t, re.I)]  # http:, https:, mailto: are not checked here


def broken_links(page: Path, root: Path) -> list[str]:
    """Each relative link of ``page`` that does not resolve, with why; ``root`` is what it may not leave."""
    bad = []
    for target in relative_links(page):
        path, _, fragment = target.partition("#")
        dest = page if not path else (page.parent / path).resolve()
        if not dest.is_relative_to(root):
            bad.append(f"{page.relative_to(ROOT)}: {target} leaves {root.relative_to(ROOT) or '.'}")
        elif not dest.exists():
            bad.append(f"{page.relative_to(ROOT)}: {target} does not exist")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            bad.append(f"{page.relative_to(ROOT)}: {target} names no heading of {dest.relative_to(ROOT)}")
    return bad


def nav_entries() -> list[str]:
    """The page paths of mkdocs.yml's nav (``- Title: path.md`` or ``- path.md`` lines after ``nav:``)."""
    text = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    _, sep, nav = text.partition("\nnav:\n")
    assert sep, "mkdocs.yml has no top-level nav"
    nav = re.split(r"\n(?=\S)", nav, maxsplit=1)[0]  # up to the next top-level key
    return re.findall(r"^\s*-\s+(?:[^:\n]+:\s+)?([\w./-]+\.md)\s*$", nav, re.M)


# --- the helpers above are checked on text with a known answer ---------------------------------------------

def test_the_slug_is_the_one_mkdocs_gives():
    assert slug("Record, replay, regression-test") == "record-replay-regression-test"
    assert slug("State estimation (`ballplate/control/estimator.py`)") == "state-estimation-ballplatecontrolestimatorpy"
    assert slug("The true plant (`--plant`, `ballplate.sim.plant`)") == "the-true-plant-plant-ballplatesimplant"
    assert slug("Faults: what the loop notices, and what it does") == "faults-what-the-loop-notices-and-what-it-does"
    assert slug("A [linked](x.md) *word*") == "a-linked-word"


def test_links_in_code_are_not_links_and_a_missing_file_or_heading_is_caught(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    (tmp_path / "a.md").write_text("# Top\n\n## Two words\n\n[ok](b.md) [ok](#two-words) [gone](c.md) "
                                   "[bad](b.md#nowhere) [ok](b.md#only) [out](../x.md) [web](https://x.org/y)\n"
                                   "`[code](d.md)`\n\n```\n[fenced](e.md)\n```\n", encoding="utf-8")
    (tmp_path / "b.md").write_text("## Only\n", encoding="utf-8")
    bad = broken_links(tmp_path / "a.md", tmp_path)
    assert bad == ["a.md: c.md does not exist", "a.md: b.md#nowhere names no heading of b.md",
                   "a.md: ../x.md leaves ."], bad


# --- the docs themselves -----------------------------------------------------------------------------------

def test_every_relative_link_of_the_readme_resolves():
    assert relative_links(README)
    assert broken_links(README, ROOT) == []


def test_every_relative_link_in_docs_resolves_inside_docs():
    bad = [b for page in pages() for b in broken_links(page, DOCS)]
    assert bad == [], "\n".join(bad)


def test_every_snippet_a_page_includes_exists():
    found = [(page, s) for page in pages() for s in _SNIPPET.findall(page.read_text(encoding="utf-8"))]
    assert found  # the changelog and the protocol are included, not copied
    assert [f"{p.relative_to(ROOT)}: {s}" for p, s in found if not (ROOT / s).is_file()] == []


def test_the_nav_lists_every_page_once_and_nothing_else():
    nav = nav_entries()
    on_disk = sorted(str(p.relative_to(DOCS)) for p in pages())
    assert sorted(set(nav)) == sorted(nav), "a page is in the nav twice"
    assert sorted(set(on_disk) - set(nav)) == [], "pages missing from mkdocs.yml's nav"
    assert sorted(set(nav) - set(on_disk)) == [], "nav entries without their page"


def test_the_readme_is_a_front_page_with_the_two_commands_near_its_top():
    text = README.read_text(encoding="utf-8")
    assert len(text.encode("utf-8")) <= 12 * 1024
    top = text[:4096]
    assert TEST_COMMAND in top
    assert MAIN_JOB.search(top), "the command that runs the main job on the simulated rig"
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text(encoding="utf-8"), "CI runs the README's command"


# where the code, the scripts and the tests name a page of docs/ (in a message, a help text, a comment)
_SOURCES = ("ballplate", "scripts", "benchmarks", "tests", "firmware", ".ci", "datasets", "docs", "README.md",
            "CHANGELOG.md", "pyproject.toml", "mkdocs.yml")
_SOURCE_SUFFIXES = {".py", ".md", ".toml", ".yml", ".mk", ".sh", ".h", ".hpp", ".c", ".cpp", ".ino", ""}
_DOC_PATH = re.compile(r"\bdocs/[\w./-]*?\.md\b")
_DOC_JOIN = re.compile(r"\"docs\"((?:\s*/\s*\"[\w.-]+\")+)")


def named_doc_paths(text: str) -> set[str]:
    """The docs/ pages a text names, as ``docs/<dir>/<page>.md`` or as a path join of those parts."""
    found = set(_DOC_PATH.findall(text))
    for parts in _DOC_JOIN.findall(text):
        path = "/".join(["docs", *re.findall(r"\"([\w.-]+)\"", parts)])
        if path.endswith(".md"):
            found.add(path)
    return found


def test_named_doc_paths_reads_both_spellings():
    text = 'see docs/guides/bring-up.md, or ROOT / "docs" / "reference" / "firmware.md"; docs/images/run.png'
    assert named_doc_paths(text) == {"docs/guides/bring-up.md", "docs/reference/firmware.md"}


def test_every_docs_page_the_code_scripts_tests_and_docs_name_exists():
    bad = []
    for top in _SOURCES:
        for path in [ROOT / top] if (ROOT / top).is_file() else sorted((ROOT / top).rglob("*")):
            if not path.is_file() or path.suffix not in _SOURCE_SUFFIXES or "build" in path.parts:
                continue
            try:
                text = path.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                continue
            bad += [f"{path.relative_to(ROOT)}: {name}" for name in sorted(named_doc_paths(text))
                    if not (ROOT / name).is_file()]
    assert bad == [], "\n".join(bad)


def command_parsers():
    """Every leaf command of the CLI, as (``"rig check"``, its parser)."""
    import argparse

    from ballplate.cli import build_parser

    def leaves(parser, name=()):
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            yield " ".join(name), parser
        for action in subs:
            for child_name, child in action.choices.items():
                yield from leaves(child, (*name, child_name))

    return list(leaves(build_parser()))


def test_the_commands_reference_has_every_command_and_every_flag():
    text = (DOCS / "reference" / "commands.md").read_text(encoding="utf-8")
    sections = dict(re.findall(r"^## `ballplate ([^`]+)`\n(.*?)(?=^## |\Z)", text, re.S | re.M))
    commands = command_parsers()
    assert len(commands) > 10
    missing = []
    for name, parser in commands:
        if name not in sections:
            missing.append(f"no section for `ballplate {name}`")
            continue
        flags = [o for a in parser._actions for o in a.option_strings if o.startswith("--") and o != "--help"]
        missing += [f"ballplate {name} {flag}" for flag in flags
                    if not re.search(re.escape(flag) + r"(?![\w-])", sections[name])]
    assert missing == [], "\n".join(missing)


def test_the_metrics_reference_names_every_key_a_run_writes(tmp_path):
    import json

    from ballplate.api import BalanceOptions, balance

    out = tmp_path / "metrics.json"
    balance(BalanceOptions(duration_s=0.5, metrics=str(out)))
    keys = json.loads(out.read_text(encoding="utf-8"))
    assert {"settling_time_s", "rms_error_mm", "stopped", "exit_code"} <= set(keys)
    doc = (DOCS / "reference" / "metrics.md").read_text(encoding="utf-8")
    assert [k for k in keys if f"`{k}`" not in doc] == []


_PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
_FROM_IMPORT = re.compile(r"^\s*from\s+([\w.]+)\s+import\s+([\w, ]+)", re.M)


def python_examples() -> list[tuple[Path, str]]:
    return [(page, block) for page in [README, *pages()] for block in _PYTHON_BLOCK.findall(page.read_text(encoding="utf-8"))]


# libraries an example shows with but ballplate does not install (training a policy: docs/reference/gym.md)
OPTIONAL_THIRD_PARTY = {"stable_baselines3"}


def test_every_name_a_python_example_imports_exists():
    import importlib

    examples = python_examples()
    assert len(examples) >= 4
    missing = []
    for page, block in examples:
        for module, names in _FROM_IMPORT.findall(block):
            if module.split(".")[0] in OPTIONAL_THIRD_PARTY:
                continue
            try:
                found = importlib.import_module(module)
            except ImportError as exc:
                missing.append(f"{page.relative_to(ROOT)}: {module} ({exc})")
                continue
            missing += [f"{page.relative_to(ROOT)}: {module}.{n.strip()}" for n in names.split(",")
                        if n.strip() and not hasattr(found, n.strip())]
    assert missing == [], "\n".join(missing)


def test_the_simulator_guides_example_runs_as_written():
    (block,) = _PYTHON_BLOCK.findall((DOCS / "guides" / "simulator.md").read_text(encoding="utf-8"))
    scope: dict = {}
    exec(compile(block, "docs/guides/simulator.md", "exec"), scope)  # noqa: S102 - the doc's own example
    state = scope["s"]
    assert abs(state.t - 1.0 / scope["rig"].camera.fps) < 1e-9  # read() advanced the rig by one frame
    assert abs(state.vx - 0.05) < 1e-3 and abs(state.x - 0.10) < 1e-3  # at rest at (100, 0) mm, then pushed


_SITE_TOOLS = ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")


@pytest.mark.skipif(not all(importlib.util.find_spec(m.split(".")[0]) for m in _SITE_TOOLS),
                    reason="mkdocs, mkdocs-material and mkdocstrings[python] are not installed")
def test_the_docs_site_builds_strict_with_no_warning(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    log = done.stdout + done.stderr
    assert done.returncode == 0, log
    assert not re.search(r"^(WARNING|ERROR)\b", log, re.M), log
    assert (tmp_path / "site" / "index.html").is_file()
    api = (tmp_path / "site" / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    for name in ("api.BalanceOptions", "core.errors.ConfigError", "core.types.Observation", "control.base.Controller",
                 "geometry.kinematics.Kinematics", "pipeline.loop.Pipeline"):
        assert f'id="ballplate.{name}"' in api, name  # the API pages come from the docstrings, not from nothing
