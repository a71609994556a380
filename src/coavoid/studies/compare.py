"""``coavoid compare``: every controller on every scenario, in one process.

Every run gets the same metrics (the contract keys of ``docs/formats.md``), and the
study writes a Markdown table, a CSV file and figures (see ``docs/comparison.md``).

Scenarios are built-in names, TOML files, generated random swaps (``random-swap-SEED``),
or the groups ``random-swaps`` (seeds 0-4) and ``comparison`` (the built-in comparison
set: :data:`COMPARISON_SET`).

Each controller runs the scenario as written, with only ``controller.kind`` changed,
except where a controller needs something the others do not:

* ``cooperative``, ``distance-only``, ``apf`` and ``none`` share the framework of the
  closed-form law and keep the scenario's deadlock handling (perturbation, detours):
  the ablation isolates the weight ``W``;
* ``cbf-qp`` and ``mpc`` are optimisation-based and have no deadlock handling; ``mpc``
  runs as a digital controller (the scenario's ``control_period``, or
  ``MPC_CONTROL_PERIOD``) and only on planar end-effector cells (elsewhere its row says
  ``not applicable``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from coavoid._version import __version__
from coavoid.control.options import (
    COMPARISON_KINDS,
    CONTROLLER_KINDS,
    OPTIMISATION_KINDS,
)
from coavoid.errors import InputError, ScenarioError
from coavoid.output.files import write_json
from coavoid.output.format import format_value as _fmt
from coavoid.output.format import markdown_table
from coavoid.output.series import thin
from coavoid.scenarios import Scenario, load_scenario
from coavoid.scenarios.build import build
from coavoid.scenarios.random import is_random_swap, random_planar_swap
from coavoid.scenarios.variants import NOT_APPLICABLE, controller_variant
from coavoid.sim.metrics import SPEC_KEYS, compute_metrics
from coavoid.sim.result import FINISHED
from coavoid.sim.simulate import SimulationResult

DEFAULT_CONTROLLERS = COMPARISON_KINDS
COMPARISON_SET = ("paper-dual-2dof", "mirror-deadlock", "remark1-goals-inside",
                  "random-swaps", "two-pandas-crossing", "three-arms-mixed",
                  "four-planar-3link")
RANDOM_SEEDS = tuple(range(5))
#: CSV columns after ``scenario`` and ``controller``: the contract keys of
#: ``docs/formats.md`` (``SPEC_KEYS``), then these extras
EXTRA_KEYS = ("step_time_p95_us", "smoothness", "t_end", "goal_switches", "wall_time_s",
              "message")


def resolve_scenarios(names: Sequence[str]) -> list[Scenario]:
    """Return the scenarios for the command line's names (groups expanded, order kept).

    Args:
        names: Built-in names, TOML files, ``random-swap-SEED``, or the groups
            ``random-swaps`` (seeds 0-4) and ``comparison`` (:data:`COMPARISON_SET`).

    Returns:
        The scenarios, each name once (the first occurrence wins).

    Raises:
        ScenarioError: A name that is neither a built-in nor a readable, valid scenario
            file (raised by :func:`~coavoid.scenarios.load_scenario`).
    """
    out: list[Scenario] = []
    for name in names:
        if name == "comparison":
            out += resolve_scenarios(COMPARISON_SET)
        elif name == "random-swaps":
            out += [random_planar_swap(s) for s in RANDOM_SEEDS]
        elif is_random_swap(name):
            out.append(random_planar_swap(int(name.rsplit("-", 1)[1])))
        else:
            out.append(load_scenario(name))
    seen: set[str] = set()
    unique = []
    for s in out:
        if s.name not in seen:
            seen.add(s.name)
            unique.append(s)
    return unique


def parse_controllers(text: str) -> tuple[str, ...]:
    """Return the controller kinds of a comma-separated ``--controllers`` list.

    Args:
        text: Kinds separated by commas, e.g. ``"cooperative,cbf-qp"``.

    Returns:
        The kinds in the given order.

    Raises:
        InputError: No kind, or a kind not in ``CONTROLLER_KINDS``.
    """
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    if not kinds:
        raise InputError("--controllers: give at least one controller kind")
    bad = [k for k in kinds if k not in CONTROLLER_KINDS]
    if bad:
        raise InputError(f"--controllers: unknown or unavailable kind {bad[0]!r}; valid: "
                         f"{', '.join(CONTROLLER_KINDS)}")
    return kinds


@dataclasses.dataclass
class _Run:
    scenario: str
    controller: str
    metrics: dict[str, Any]
    result: SimulationResult | None


def _row(run: _Run) -> dict[str, Any]:
    row: dict[str, Any] = {"scenario": run.scenario, "controller": run.controller}
    for key in (*SPEC_KEYS, *EXTRA_KEYS):
        row[key] = run.metrics.get(key)
    return row


def _distance_figure(runs: list[_Run], r: float, R: float, path: Path, title: str) -> Path:
    """Plot the min over pairs of phi(t) for every run, zoomed on the band below 3 R.

    That band is where the controllers act (the arms' far-apart phases are off the top).
    """
    fig, ax = plt.subplots(figsize=(8, 4))
    for run in runs:
        res = run.result
        if res is None or res.phi.size == 0:
            continue
        ax.plot(*thin(res.t, res.phi.min(axis=1)),
                label=f"{run.controller} ({run.metrics['status']})")
    ax.axhline(r, color="k", ls="--", lw=1, label="r")
    ax.axhline(R, color="0.5", ls=":", lw=1, label="R")
    ax.set_ylim(0.0, 3.0 * R)
    busy = [float(r.result.t[np.nonzero(r.result.phi.min(axis=1) < 3.0 * R)[0][-1]])
            for r in runs if r.result is not None and r.result.phi.size
            and np.any(r.result.phi.min(axis=1) < 3.0 * R)]
    if busy:  # the time window where some run is in the band
        ax.set_xlim(0.0, min(max(1.3 * max(busy), 0.5), max(r.result.t[-1] for r in runs
                                                             if r.result is not None)))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min over pairs of phi [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bars(runs: list[_Run], scenarios: list[str], controllers: Sequence[str], key: str,
          ylabel: str, path: Path, log: bool) -> Path:
    fig, ax = plt.subplots(figsize=(max(7.0, 1.2 * len(scenarios) + 3), 4))
    width = 0.8 / max(1, len(controllers))
    x = np.arange(len(scenarios))
    for c, kind in enumerate(controllers):
        vals = []
        for s in scenarios:
            m = next((r.metrics for r in runs if r.scenario == s and r.controller == kind), {})
            v = m.get(key)
            vals.append(float(v) if isinstance(v, int | float) and not isinstance(v, bool)
                        and math.isfinite(v) and (v > 0 or not log) else np.nan)
        ax.bar(x + (c - (len(controllers) - 1) / 2) * width, vals, width, label=kind)
    ax.set_xticks(x, scenarios, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    if log:
        ax.set_yscale("log")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _step_time_figure(runs: list[_Run], controllers: Sequence[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    data, labels = [], []
    for kind in controllers:
        times = [r.result.step_times_us for r in runs
                 if r.controller == kind and r.result is not None and r.result.step_times_us.size]
        if times:
            data.append(np.concatenate(times))
            labels.append(kind)
    if data:
        ax.boxplot(data, whis=(5, 95), showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels)
    ax.set_yscale("log")
    ax.set_ylabel("controller evaluation [µs] (box: quartiles, whiskers: 5-95 %)")
    ax.set_title("Per-step compute time, all scenarios")
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _value(runs: list[_Run], scenario: str, kind: str, key: str) -> float | None:
    m = next((r.metrics for r in runs if r.scenario == scenario and r.controller == kind), None)
    if m is None or m.get("status") not in FINISHED:  # uncertified: its numbers still count
        return None
    v = m.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def claims(runs: list[_Run], scenarios: Sequence[str]) -> list[dict[str, Any]]:
    """Return the verdicts of the paper's comparative claims 3, 4 and 5 on these runs.

    The claims are those of ``docs/reproduction/report.md`` (the paper's claims): 3, the
    cooperative law passes closer to r than distance-only; 4, it needs less control
    energy and is smoother; 5, it is cheaper per step than ``cbf-qp`` and ``mpc``.  A
    scenario counts only where both controllers finished (``ok`` or ``uncertified``,
    :data:`~coavoid.sim.status.FINISHED`).

    Args:
        runs: The runs of :func:`compare`.
        scenarios: The scenario names to count.

    Returns:
        One dict per comparison with ``claim``, ``statement``, ``verdict`` (``"holds"``,
            ``"does not hold"``, ``"holds in W of N"`` or ``"not measured"``), ``wins``,
            ``scenarios`` and ``detail`` (per scenario, both values).
    """
    out: list[dict[str, Any]] = []

    units = {"min_distance": " m", "control_energy": " N² m² s", "smoothness": " N² m²/s",
             "step_time_us": " µs"}

    def tally(claim: str, text: str, a: str, b: str, key: str, better: str) -> None:
        wins, total, detail = 0, 0, []
        for s in scenarios:
            va, vb = _value(runs, s, a, key), _value(runs, s, b, key)
            if va is None or vb is None:
                continue
            total += 1
            ok = va < vb if better == "lower" else va > vb
            wins += ok
            detail.append(f"{s}: {_fmt(va)} vs {_fmt(vb)}{units.get(key, '')}")
        if total == 0:
            verdict = "not measured"
        elif wins == total:
            verdict = "holds"
        elif wins == 0:
            verdict = "does not hold"
        else:
            verdict = f"holds in {wins} of {total}"
        out.append({"claim": claim, "statement": text, "verdict": verdict, "wins": wins,
                    "scenarios": total, "detail": detail})

    tally("3", "cooperative passes closer to r than distance-only (less conservative)",
          "cooperative", "distance-only", "min_distance", "lower")
    tally("4", "cooperative needs less control energy than distance-only",
          "cooperative", "distance-only", "control_energy", "lower")
    tally("4", "cooperative is smoother (lower integral of |du/dt|^2) than distance-only",
          "cooperative", "distance-only", "smoothness", "lower")
    for other in OPTIMISATION_KINDS:
        tally("5", f"cooperative is cheaper per step than {other} (median controller "
              "evaluation)", "cooperative", other, "step_time_us", "lower")
    return out


def compare(scenarios: Sequence[Scenario], controllers: Sequence[str], out: Path, *,
            duration: float | None = None, progress: bool = True,
            engine: str = "auto") -> Path:
    """Run every controller on every scenario and write the comparison into ``out``.

    Writes ``comparison.md``, ``comparison.csv``, ``summary.json`` and figures.  A
    controller that does not apply gets a ``not applicable`` row, one whose model
    refuses the scenario a ``refused`` row.

    Args:
        scenarios: The scenarios (see :func:`resolve_scenarios`).
        controllers: The controller kinds (see :func:`parse_controllers`).
        out: The output directory (created if missing).
        duration: Cap on each scenario's duration [s]; ``None``: as written.
        progress: Print one line per run to stderr.
        engine: The simulation engine of every run (``"auto"``: the compiled engine where
            it applies; ``"reference"``: the reference simulator; see
            :func:`~coavoid.sim.simulate.simulate`).

    Returns:
        The path of ``comparison.md``.
    """
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs: list[_Run] = []
    for s in scenarios:
        if duration is not None:
            s = dataclasses.replace(s, duration=min(duration, s.duration))
        for kind in controllers:
            variant = controller_variant(s, kind)
            if isinstance(variant, str):
                runs.append(_Run(s.name, kind, {"status": NOT_APPLICABLE,
                                                "message": variant}, None))
                continue
            try:
                res = build(variant).simulate(engine=engine)
            except ScenarioError as exc:  # e.g. a start the baseline's model refuses
                runs.append(_Run(s.name, kind, {"status": "refused", "message": str(exc)},
                                 None))
                continue
            m = compute_metrics(res)
            runs.append(_Run(s.name, kind, m, res))
            if progress:
                print(f"[{time.perf_counter() - t0:7.1f} s] {s.name} / {kind}: {m['status']}, "
                      f"min distance {_fmt(m['min_distance'])} m, converged {m['converged']}",
                      file=sys.stderr, flush=True)
    names = [s.name for s in scenarios]
    rows = [_row(r) for r in runs]
    columns = ["scenario", "controller", *SPEC_KEYS, *EXTRA_KEYS]
    with (out / "comparison.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row[k] is None else row[k]) for k in columns})
    figs = []
    for s in scenarios:
        sel = [r for r in runs if r.scenario == s.name]
        figs.append(_distance_figure(sel, s.safety.r, s.safety.R, out / f"distance_{s.name}.png",
                                     s.name))
    figs.append(_bars(runs, names, controllers, "control_energy", "control energy [N² m² s]",
                      out / "energy.png", log=True))
    figs.append(_bars(runs, names, controllers, "min_distance", "minimum distance [m]",
                      out / "min_distance.png", log=False))
    figs.append(_step_time_figure(runs, controllers, out / "step_times.png"))
    verdicts = claims(runs, names)
    write_json({"coavoid": __version__, "controllers": list(controllers),
                "scenarios": names, "duration": duration,
                "scenario_definitions": {s.name: s.to_dict() for s in scenarios},
                "claims": verdicts,
                "rows": json.loads(json.dumps(rows, default=str))},
               out / "summary.json")
    table_cols = [(k, "") for k in ("controller", "status", "min_distance", "converged",
                                     "convergence_time", "final_error", "control_energy",
                                     "max_torque", "step_time_us", "step_time_p95_us")]
    lines = ["# Controller comparison", "",
             f"Generated by `coavoid compare` (coavoid {__version__}) for "
             f"{len(scenarios)} scenarios and the controllers {', '.join(controllers)}. "
             "Every row is one run with the metrics of docs/formats.md; the full set is in "
             "`comparison.csv`. *step* is the wall time of one controller evaluation "
             "(State excluded) on this machine, the median and the 95th percentile of the "
             "run's evaluations; *n/a*: not measured (a run that did not converge has no "
             "convergence time, one that did not apply no metrics).", ""]
    for s in scenarios:
        shown = [{**r.metrics, "controller": r.controller} for r in runs
                 if r.scenario == s.name]
        lines += [f"## {s.name}", "", s.description, "", markdown_table(shown, table_cols)]
        notes = [f"{r.controller}: {r.metrics['message']}" for r in runs if r.scenario == s.name
                 and r.metrics.get("status") in (NOT_APPLICABLE, "refused")]
        lines += [""] + [f"- {n}" for n in notes] + ([""] if notes else [])
        lines += [f"![distance](distance_{s.name}.png)", ""]
    lines += ["## The paper's comparative claims, measured here", "",
              "A scenario counts where both controllers finished (`ok` or `uncertified`, "
              "without collision or failure).", "",
              markdown_table([{**v, "verdict": f"**{v['verdict']}**",
                               "detail": "; ".join(v["detail"]) or "n/a"} for v in verdicts],
                             [("claim", "claim"), ("statement", "statement"),
                              ("verdict", "verdict"),
                              ("detail", "values (cooperative vs other)")])]
    lines += ["", "## All scenarios", "", "![energy](energy.png)", "",
              "![minimum distance](min_distance.png)", "", "![step times](step_times.png)", ""]
    report = out / "comparison.md"
    report.write_text("\n".join(lines))
    return report
