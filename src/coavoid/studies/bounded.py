"""The torque-limit threshold of the bounded law, predicted by its theorem and measured.

``coavoid robustness --bounded`` (``docs/math.md``, Bounded torques): the paper's
example (``paper-dual-2dof``) with every joint limited to ``τ̄``, on the MuJoCo plant with
its actuators saturated at ``τ̄``, under the four controllers of
:mod:`coavoid.scenarios.limit_variants` (the bounded law, the paper's law clipped, the same
with auto gains, ``cbf-qp`` with the limits as constraints).

For each ``τ̄`` the theorem predicts whether the bounded law is guaranteed (its
assumptions, :func:`~coavoid.control.cooperative.guarantee.limits_report`); the runs
measure whether each controller was safe (no MuJoCo contact, ``φ > r``), converged and
stayed within the limits.  The predicted threshold is the smallest ``τ̄`` the theorem
covers; the measured one the smallest at which each controller was safe.

Then the bounded law under the plant's imperfections (:data:`PERTURBATIONS`: one and two
control periods of delay, masses 10 % off in the controller's model, without and with the
gravity observer) on the paper's example at :data:`PERTURBED_LIMIT` and on the built-in
``two-pandas-limits``: whether it stays safe, and the offset it converges to.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coavoid.output.files import run_metrics
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.scenarios.limit_variants import LIMIT_CONTROLLERS as CONTROLLERS
from coavoid.scenarios.limit_variants import limit_row, limited

__all__ = ["CONTROLLERS", "LIMITS", "reproduce_bounded"]

SCENARIO = "paper-dual-2dof"
"""The scenario of the study."""
LIMITS = (1000.0, 300.0, 100.0, 50.0, 30.0, 20.0, 10.0, 5.0)
"""The effort limits swept [N m], every joint."""
DURATION = 20.0
"""Simulated time of a run [s]."""
QUICK_DURATION = 1.0
"""``--quick``: the simulated time, far from convergence (for tests)."""
OBSERVER_SHARE = 0.15
"""``controller.gravity_observer`` of the runs with the gravity observer."""
_OBSERVER = {"gravity_observer": OBSERVER_SHARE}
PERTURBATIONS: tuple[tuple[str, dict[str, Any], dict[str, Any]], ...] = (
    ("nominal", {}, {}), ("delay 1 period", {"delay_periods": 1}, {}),
    ("delay 2 periods", {"delay_periods": 2}, {}), ("masses +10 %", {"mass_factor": 1.1}, {}),
    ("masses -10 %", {"mass_factor": 0.9}, {}),
    ("masses +10 %, gravity observer", {"mass_factor": 1.1}, _OBSERVER),
    ("masses -10 %, gravity observer", {"mass_factor": 0.9}, _OBSERVER),
    ("nominal, gravity observer", {}, _OBSERVER))
"""The ``[plant]`` imperfections the bounded law is run under, and the ``[controller]``
keys it is run with (the gravity observer, ``docs/math.md``, A model error)."""
PERTURBED_LIMIT = 300.0
"""The paper example's limit [N m] for the perturbations (where the law converges)."""
PERTURBED_SCENARIOS = (("paper-dual-2dof", 20.0), ("two-pandas-limits", 70.0))
"""The scenarios of the perturbations and their simulated time [s]."""

def _threshold(rows: Sequence[dict[str, Any]], key: str) -> float | None:
    """The smallest limit from which up every larger one had ``key`` true (None: none)."""
    best = None
    for r in sorted(rows, key=lambda r: -r["torque_limit"]):
        if not r[key]:
            break
        best = r["torque_limit"]
    return best


