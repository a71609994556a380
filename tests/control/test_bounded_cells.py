"""The built-in cells within the robots' own limits, run to their end (issue 15).

``two-pandas-limits`` and ``three-arms-limits`` on MuJoCo with the actuators saturated
at the URDF's efforts, under the bounded-torque law with auto gains: safe (0 contacts,
φ > r), converged, every torque and speed within its limit and the theorem's guarantee
kept.  Each takes one to three minutes, so they are ``slow`` (``make test-slow``); the
default run covers the same scenarios up to their closest approach
(``tests/studies/test_robustness.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from coavoid.cli import main


@pytest.mark.slow
@pytest.mark.parametrize("name", ["two-pandas-limits", "three-arms-limits"])
def test_bounded_cell_is_safe_converges_and_keeps_its_limits(name: str,
                                                             tmp_path: Path) -> None:
    assert main(["run", name, "--out", str(tmp_path), "--no-figures"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "ok", m["message"]
    assert m["plant_contacts"] == 0 and not m["collided"]
    assert m["converged"], m["final_error"]
    assert m["max_torque_ratio"] <= 1.0 and m["plant_max_torque_ratio"] <= 1.0
    assert m["max_velocity_ratio"] <= 1.0
    assert m["limits_guaranteed"] is True
