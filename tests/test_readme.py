"""The README runs as written: each Python block alone in a fresh interpreter, and every shell
command as it runs after the two set-up commands."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
TEXT = README.read_text()
PYTHON_BLOCKS = re.findall(r"```python\n(.*?)```", TEXT, flags=re.S)
BASH_BLOCKS = re.findall(r"```bash\n(.*?)```", TEXT, flags=re.S)
# Blocks that need an optional extra run only where it is installed.
EXTRAS = {"benchmarl": "benchmarl", "torchrl": "benchmarl"}


def _needs(block: str) -> list[str]:
    return [
        module
        for module in EXTRAS
        if re.search(rf"^\s*(from|import) {module}\b", block, flags=re.M)
    ]


@pytest.mark.parametrize("index", range(len(PYTHON_BLOCKS)))
def test_readme_python_block_runs_alone(index, tmp_path):
    block = PYTHON_BLOCKS[index]
    for module in _needs(block):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"README block {index} needs {module}: the '{EXTRAS[module]}' extra")
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}
    run = subprocess.run(
        [sys.executable, "-c", block],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, f"README block {index} failed:\n{block}\n{run.stderr[-3000:]}"
    if "JointTeamController" in block:
        printed = run.stdout.splitlines()
        assert printed[0].startswith("primary") and printed[1].startswith("secondary")


def test_readme_has_the_blocks_the_issue_asks_for():
    assert len(PYTHON_BLOCKS) >= 4
    assert any('pettingzoo.make("parallel", "aimem/RodBearing-v0"' in b for b in PYTHON_BLOCKS)
    assert "pip install -c constraints.txt -e '.[torch,dev]'" in TEXT
    assert "pip install -c constraints.txt '.[torch]'" in TEXT
    assert "| 0 | A1, turn left |" in TEXT and "| 3 | A4, backward |" in TEXT


def test_readme_shell_commands_run_from_a_fresh_shell():
    """After ``python3 -m venv .venv`` and the pip install, nothing is on PATH: commands name
    the venv's executables (or ``make``)."""
    assert len(BASH_BLOCKS) >= 4  # the fences are ```bash: a renamed one would check nothing
    for block in BASH_BLOCKS:
        for line in block.replace("\\\n", " ").splitlines():
            command = line.split("#")[0].strip()
            if not command:
                continue
            first = command.split()[0]
            assert first in {"make", "python3"} or first.startswith(".venv/bin/"), line


def test_the_contents_list_every_section_and_each_link_finds_its_heading():
    import re

    def anchor(heading: str) -> str:  # GitHub's: lower case, punctuation dropped, - for space
        return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")

    prose = re.sub(r"```.*?```", "", TEXT, flags=re.S)  # a "# comment" in a block is no heading
    headings = [line[3:] for line in prose.splitlines() if line.startswith("## ")]
    start = TEXT.index("**Contents**")
    listed = re.findall(r"^- \[(.+)\]\(#([^)]+)\)$", TEXT[start : TEXT.index("\n## ", start)], re.M)
    assert [title for title, _ in listed] == headings
    assert all(link == anchor(title) for title, link in listed)
    # Every in-page link of the README finds a heading (of any level).
    anchors = {anchor(line.lstrip("#")) for line in prose.splitlines() if line.startswith("#")}
    missing = [link for link in re.findall(r"\]\(#([^)]+)\)", TEXT) if link not in anchors]
    assert not missing, missing
