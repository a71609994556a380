"""Every script in examples/ runs as a user runs it (``python examples/X.py OUTDIR``, in a
subprocess) and prints what it claims.  The glob picks up examples added later."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))

# key output of the examples that promise something (regular expressions, each must match)
EXPECTED: dict[str, list[str]] = {
    "paper_example": [r"status ok: closest approach 0\.14\d\d m"],
    "three_arms": [r"status ok, .* converged True"],
    "quickstart": [r"status ok: closest approach 0\.1471 m \(r = 0\.1 m\)",
                   r"converged True at t = 0\.7\d+ s", r"wrote .*metrics\.json"],
    "own_urdf_arms": [r"panda: 7 joints, ur5: 6 joints; \d+ capsule pairs",
                      r"status ok: closest approach 0\.0[4-9]\d* m \(r = 0\.04 m\)"],
    "control_loop_1khz": [r"t = 0\.000 s +V = +1\.713e\+04",
                          r"closest approach 0\.1[0-9]+ m, V-dot <= 0 at every step: True",
                          r"step compute time: median \d+ us"],
    "compare_controllers": [r"cooperative +ok +0\.1471", r"none +collision"],
    "animate_run": [r"status ok: closest approach 0\.14\d\d m at t = 0\.\d+ s",
                    r"wrote .*paper\.gif: \d+ frames at 25 fps, [\d.]+ s \(half speed\)"],
    "html_report": [r"status ok: min distance 0\.14\d\d m, converged True; \d+ kB",
                    r"report: file://.*report\.html"],
    "campaign_small": [r"campaign small: 16 new runs",
                       r"cooperative +8 runs: collision rate 0\.00",
                       r"none +8 runs: collision rate", r"summary: .*summary\.md"],
}
OUTPUTS = {"quickstart": "metrics.json", "own_urdf_arms": "metrics.json",
           "control_loop_1khz": "certificate.csv", "compare_controllers": "compare.csv",
           "campaign_small": "summary.json", "animate_run": "paper.gif",
           "html_report": "report.html"}


def check_animate_run(out: Path, stdout: str) -> None:
    """The GIF holds the frames the script says, and 1.2 s at half speed lasts 2.4 s."""
    from PIL import Image

    m = re.search(r"(\d+) frames at ([\d.]+) fps, ([\d.]+) s", stdout)
    assert m
    frames, fps, seconds = int(m[1]), float(m[2]), float(m[3])
    with Image.open(out / "paper.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == frames
    assert abs(seconds - frames / fps) < 0.01
    assert abs(seconds - 2 * 1.2) <= 1 / fps


def check_html_report(out: Path, stdout: str) -> None:
    """The page is as large as the script says and shows the run's own metrics."""
    import json

    m = re.search(r"min distance ([\d.]+) m, converged (\w+); (\d+) kB", stdout)
    assert m
    page = out / "report.html"
    assert page.stat().st_size // 1024 == int(m[3])
    metrics = json.loads((out / "metrics.json").read_text())
    assert f"{metrics['min_distance']:.4f}" == m[1] and str(metrics["converged"]) == m[2]
    html = page.read_text()
    assert repr(metrics["min_distance"]) in html and 'data-level="ok"' in html


CHECKS = {"animate_run": check_animate_run, "html_report": check_html_report}


def test_there_are_examples() -> None:
    assert {p.stem for p in EXAMPLES} >= set(EXPECTED)


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(path: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    # this checkout's package first, whatever the working directory or installed copy
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src")] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    proc = subprocess.run([sys.executable, str(path), str(out)], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    for pattern in EXPECTED.get(path.stem, []):
        assert re.search(pattern, proc.stdout), f"{pattern!r} not in:\n{proc.stdout}"
    if path.stem in OUTPUTS:
        assert (out / OUTPUTS[path.stem]).stat().st_size > 0
    if path.stem in CHECKS:
        CHECKS[path.stem](out, proc.stdout)
