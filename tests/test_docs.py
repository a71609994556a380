"""The ```python blocks of the scripting guides and the README run as written (in order,
one process per page, so a block may use the names of the blocks above it)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: page -> the least number of python blocks it has (so that a lost fence fails)
PAGES = {"docs/api.md": 3, "docs/urdf.md": 3, "README.md": 2}


def python_blocks(text: str) -> list[str]:
    """The ```python blocks of a Markdown page, dedented (blocks inside list items)."""
    blocks = []
    for m in re.finditer(r"^( *)```python\n(.*?)^\1```", text, re.S | re.M):
        indent = len(m.group(1))
        blocks.append("".join(line[indent:] for line in m.group(2).splitlines(True)))
    return blocks


def test_blocks_are_found() -> None:
    blocks = python_blocks("x\n```python\na = 1\n```\n  ```python\n  b = 2\n  ```\n")
    assert blocks == ["a = 1\n", "b = 2\n"]


@pytest.mark.parametrize("page", PAGES)
def test_page_code_runs(page: str, tmp_path: Path) -> None:
    blocks = python_blocks((ROOT / page).read_text())
    assert len(blocks) >= PAGES[page]
    script = tmp_path / "page.py"
    script.write_text("\n".join(blocks))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src")] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
