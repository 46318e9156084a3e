"""The docs a newcomer reads: every page exists, is linked, has its contents, and cites nothing outside."""

from __future__ import annotations

import re

import pytest

from dhp_torch import config

REPO = config.CONFIG_DIR.parent
PAGES = ["guide", "api", "extending", "results", "assumptions", "reliability", "uncertainty"]
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)\s]*)?\)")
NOTES = "PAPER" + "-NOTES"  # the name of a file that is not in this repository


def _text_files():
    for path in REPO.rglob("*"):
        parts = set(path.relative_to(REPO).parts)
        if path.is_file() and not parts & {".venv", ".git", "outputs", "multirun", "__pycache__"}:
            if path.suffix in {".py", ".md", ".yaml", ".sh", ".toml", ".txt"}:
                yield path


def test_readme_is_short_and_links_every_page():
    readme = (REPO / "README.md").read_text()
    assert len(readme.encode()) <= 12_500, len(readme.encode())
    for page in PAGES:
        assert f"(docs/{page}.md)" in readme, page


@pytest.mark.parametrize("page", PAGES)
def test_every_page_has_a_table_of_contents(page):
    text = (REPO / "docs" / f"{page}.md").read_text()
    assert "## Contents" in text, page


def test_relative_links_resolve():
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for target, _ in LINK.findall(path.read_text()):
            if "://" in target:
                continue
            assert (path.parent / target).exists(), f"{path.name}: {target}"


def test_no_file_cites_notes_outside_the_repository():
    cited = [str(p.relative_to(REPO)) for p in _text_files() if NOTES in p.read_text(errors="replace")]
    assert cited == []


def test_the_readme_python_example_runs(tmp_path):
    """The README's one python block, as a newcomer would paste it, in an empty folder."""
    import subprocess
    import sys

    block = (REPO / "README.md").read_text().split("```python\n", 1)[1].split("```", 1)[0]
    proc = subprocess.run(
        [sys.executable, "-c", "import torch; torch.set_num_threads(1)\n" + block],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "my_run" / "networks.pt").is_file()
    cost, settling = proc.stdout.split()
    assert float(cost) > 0 and int(settling) > 0
