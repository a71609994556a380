"""``coavoid reproduce deadlocks``: convergence with and without deadlock handling.

Does each multi-arm scenario converge without deadlock handling, with the workless
perturbation alone, and with each detour supervisor, and how long does the escape take?
The perturbation and the detours are described in ``docs/math.md`` (The law); the
measured report is ``docs/deadlocks/report.md``.

Every scenario is run under seven variants that differ only in the deadlock handling:

* ``none``          no avoidance at all (shows that the scenario is a real conflict);
* ``plain``         the cooperative law without perturbation or detour (``mu_eps = 0``);
* ``perturbation``  the workless perturbation ``u_eps`` with the stall detector only;
* ``deflect``       perturbation and the deflecting detour supervisor;
* ``yield``         perturbation and priority yielding;
* ``escalate``      perturbation and the escalating supervisor (deflect, yield, waypoint);
* ``default``       the scenario's deadlock keys at their defaults, so that
  ``deadlock = "auto"`` chooses them (:mod:`coavoid.control.cooperative.deadlock`).

Every run counts the remedies its supervisor took (``detour-start``, ``yield-start`` and
``waypoint-start`` events), so the report shows each stage's share.

The escape time of a run is the time from the first stall (the first sample at which
the stall detector's amplitude is positive) to convergence.
"""

from __future__ import annotations

import dataclasses
import platform
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from coavoid._version import __version__
from coavoid.output.files import write_json
from coavoid.output.format import format_value as _fmt
from coavoid.output.format import markdown_table as _table
from coavoid.scenarios import Scenario, load_scenario
from coavoid.scenarios.build import build
from coavoid.scenarios.schema import ControllerSpec
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.simulate import SimulationResult

SCENARIOS = ("mirror-deadlock", "two-pandas-crossing", "three-arms-mixed",
             "four-planar-3link")
"""The built-in scenarios of the study."""
VARIANTS = ("none", "plain", "perturbation", "deflect", "yield", "escalate", "default")
"""The deadlock-handling variants, in the order of the report (see the module docstring)."""
#: simulated time of each run [s] (long enough for the slowest escape measured)
DURATION = {"mirror-deadlock": 10.0, "two-pandas-crossing": 30.0,
            "three-arms-mixed": 20.0, "four-planar-3link": 30.0}
#: used where a scenario itself leaves the perturbation or the detours off
DEFAULT_MU_EPS = 5.0
DEFAULT_STEP = 0.5
YIELD_TIMEOUT = 10.0
QUICK_DURATION = 3.0
DEADLOCK_KEYS = ("deadlock", "mu_eps", "k_eps", "deadlock_detector", "detour_step",
                 "detour_mode", "detour_timeout", "stall_speed")
"""The keys the ``default`` variant resets (``deadlock = "auto"`` fills them)."""


def variant(s: Scenario, name: str) -> Scenario:
    """Return scenario ``s`` with the deadlock handling of variant ``name``.

    Where ``s`` leaves the perturbation or the detours off, the variants use
    ``mu_eps =`` :data:`DEFAULT_MU_EPS` and ``detour_step =`` :data:`DEFAULT_STEP`; the
    perturbation variants use the stall detector and ``k_eps <= mu_eps / 2``, ``yield``
    a detour timeout of at least :data:`YIELD_TIMEOUT`.

    Args:
        s: A scenario.
        name: One of :data:`VARIANTS` (see the module docstring).

    Returns:
        The scenario with its controller replaced accordingly.

    Raises:
        ValueError: For an unknown variant.
    """
    c = s.controller
    mu = c.mu_eps if c.mu_eps > 0 else DEFAULT_MU_EPS
    step = c.detour_step if c.detour_step > 0 else DEFAULT_STEP
    if name == "default":  # the deadlock keys at their defaults: the default handling
        d = ControllerSpec()
        return s.replace(controller={k: getattr(d, k) for k in DEADLOCK_KEYS})
    if name == "none":
        return s.replace(controller=dict(kind="none", mu_eps=0.0, detour_step=0.0,
                                         deadlock="given"))
    if name == "plain":
        return s.replace(controller=dict(kind="cooperative", mu_eps=0.0, detour_step=0.0,
                                         deadlock="given"))
    base = dict(kind="cooperative", mu_eps=mu, k_eps=min(c.k_eps, 0.5 * mu),
                deadlock_detector="stall", deadlock="given")
    if name == "perturbation":
        return s.replace(controller=dict(base, detour_step=0.0))
    if name == "deflect":
        timeout = c.detour_timeout if c.detour_mode == "deflect" else 2.0
        return s.replace(controller=dict(base, detour_step=step, detour_mode="deflect",
                                         detour_timeout=timeout))
    if name in ("yield", "escalate"):
        return s.replace(controller=dict(base, detour_step=step, detour_mode=name,
                                         detour_timeout=max(c.detour_timeout, YIELD_TIMEOUT)))
    raise ValueError(f"unknown variant {name!r}")


STAGES = (("deflect", "detour-start:"), ("yield", "yield-start:"),
          ("waypoint", "waypoint-start:"))
"""The supervisor's remedies and the prefix of the event that starts each."""


def stage_counts(events: list[tuple[float, str]]) -> dict[str, int]:
    """Count the remedies a run's supervisor took, by stage (see :data:`STAGES`).

    Args:
        events: The run's ``(t, label)`` events.

    Returns:
        ``{stage: count}`` for every stage of :data:`STAGES`.
    """
    return {stage: sum(lab.startswith(prefix) for _, lab in events)
            for stage, prefix in STAGES}