def reproduce_bounded(out: Path, *, quick: bool = False, progress: bool = True) -> Path:
    """Run the study and write ``bounded.md`` and ``summary.json`` into ``out``.

    Args:
        out: The output directory (created).
        quick: Two limits and :data:`QUICK_DURATION` (for tests; its convergence
            verdicts mean nothing).
        progress: Print one line per run on stderr.

    Returns:
        The path of ``bounded.md``.
    """
    import sys

    out.mkdir(parents=True, exist_ok=True)
    base = load_scenario(SCENARIO)
    limits = (LIMITS[0], LIMITS[-1]) if quick else LIMITS
    duration = QUICK_DURATION if quick else DURATION
    rows = []
    start = time.perf_counter()
    for limit in limits:
        for controller in CONTROLLERS:
            setup = build(limited(base, controller, limit, duration))
            row = limit_row(controller, limit, setup, run_metrics(setup.run()))
            rows.append(row)
            if progress:
                print(f"bounded: {controller}, {limit:g} N m: {row['status']}, safe "
                      f"{row['safe']}, converged {row['converged']}", file=sys.stderr)
    bounded = [r for r in rows if r["controller"] == "bounded"]
    thresholds = {
        "predicted": _threshold(bounded, "predicted_guaranteed"),
        **{f"safe: {c}": _threshold([r for r in rows if r["controller"] == c], "safe")
           for c in CONTROLLERS},
        **{f"converged: {c}": _threshold([r for r in rows if r["controller"] == c],
                                         "converged") for c in CONTROLLERS},
    }
    perturbed = []
    for name, length in PERTURBED_SCENARIOS:
        for label, plant, ctl in PERTURBATIONS[:2] if quick else PERTURBATIONS:
            s = (limited(base, "bounded", PERTURBED_LIMIT, length) if name == SCENARIO
                 else load_scenario(name))
            s = s.replace(plant=plant, controller=ctl,
                          duration=QUICK_DURATION if quick else length)
            setup = build(s)
            row = limit_row("bounded", PERTURBED_LIMIT if name == SCENARIO else math.nan, setup,
                       run_metrics(setup.run()))
            row.update(scenario=name, perturbation=label, duration=s.duration)
            perturbed.append(row)
            if progress:
                print(f"bounded: {name}, {label}: {row['status']}, safe {row['safe']}, "
                      f"final error {row['final_error']:.3g} rad", file=sys.stderr)
    summary = {"scenario": SCENARIO, "duration": duration, "quick": quick,
               "limits": list(limits), "thresholds": thresholds, "rows": rows,
               "perturbed": perturbed, "wall_time_s": time.perf_counter() - start}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    report = out / "bounded.md"
    report.write_text(_markdown(summary))
    return report


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _markdown(summary: dict[str, Any]) -> str:
    th = summary["thresholds"]
    lines = [
        "# The bounded law's torque-limit threshold: predicted and measured",
        "",
        f"`{summary['scenario']}` with every joint limited to τ̄, on the MuJoCo plant with "
        "its actuators saturated at τ̄, "
        f"{summary['duration']:g} s per run (`coavoid robustness --bounded`; "
        "`docs/math.md`, Bounded torques). *bounded*: `limits = \"urdf\"`, "
        "`gains = \"auto\"`; *paper, saturated*: the paper's law and gains, clipped by "
        "the actuators; *auto, saturated*: the paper's law with the auto gains, clipped; "
        "*cbf-qp*: the CBF-QP filter with \\|u\\| ≤ τ̄ as constraints (on u, without "
        "the gravity compensation), clipped.",
        "",
        f"- Predicted: the theorem covers the bounded law down to τ̄ = "
        f"{_fmt(th['predicted'])} N m.",
    ]
    for c in CONTROLLERS:
        mine = [r for r in summary["rows"] if r["controller"] == c]
        unsafe = [_fmt(r["torque_limit"]) for r in mine if not r["safe"]]
        unconv = [_fmt(r["torque_limit"]) for r in mine if not r["converged"]]
        lines.append(f"- Measured, {c}: safe from the top down to "
                     f"{_fmt(th['safe: ' + c])} N m (not safe at: "
                     f"{', '.join(unsafe) or 'none'}), converged from the top down to "
                     f"{_fmt(th['converged: ' + c])} N m (not converged at: "
                     f"{', '.join(unconv) or 'none'}).")
    lines += ["", "| τ̄ [N m] | controller | guaranteed (predicted) | level [J] | safe | "
              "contacts | min φ [m] | converged | t_conv [s] | final error [rad] | "
              "max \\|u+G\\|/τ̄ | applied/τ̄ | max \\|q̇\\|/v̄ |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in summary["rows"]:
        lines.append(
            f"| {_fmt(r['torque_limit'])} | {r['controller']} | "
            f"{_fmt(r['predicted_guaranteed'])} | {_fmt(r['level'])} | {_fmt(r['safe'])} | "
            f"{_fmt(r['plant_contacts'])} | {_fmt(r['min_distance'])} | "
            f"{_fmt(r['converged'])} | {_fmt(r['convergence_time'])} | "
            f"{_fmt(r['final_error'])} | {_fmt(r['max_torque_ratio'])} | "
            f"{_fmt(r['plant_max_torque_ratio'])} | {_fmt(r['max_velocity_ratio'])} |")
    lines += ["", "A dash: not applicable (no prediction for the unbounded law; no "
              "velocity limit in this scenario).", ""]
    if summary.get("perturbed"):
        lines += ["## The bounded law under the plant's imperfections", "",
                  f"`{SCENARIO}` at τ̄ = {PERTURBED_LIMIT:g} N m and the built-in "
                  "`two-pandas-limits` (its URDF limits), on MuJoCo with the actuators "
                  "saturated, with a delay of whole control periods (`plant.delay_periods`) "
                  "or the controller's model masses 10 % off (`plant.mass_factor`, the "
                  "plant keeps the truth), without and with the gravity observer "
                  f"(`controller.gravity_observer = {OBSERVER_SHARE:g}`). The final error is "
                  "the offset a run settles at.",
                  "", "| scenario | imperfection | s | safe | contacts | min φ [m] | "
                  "converged | t_conv [s] | final error [rad] | max \\|u+G\\|/τ̄ | "
                  "max \\|q̇\\|/v̄ | guaranteed (run) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in summary["perturbed"]:
            lines.append(
                f"| {r['scenario']} | {r['perturbation']} | {_fmt(r['duration'])} | "
                f"{_fmt(r['safe'])} | {_fmt(r['plant_contacts'])} | "
                f"{_fmt(r['min_distance'])} | {_fmt(r['converged'])} | "
                f"{_fmt(r['convergence_time'])} | {_fmt(r['final_error'])} | "
                f"{_fmt(r['max_torque_ratio'])} | {_fmt(r['max_velocity_ratio'])} | "
                f"{_fmt(r['limits_guaranteed'])} |")
        lines.append("")
    return "\n".join(lines)
