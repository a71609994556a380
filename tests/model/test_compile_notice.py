"""The line that says numba is compiling (``coavoid.model.compile_notice``): written when a
kernel compiles (an empty numba cache), not when it loads from a warm cache, and the
cache-index check that a parent process uses for its workers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from coavoid.model import compile_notice

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import sys
from coavoid.model.compile_notice import announce_compiles, cold_kernels
from coavoid.model.geometry import points
print("cold before:", len(cold_kernels([points])), file=sys.stdout)
announce_compiles()
import numpy as np
points.right_of(np.array([0.0, 1.0, 0.0]))  # one small kernel: compiled or loaded
print("cold after:", len(cold_kernels([points])), file=sys.stdout)
"""


def _run(cache: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), COAVOID_COMPILE_NOTICE="1",
               PYTHONPATH=os.pathsep.join([str(ROOT / "src"),
                                           os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env=env, timeout=300, check=True)


def test_line_on_the_first_compile_only(tmp_path: Path) -> None:
    cold = _run(tmp_path / "numba")  # an empty cache: the kernel compiles
    assert cold.stderr.count(compile_notice.notice()) == 1, cold.stderr
    before, after = _counts(cold.stdout)
    assert before >= 2 and after == before - 1  # every kernel of points cold; right_of cached
    warm = _run(tmp_path / "numba")  # the same cache, warm: loaded, no line
    assert compile_notice.notice() not in warm.stderr, warm.stderr
    assert _counts(warm.stdout)[0] == after


def _counts(stdout: str) -> tuple[int, int]:
    """The ``cold before`` and ``cold after`` counts the script printed."""
    got = dict(line.rsplit(": ", 1) for line in stdout.splitlines() if line.startswith("cold"))
    return int(got["cold before"]), int(got["cold after"])


def test_quiet_unless_a_terminal(monkeypatch, capsys) -> None:  # noqa: ANN001
    """A captured stderr (a log, a test) gets no extra line unless asked for."""
    monkeypatch.setitem(compile_notice._state, "said", False)
    monkeypatch.delenv(compile_notice.ENV, raising=False)
    compile_notice._say()
    assert capsys.readouterr().err == ""
    monkeypatch.setitem(compile_notice._state, "said", False)
    monkeypatch.setenv(compile_notice.ENV, "1")
    compile_notice._say()
    compile_notice._say()  # once per process
    assert capsys.readouterr().err == compile_notice.notice() + "\n"
    monkeypatch.setitem(compile_notice._state, "said", False)
    monkeypatch.setenv(compile_notice.ENV, "0")
    compile_notice._say()
    assert capsys.readouterr().err == ""