def _row(scenario: str, name: str, res: SimulationResult, m: dict[str, Any]) -> dict[str, Any]:
    amp = np.any(res.eps_amp > 0, axis=1) if res.eps_amp.size else np.zeros(0, bool)
    t_stall = float(res.t[np.argmax(amp)]) if amp.any() else None
    conv = m["convergence_time"] if m["converged"] else None
    v0 = m["lyapunov_initial"] or 1.0
    rise = m["lyapunov_max_increase_between_switches"]
    return {
        "scenario": scenario, "variant": name, "status": m["status"],
        "min_distance": m["min_distance"], "r": float(np.min(res.cell.r)),
        "converged": m["converged"], "convergence_time": conv,
        "final_error": m["final_error"], "first_stall": t_stall,
        "escape_time": (conv - t_stall) if conv is not None and t_stall is not None
        and conv > t_stall else None,
        "goal_switches": m["goal_switches"],
        **{f"n_{stage}": n for stage, n in stage_counts(res.events).items()},
        "v_rise_rel": None if rise is None else max(rise, 0.0) / v0,
        "duration": res.duration, "wall_time_s": m["wall_time_s"],
    }


def _figure(runs: dict[str, dict[str, SimulationResult]], path: Path) -> Path:
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.6 * len(runs)), squeeze=False)
    for ax, (scenario, by_variant) in zip(axes[:, 0], runs.items(), strict=True):
        for name, res in by_variant.items():
            if name == "none":
                continue
            goal = res.controller.q_goal
            err = np.linalg.norm(res.q - goal, axis=1)
            ax.semilogy(res.t, np.maximum(err, 1e-6), label=name)
        ax.set_title(scenario)
        ax.set_ylabel("|q - q_goal| [rad]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reproduce_deadlocks(out: Path, *, quick: bool = False, progress: bool = True,
                        scenarios: tuple[str, ...] = SCENARIOS, engine: str = "auto") -> Path:
    """Run every scenario under every variant and write the report.

    The files written into ``out`` are ``report.md``, ``summary.json`` (one row per run)
    and ``errors.png`` (the joint error of every variant but ``none``).

    Args:
        out: The output directory, created if needed.
        quick: Shorten every run to :data:`QUICK_DURATION` (for tests); otherwise each
            scenario runs for its :data:`DURATION`.
        progress: Print one line per run on stderr.
        scenarios: The built-in scenarios to run.
        engine: The simulation engine of every run (``"auto"`` or ``"reference"``; see
            :func:`~coavoid.sim.simulate.simulate`).

    Returns:
        The path of ``report.md``.
    """
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    runs: dict[str, dict[str, SimulationResult]] = {}
    for name in scenarios:
        base = load_scenario(name)
        duration = QUICK_DURATION if quick else DURATION.get(name, base.duration)
        runs[name] = {}
        for v in VARIANTS:
            s = dataclasses.replace(variant(base, v), duration=duration)
            res = build(s).simulate(engine=engine)
            m = compute_metrics(res)
            rows.append(_row(name, v, res, m))
            runs[name][v] = res
            if progress:
                print(f"[{time.perf_counter() - t0:7.1f} s] {name} / {v}: {m['status']}, "
                      f"converged {m['converged']}, final error {_fmt(m['final_error'])} rad",
                      file=sys.stderr, flush=True)
    fig = _figure(runs, out / "errors.png")
    summary = {"coavoid": __version__, "python": platform.python_version(),
               "quick": quick, "rows": rows}
    write_json(summary, out / "summary.json")
    cols = [("variant", "variant"), ("status", "status"), ("min_distance", "closest [m]"),
            ("converged", "converged"), ("convergence_time", "converged at [s]"),
            ("final_error", "final error [rad]"), ("first_stall", "first stall [s]"),
            ("escape_time", "escape [s]"), ("goal_switches", "goal switches"),
            ("n_deflect", "deflections"), ("n_yield", "yields"), ("n_waypoint", "waypoints"),
            ("v_rise_rel", "V rise / V(0)")]
    parts = ["# Deadlocks: convergence with and without deadlock handling", "",
             "Generated by `coavoid reproduce deadlocks --out DIR`"
             + (f" (quick: {QUICK_DURATION:g} s runs)" if quick else "")
             + f", coavoid {__version__}.", "",
             "Variants: `none` (no avoidance), `plain` (cooperative, no perturbation, no "
             "detour), `perturbation` (the workless perturbation with the stall detector), "
             "`deflect` (perturbation and deflecting detours), `yield` (perturbation and "
             "priority yielding), `escalate` (perturbation and the escalating supervisor: "
             "deflect, then yield, then a planned waypoint), `default` (the scenario's "
             "deadlock keys at their defaults, so that `deadlock = \"auto\"` chooses "
             "them). *Deflections*, *yields* and "
             "*waypoints* count the remedies each run's supervisor started (each yield "
             "start names one yielding arm). *Escape* is the time from the first stall (the first "
             "sample where the perturbation's amplitude is positive) to convergence. "
             "*V rise* is the largest rise of V between two samples that are not separated "
             "by a goal switch, relative to V(0); under fixed-step RK4 such rises are "
             "integration error (the exact solution has V non-increasing between switches; "
             "in the mirror deadlock the 1 ms RK4 stall is a 2-cycle of the discrete map, "
             "see docs/math.md). RK4, each scenario's own step.", ""]
    for name in scenarios:
        sel = [r for r in rows if r["scenario"] == name]
        parts += [f"## {name}", "", f"Simulated for {_fmt(sel[0]['duration'])} s; "
                  f"r = {_fmt(sel[0]['r'])} m.", "", _table(sel, cols), ""]
    parts += [f"![joint error]({fig.name})", ""]
    report = out / "report.md"
    report.write_text("\n".join(parts))
    return report
