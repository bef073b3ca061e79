"""The documentation cannot rot: its Python snippets run, its site builds with --strict.

Every ```python block of README.md and docs/*.md runs, one file's blocks in order as one
script (so a later block uses an earlier one's names), in a scratch directory where
``examples/`` is the repository's. A block that cannot run here (a person at a window) is
marked by an HTML comment starting with ``<!-- no-test`` on the line before its fence; the
comment does not show on the rendered page.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import soaprl

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FENCE = re.compile(r"^```python[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)


def python_blocks(text: str) -> list[str]:
    """The ```python blocks of a Markdown text that are not marked ``<!-- no-test``."""
    blocks = []
    for match in FENCE.finditer(text):
        before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
        if not before.strip().startswith("<!-- no-test"):
            blocks.append(match.group(1))
    return blocks


def _pages() -> list[Path]:
    pages = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    return [p for p in pages if python_blocks(p.read_text())]


def test_the_block_finder_sees_blocks_and_markers():
    text = "x\n```python\nprint(1)\n```\n<!-- no-test: a window -->\n```python\nprint(2)\n```\n"
    assert python_blocks(text) == ["print(1)\n"]


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_python_snippets_run(page, tmp_path):
    script = "\n".join(python_blocks(page.read_text()))
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    (tmp_path / "snippets.py").write_text(script)
    proc = subprocess.run([sys.executable, "snippets.py"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "SDL_VIDEODRIVER": "dummy",
                               "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, f"{page.name}:\n{proc.stderr[-3000:]}"


def test_the_readme_snippet_teaches_learns_and_trains_in_under_15_lines():
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Python\n", 1)
    assert len(section) == 2, "README.md has no '## Python' section"
    block = python_blocks(section[1])[0]
    lines = [ln for ln in block.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(lines) < 15, block
    for call in ("soaprl.teach(", "soaprl.learn_reward(", "soaprl.train("):
        assert call in block


def test_the_api_reference_covers_every_public_name():
    documented = {line.split()[1].rsplit(".", 1)[-1]
                  for line in (DOCS / "api.md").read_text().splitlines() if line.startswith("::: ")}
    assert documented == set(soaprl.__all__) - {"__version__"}


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None
                    or importlib.util.find_spec("mkdocstrings") is None,
                    reason="mkdocs and mkdocstrings are not installed (pip install 'soaprl[docs]')")
def test_the_site_builds_with_strict(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f",
                           str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "site" / "api" / "index.html").is_file()
    # mkdocstrings renders Markdown: a Sphinx role would show raw, as ":func:<code>x</code>"
    # (scripts/fix_xrefs.py converts them).
    role = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|exc|obj|const):(?:`|<code>)[^<`]*")
    raw = [f"{page.relative_to(tmp_path)}: {m.group(0)}" for page in (tmp_path / "site").rglob("*.html")
           for m in role.finditer(page.read_text(errors="replace"))]
    assert not raw, raw[:10]


def _xrefs():
    spec = importlib.util.spec_from_file_location("fix_xrefs", ROOT / "scripts" / "fix_xrefs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_no_sphinx_role_is_left_in_the_sources():
    # One convention: [`Name`][soaprl.path] where the site renders the name, `Name` elsewhere.
    role = _xrefs().ROLE
    left = [f"{path.relative_to(ROOT)}:{i}: {m.group(0)}"
            for path in sorted((ROOT / "src").rglob("*.py"))
            for i, line in enumerate(path.read_text().splitlines(), start=1)
            for m in role.finditer(line)]
    assert not left, "run python scripts/fix_xrefs.py:\n" + "\n".join(left[:20])


def test_fix_xrefs_links_rendered_names_only_and_is_idempotent():
    import griffe

    xrefs = _xrefs()
    package = griffe.load("soaprl", search_paths=[str(ROOT / "src")], resolve_aliases=False)
    rendered = xrefs.rendered_paths(package)
    source = ('"""Calls :func:`teach`, makes a :class:`~soaprl.task.Task`, talks to a\n'
              ':class:`~soaprl.teachers.base.Teacher` and reads :mod:`soaprl.experiments.travel`."""\n'
              "x = 1  # see :func:`teach`\n")
    once, n = xrefs.convert(source, "soaprl.api", package, rendered)
    assert n == 5
    assert once == ('"""Calls [`teach`][soaprl.api.teach], makes a [`Task`][soaprl.task.Task], talks to a\n'
                    '`Teacher` and reads `soaprl.experiments.travel`."""\n'
                    "x = 1  # see `teach`\n")
    assert xrefs.convert(once, "soaprl.api", package, rendered) == (once, 0)
