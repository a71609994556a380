"""The ```python blocks of the scripting guides and the README run as written (in order,
one process per page, so a block may use the names of the blocks above it) and print what
the page says they print: the output a ``print(...)  # comment`` line promises in its
comment, and the facts the page states about the other printed lines (CLAIMS)."""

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
#: page -> regular expressions, each must match a whole line of the page's output
CLAIMS: dict[str, list[str]] = {
    # the run: status ok, min distance (4 decimals), converged, V never rose
    "docs/api.md": [r"ok 0\.1\d{3} True True",
                    # five steps of the user's loop: t = 4 dt, V-dot < 0 and vdot_ok
                    r"0\.004 [\d.e+]+ -[\d.e+]+ True [\d.]+ 0\.1 arm0-arm1 \[[\d.e+ ]+\]",
                    r"\('cooperative', .*'cbf-qp', 'mpc'\)"],
    # the Panda has 7 arm joints; the two-arm run ends ok, farther apart than r = 0.04 m
    "docs/urdf.md": [r"7 \('panda_joint1', 'panda_joint2'\) Franka Panda; .*",
                     r"\d+ panda:\w+-ur5:\w+", r"ok 0\.(0[4-9]|[1-9])\d*"],
    # the paper example's closest approach, beyond r = 0.1 m
    "README.md": [r"0\.1[1-9]\d*"],
}
#: ``print(...)  # comment`` lines whose comment describes the output instead of showing it
PROSE_COMMENTS = {"torques to send, the certificate"}


def promised_output(block: str) -> list[str]:
    """The outputs promised by the ``print(...)   # output`` lines of a block."""
    return [c.strip() for c in re.findall(r"^\s*print\(.*\)\s+#\s*(.+)$", block, re.M)
            if c.strip() not in PROSE_COMMENTS]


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
    assert promised_output("x = f()   # no print\nprint(x)   # 4 ['a-b']\nprint(y)\n") == [
        "4 ['a-b']"]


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
    lines = [line.strip() for line in proc.stdout.splitlines()]
    promised = [c for b in blocks for c in promised_output(b)]
    assert promised or page == "README.md"
    for text in promised:
        assert text in lines, f"the page promises {text!r}; the blocks printed:\n{proc.stdout}"
    for pattern in CLAIMS[page]:
        assert any(re.fullmatch(pattern, line) for line in lines), \
            f"{pattern!r} matches no line of:\n{proc.stdout}"


def test_pages_quote_the_reproductions_own_verdicts() -> None:
    """A page that cites a claim of the reproduction quotes the verdict it reports."""
    import json

    claims = json.loads((ROOT / "docs/reproduction/summary.json").read_text())["claims"]
    verdicts = {c["n"]: c["verdict"] for c in claims}
    cited = [(page.relative_to(ROOT), n, verdict)
             for page in sorted((ROOT / "docs").rglob("*.md"))
             for n, verdict in re.findall(
                 r"\[the reproduction's claim (\d+)\]\([^)]*\):\s*`([^`]+)`",
                 page.read_text())]
    assert cited, "no page cites the reproduction's claims any more"
    wrong = [(str(page), n, verdict, verdicts.get(n)) for page, n, verdict in cited
             if verdicts.get(n) != verdict]
    assert not wrong


def test_the_campaign_and_the_reproduction_say_which_energy_they_compare() -> None:
    """Claim 4: the campaign compares the whole run's energy, start-up transient included;
    the reproduction compares after that transient, and both say so."""
    import json

    claims = json.loads((ROOT / "docs/reproduction/summary.json").read_text())["claims"]
    claim4 = next(c for c in claims if c["n"] == "4")
    assert "start-up transient" in claim4["evidence"]
    assert re.search(r"Compared over t >= [\d.]+ s", claim4["evidence"])
    summaries = [md.read_text() for md in sorted((ROOT / "docs/campaigns").glob("*/summary.md"))]
    assert any("(claim 4" in text for text in summaries)
    for text in summaries:
        if "(claim 4" in text:
            assert "start-up transient included (claim 4; the reproduction compares after it)" \
                in text
