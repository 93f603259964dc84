"""Every Python code block in README.md and docs/*.md runs; the docs' links resolve."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks():
    for page in PAGES:
        for i, m in enumerate(BLOCK.finditer(page.read_text())):
            yield pytest.param(m.group(1), id=f"{page.relative_to(ROOT)}#{i}")


BLOCKS = list(_blocks())


def test_there_are_code_blocks_in_readme_and_docs():
    ids = [p.id for p in BLOCKS]
    assert any(i.startswith("README.md") for i in ids)
    assert any(i.startswith("docs/controller.md") for i in ids)


@pytest.mark.parametrize("code", BLOCKS)
def test_python_block_runs(code, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
    )
    assert proc.returncode == 0, proc.stderr


LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    for target in LINK.findall(page.read_text()):
        if "://" in target or target.startswith("mailto:"):
            continue
        assert (page.parent / target).exists(), (page.name, target)


def test_readme_is_short_and_links_every_docs_page():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 200
    for page in sorted((ROOT / "docs").glob("*.md")):
        if page.name in ("index.md", "api.md"):
            continue
        assert f"docs/{page.name}" in text, page.name
