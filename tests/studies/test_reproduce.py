"""`coavoid reproduce paper` end to end (quick mode): every promised file, a claims table
whose verdicts are pinned (a reversed claim fails), each with the margin it rests on, and
the paper's own distance rate as an option of the law (docs/math.md, Correction 1)."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coavoid.cli import main
from coavoid.control.options import GOAL_TOL
from coavoid.errors import InputError
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.studies import reproduce
from coavoid.studies.reproduce import CLAIM_TOL, TIMING_MARGIN

VERDICTS = {"holds", "partly", "does not hold", "not yet measured", "partly measured"}

EXPECTED = {"1": "holds", "2": "holds", "3": "does not hold", "4": "partly", "5": "holds",
            "6": "partly"}
"""The verdicts the measurements support (docs/reproduction/report.md); a change of any
of them must be a deliberate change of this table."""


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "paper", "--out", str(out), "--quick", "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def summary(reproduction: Path) -> dict[str, Any]:
    return json.loads((reproduction / "summary.json").read_text())


def test_files(reproduction: Path) -> None:
    report = (reproduction / "report.md").read_text()
    for fig in ("fig2_joint_angles", "fig3_paths_without_avoidance", "fig4_paths_with_avoidance",
                "fig5_distance", "fig6_relative_velocity", "lyapunov", "weight", "step_study",
                "deadlock", "remark1_distance"):
        path = reproduction / "figures" / f"{fig}.png"
        assert path.stat().st_size > 5000, fig
        assert f"figures/{fig}.png" in report
    for kind in ("none", "distance-only", "apf", "cooperative"):
        m = json.loads((reproduction / "runs" / f"paper-{kind}" / "metrics.json").read_text())
        assert m["status"] == ("collision" if kind == "none" else "ok")
    html = (reproduction / "report.html").read_text()  # written by the command
    assert "Claims" in html and "fig5_distance" in html
    for section in ("### The time scale", "The paper's own distance rate",
                    "Claim 3: a sweep", "Claim 4: energy"):
        assert section in report


def test_verdicts_are_pinned(summary: dict[str, Any]) -> None:
    claims = summary["claims"]
    assert [c["n"] for c in claims] == list(EXPECTED)
    assert all(c["verdict"] in VERDICTS for c in claims)
    assert {c["n"]: c["verdict"] for c in claims} == EXPECTED


def test_claim1_safety_margin(summary: dict[str, Any]) -> None:
    r = 0.1
    adaptive, paper = summary["paper_adaptive"], summary["paper"]
    # the accurate solution keeps a clear margin above r; without avoidance it collides
    assert adaptive["cooperative"]["min_distance"] > r + 0.03
    assert paper["none"]["collided"]
    coarse = [s for s in summary["step_study"] if s["integrator"] == "rk4" and s["dt"] == 0.01]
    assert coarse and all(s["status"] == "diverged" for s in coarse)


def test_claim2_uses_the_project_tolerance_and_remark1_condition(summary: dict[str, Any]
                                                                  ) -> None:
    paper = summary["paper"]["cooperative"]
    assert paper["goal_tol"] == GOAL_TOL  # the scenario sets none: the default
    assert paper["converged"] and paper["final_error"] <= GOAL_TOL
    rem = {(x["case"], x["controller"]): x for x in summary["remark1"]}
    receding = rem[("receding to the goals", "cooperative")]
    approaching = rem[("approaching the goals", "cooperative")]
    # the Remark's case: W off at the goal, converged; the excluded case: W stays on
    assert receding["W_final"] == 0.0 and receding["final_error"] <= GOAL_TOL
    assert approaching["W_final"] > 0.0
    evidence = summary["claims"][1]["evidence"]
    assert "not counted against the claim" in evidence and "within 0.001 rad" in evidence


def test_claim3_margin_and_sweep(summary: dict[str, Any]) -> None:
    ad = summary["paper_adaptive"]
    # the cooperative law keeps the arms farther apart, by more than 1 cm
    assert ad["cooperative"]["min_distance"] - ad["distance-only"]["min_distance"] > 0.01
    # ... and acts for a smaller share of the time (the paper's argument)
    assert ad["cooperative"]["avoidance_active_fraction"] \
        < 0.5 * ad["distance-only"]["avoidance_active_fraction"]
    sweep = summary["claim3_sweep"]
    assert len(sweep) == 9
    both = [x for x in sweep if all(x[k]["status"] == "ok" and not x[k]["collided"]
                                    for k in ("cooperative", "distance-only"))]
    assert both
    # at no setting with both laws safe does the cooperative law pass closer
    assert all(x["cooperative"]["min_distance"] >= x["distance-only"]["min_distance"]
               for x in both)


def test_claim4_after_the_window(summary: dict[str, Any]) -> None:
    ad = summary["paper_adaptive"]
    c, d, a = (ad[k] for k in ("cooperative", "distance-only", "apf"))
    window = summary["claim4_window_s"]
    assert 0.02 < window < 0.08  # avoidance first acts tens of ms into the motion
    # the start-up transient, the same for every controller, holds most of the energy
    assert min(x["energy_share_before"] for x in (c, d, a)) > 0.9
    # after it: less energy and a smaller torque rate, by far more than the tolerance
    assert c["energy_after"] < (1 - 3 * CLAIM_TOL) * min(d["energy_after"], a["energy_after"])
    assert c["torque_rate_after"] < 0.5 * min(d["torque_rate_after"], a["torque_rate_after"])
    # but no less interference with the task than distance-only, and more avoidance energy
    assert abs(c["convergence_time"] / d["convergence_time"] - 1) <= CLAIM_TOL
    assert abs(c["path_deviation_max"] / d["path_deviation_max"] - 1) <= CLAIM_TOL
    assert c["avoidance_energy"] > (1 + CLAIM_TOL) * d["avoidance_energy"]


def test_claim5_margin(summary: dict[str, Any]) -> None:
    timing = summary["timing"]
    assert timing["evaluations"] > 100
    assert timing["cbf-qp_ratio"] > 1 + TIMING_MARGIN
    coop = summary["paper"]["cooperative"]["step_time_us"]
    assert summary["paper_optimisation"]["mpc"]["step_time_us"] > 10 * coop


def test_time_scale(summary: dict[str, Any]) -> None:
    by = {(r["reading"], r["controller"]): r for r in summary["time_scale"]}
    assert by[("eq11", "cooperative")]["convergence_time"] < 2.0  # not the figures' 8 s
    s5 = by[("section5", "none")]
    assert s5["duration"] == 40.0 and 8.0 < s5["first_contact"] < 40.0
    assert by[("section5", "cooperative")]["error_at_8s"] > 0.5
    rows = {(r["reading"], r["controller"]): r for r in summary["kp_readings"]}
    assert rows[("eq11", "none")]["collided"]
    assert not rows[("section5", "none")]["collided"]


def test_phidot_forms_measured(summary: dict[str, Any]) -> None:
    rows = {(m["form"], m["dt"]): m for m in summary["phidot_forms"]}
    assert set(rows) == {(f, dt) for f in ("true", "paper") for dt in (1e-3, 5e-4)}
    paper = rows[("paper", 5e-4)]
    assert paper["status"] == "ok" and paper["samples_inside_R"] > 0
    # the two rates differ on this example (the arms' Jacobians differ)
    assert paper["rate_max_difference"] > 0.01


def _paper_setup(form: str) -> Any:
    setup = build(load_scenario("paper-dual-2dof"))
    return dataclasses.replace(setup, controller=dataclasses.replace(setup.controller,
                                                                     phidot_form=form))


def test_paper_rate_equals_true_rate_for_equal_jacobians() -> None:
    true, paper = _paper_setup("true"), _paper_setup("paper")
    cell = true.cell
    q1 = np.array([1.2, 0.9])
    rng = np.random.default_rng(3)
    # the same joint angles on bases 0.3 m apart: equal Jacobians, g_j = -g_i
    same = cell.state(np.r_[q1, q1], rng.normal(size=4))
    assert np.allclose(same.grad[0, :2], -same.grad[0, 2:])
    for st in (same, cell.state(np.r_[q1, q1], -np.abs(rng.normal(size=4)))):
        np.testing.assert_allclose(paper.controller(st).u, true.controller(st).u, rtol=1e-12,
                                   atol=1e-9)
    # different Jacobians: some velocity makes the two laws differ
    other = [cell.state(np.r_[q1, q1 + [0.3, -0.5]], rng.normal(size=4)) for _ in range(20)]
    assert any(not np.allclose(paper.controller(st).u, true.controller(st).u)
               for st in other if st.phi[0] < cell.R[0])


def test_paper_rate_refused_where_it_cannot_apply() -> None:
    with pytest.raises(InputError, match="phidot_form"):
        _paper_setup("exact")
    setup = _paper_setup("paper")
    with pytest.raises(InputError, match="rk4"):
        setup.simulate(integrator="adaptive", duration=0.01)


def _recompute(s: dict[str, Any]) -> dict[str, str]:
    claims = reproduce._claims(
        s["paper"], s["paper_adaptive"], s["step_study"], s["kp_readings"],
        s["deadlock"]["runs"], s["deadlock"]["none"], s["remark1"],
        s["deadlock"]["stall_balance"], s["paper_optimisation"],
        extra={"window": s["claim4_window_s"], "half_ms": s["paper_adaptive_half_ms"],
               "sweep": s["claim3_sweep"], "timing": s["timing"]})
    return {c["n"]: c["verdict"] for c in claims}


def test_verdicts_follow_the_numbers(summary: dict[str, Any]) -> None:
    assert _recompute(summary) == EXPECTED
    # reverse the measurements a claim rests on: its verdict must change
    flipped = copy.deepcopy(summary)
    ad = flipped["paper_adaptive"]
    ad["cooperative"]["min_distance"] = 0.5 * ad["distance-only"]["min_distance"]
    for x in flipped["claim3_sweep"]:
        x["cooperative"]["min_distance"] = 0.5 * x["distance-only"]["min_distance"]
    ad["cooperative"]["energy_after"] = 2.0 * ad["distance-only"]["energy_after"]
    ad["cooperative"]["torque_rate_after"] = 2.0 * ad["distance-only"]["torque_rate_after"]
    flipped["timing"]["cbf-qp_ratio"] = 1.0
    flipped["remark1"] = [dict(x, final_error=0.1, converged=False)
                          if x["case"] == "receding to the goals" else x
                          for x in flipped["remark1"]]
    got = _recompute(flipped)
    assert got["3"] == "holds"
    assert got["4"] == "does not hold"
    assert got["5"] == "partly"  # the MPC is still far dearer; the CBF-QP now the same
    assert got["2"] == "partly"
