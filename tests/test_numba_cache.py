"""coavoid's numba cache folder is named by a hash of its sources
(coavoid.model.cache.configure_numba), so that an edit never loads machine code compiled
from the old sources."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import coavoid

PRINT = "import coavoid, os; print(os.environ['NUMBA_CACHE_DIR'])"


def _folder(tmp_path: Path, pythonpath: str | None = None, **env: str) -> str:
    environ = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    environ.update(COAVOID_CACHE_DIR=str(tmp_path / "cache"), **env)
    if pythonpath is not None:
        environ["PYTHONPATH"] = pythonpath
    out = subprocess.run([sys.executable, "-c", PRINT], env=environ, check=True,
                         capture_output=True, text=True, cwd=tmp_path)
    return out.stdout.strip()


def test_the_folder_is_named_by_the_sources_and_changes_with_them(tmp_path) -> None:
    copy = tmp_path / "src" / "coavoid"
    shutil.copytree(Path(coavoid.__file__).parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    before = _folder(tmp_path, pythonpath=str(copy.parent))
    assert before.startswith(str(tmp_path / "cache" / "numba"))
    assert _folder(tmp_path, pythonpath=str(copy.parent)) == before  # stable
    law = copy / "control" / "cooperative" / "law.py"
    law.write_text(law.read_text() + "\n# an edit\n")
    after = _folder(tmp_path, pythonpath=str(copy.parent))
    assert after != before and Path(after).parent == Path(before).parent


def test_a_folder_the_user_chose_wins(tmp_path) -> None:
    mine = str(tmp_path / "mine")
    assert _folder(tmp_path, NUMBA_CACHE_DIR=mine) == mine
