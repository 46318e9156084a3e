"""The docs a newcomer reads: every page exists, is linked, has its contents, and cites nothing outside."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from dhp_torch import config
from tests import apps

REPO = config.CONFIG_DIR.parent
PAGES = [
    "howto",
    "config",
    "guide",
    "api",
    "extending",
    "results",
    "assumptions",
    "reliability",
    "uncertainty",
]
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


def test_no_page_is_over_25_kb():
    """The pages a user reads (docs/results/ holds the reports' generated tables, not pages)."""
    docs = REPO / "docs"
    for path in [*sorted(docs.glob("*.md")), *sorted((docs / "research").glob("*.md"))]:
        assert len(path.read_bytes()) <= 25_000, f"{path.relative_to(REPO)}: {len(path.read_bytes())} bytes"


def test_every_howto_command_composes(compose_cfg):
    """Every ``python -m dhp_torch.train`` line of docs/howto.md names keys and options that exist."""
    text = (REPO / "docs" / "howto.md").read_text()
    commands = [
        line.split("  #")[0]
        for block in re.findall(r"```bash\n(.*?)```", text, re.S)
        for line in block.replace("\\\n", " ").splitlines()
        if line.startswith("python -m dhp_torch.train") and "--config-dir" not in line
    ]
    assert len(commands) >= 10
    for command in commands:
        overrides = [a for a in shlex.split(command)[3:] if a != "-m"]
        sweep = [o.split(",")[0] if "," in o and "[" not in o else o for o in overrides]  # the first job
        compose_cfg("train", sweep, return_hydra_config=True)


def test_relative_links_resolve():
    for path in [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]:
        for target, _ in LINK.findall(path.read_text()):
            if "://" in target:
                continue
            assert (path.parent / target).exists(), f"{path.name}: {target}"


HEADING = re.compile(r"^#{1,6}\s+(.*)$", re.M)
ANCHORED = re.compile(r"\]\(([^)#\s]*)#([^)\s]+)\)")


def _anchors(page: Path) -> set[str]:
    """The anchors a Markdown renderer gives a page's headings: lower case, punctuation dropped,
    spaces as hyphens, a repeated heading numbered (-1, -2, …); code blocks hold none."""
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    out, seen = set(), {}
    for heading in HEADING.findall(text):
        slug = re.sub(r"[^\w\- ]", "", heading.replace("`", "").strip().lower()).replace(" ", "-")
        seen[slug] = seen.get(slug, -1) + 1
        out.add(slug if seen[slug] == 0 else f"{slug}-{seen[slug]}")
    return out


def test_every_link_to_a_section_finds_its_heading():
    """A link page.md#section (or #section on its own page) lands on a heading of that page."""
    broken = []
    for path in [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]:
        for target, anchor in ANCHORED.findall(path.read_text()):
            page = path if target == "" else path.parent / target
            if "://" not in target and page.suffix == ".md" and anchor not in _anchors(page):
                broken.append(f"{path.relative_to(REPO)}: {target}#{anchor}")
    assert broken == []


def test_no_file_cites_notes_outside_the_repository():
    cited = [str(p.relative_to(REPO)) for p in _text_files() if NOTES in p.read_text(errors="replace")]
    assert cited == []


def test_the_readme_python_example_runs(tmp_path):
    """The README's one python block, as a newcomer would paste it, in an empty folder."""
    import sys

    block = (REPO / "README.md").read_text().split("```python\n", 1)[1].split("```", 1)[0]
    proc = apps.run(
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
