"""``coavoid robustness``: where safety and convergence stop holding on the MuJoCo plant.

The plant and its settings are described in ``docs/mujoco.md``; the measured report is
``docs/robustness/robustness.md``.

Every scenario runs on the MuJoCo plant under its own (cooperative) controller, first
with the perfect plant (the nominal run), then with one ``[plant]`` setting moved away
from its ideal value at a time, along an ordered list of values (a *sweep*):

* ``mass_factor``, ``inertia_factor``: the controller's model has every link mass,
  resp. rotational inertia, multiplied by the factor (MuJoCo keeps the true arms), swept
  above and below 1 separately;
* ``disturbance``: the amplitude A (N m) of ``A exp(-t/tau) sin(2 pi f t + 2 pi j/n)``
  with ``tau = 1 s``, ``f = 1 Hz``, once with the robust term off (``rho = 0``) and once
  on with ``rho = A sqrt(m)`` (m the joints per arm: the bound of ``|d_i|``; no boundary
  layer, as in the paper);
* ``torque_limit``: actuator saturation of ``u + G`` (N m, every joint), from generous
  to tight;
* ``noise_q`` (rad), ``noise_qd`` (rad/s): noise on the state the controller reads
  (seed 0);
* ``delay_periods``: whole control periods between measurement and torque.

A run is *not safe* when MuJoCo reports a contact between arms or the controller's own
distance reaches its collision set (``phi <= r``, which ends the run: the law is
undefined inside the set), and *not shown safe* when it stopped early for another reason
(diverged) before either; it has *converged* by the rule of ``docs/formats.md`` (final
error <= the scenario's ``goal_tol``, 1e-3 rad by default, reached and kept, status
ok).  For each sweep the report gives the first value at which each stops holding, and
every value at which it fails (the sweeps are not always monotone).
"""

from __future__ import annotations

import csv
import math
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from coavoid._version import __version__
from coavoid.output.files import run_metrics, write_json
from coavoid.output.format import format_value as _fmt
from coavoid.output.format import markdown_cell
from coavoid.scenarios import Scenario, load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.result import FINISHED

SCENARIOS = ("paper-dual-2dof", "two-pandas-crossing")
"""The built-in scenarios of the study."""
DISTURBANCE_TAU = 1.0
"""s: time constant of the swept disturbance (it has decayed by e^-8 after 8 s)."""
DISTURBANCE_FREQ = 1.0
"""Hz."""
QUICK_DURATION = 1.0
"""s: every run of ``--quick``.

For tests; far from convergence, so its verdicts on convergence mean nothing.
"""


@dataclass(frozen=True)
class Sweep:
    """One setting moved away from its ideal value along ``values`` (nominal excluded).

    Attributes:
        name: The sweep's name in the report (``"mass_factor > 1"``,
            ``"disturbance, rho = 0"``).
        key: The ``[plant]`` key that is swept.
        values: Its values, in order, the nominal value excluded.
        unit: The unit of the values (``"N m"``, ``"rad"``, ``"rad/s"``,
            ``"periods"``; ``""`` for factors).
        plant: Fixed extra ``[plant]`` keys.
        controller: ``controller(value, scenario)`` gives extra ``[controller]`` keys
            for a value, or ``None``.
        note: A remark for the report.
    """

    name: str
    key: str
    values: tuple[float, ...]
    unit: str = ""
    plant: dict[str, Any] = field(default_factory=dict)
    controller: Callable[[float, Scenario], dict[str, Any]] | None = None
    note: str = ""


def _robust_term(value: float, scenario: Scenario) -> dict[str, Any]:
    """``rho = A sqrt(m)``: the bound of ``|d_i|`` over the m joints of an arm."""
    m = max(a.n_dof for a in scenario.arms)
    return {"rho": value * math.sqrt(m), "rho_eps": 0.0}


_DIST = {"disturbance_tau": DISTURBANCE_TAU, "disturbance_freq": DISTURBANCE_FREQ}


def sweeps(scenario: str, quick: bool = False) -> tuple[Sweep, ...]:
    """Return the sweeps of ``scenario``.

    The Panda's are shorter: a run simulates 20 s.

    Args:
        scenario: The name of a built-in scenario; every one but ``paper-dual-2dof``
            gets the Panda's sweeps.
        quick: One value per sweep (the last of a delay or torque-limit sweep, the
            first of the others).

    Returns:
        The sweeps, in the order of the report.
    """
    panda = scenario != "paper-dual-2dof"
    if panda:
        table = {
            "mass_factor > 1": (1.01, 1.1, 1.5, 2.0),
            "mass_factor < 1": (0.99, 0.9, 0.5),
            "inertia_factor > 1": (2.0,),
            "inertia_factor < 1": (0.5,),
            "disturbance, rho = 0": (1.0, 3.0, 10.0, 30.0),
            "disturbance, rho = A sqrt(m)": (1.0, 3.0, 10.0, 30.0),
            "torque_limit": (200.0, 100.0, 50.0, 20.0, 10.0),
            "noise_q": (1e-4, 1e-3, 1e-2),
            "noise_qd": (1e-3, 1e-2, 1e-1),
            "delay_periods": (1, 2),
        }
    else:
        table = {
            "mass_factor > 1": (1.25, 1.5, 2.0, 3.0, 4.0),
            "mass_factor < 1": (0.75, 0.5, 0.25),
            "inertia_factor > 1": (2.0, 4.0),
            "inertia_factor < 1": (0.5, 0.25),
            "disturbance, rho = 0": (10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0),
            "disturbance, rho = A sqrt(m)": (10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0,
                                              10000.0),
            "torque_limit": (1e4, 5000.0, 2000.0, 1000.0, 500.0, 300.0, 200.0, 100.0, 50.0,
                             30.0, 20.0, 15.0, 12.0, 10.0, 5.0),
            "noise_q": (1e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2),
            "noise_qd": (1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0),
            "delay_periods": (1, 2, 3),
        }
    units = {"disturbance": "N m", "torque_limit": "N m", "noise_q": "rad",
             "noise_qd": "rad/s", "delay_periods": "periods"}
    out = []
    for name, values in table.items():
        if quick:
            values = values[-1:] if name.startswith(("delay", "torque")) else values[:1]
        key = name.split(",")[0].split(" ")[0]
        out.append(Sweep(name=name, key=key, values=tuple(values), unit=units.get(key, ""),
                         plant=dict(_DIST) if key == "disturbance" else {},
                         controller=_robust_term if "sqrt" in name else None))
    return tuple(out)


def _verdicts(m: dict[str, Any]) -> tuple[str | None, str | None]:
    """Return why the run is not shown safe and why it has not converged (None: it is, has).

    A run that stopped early without touching (diverged, timeout) is not shown safe:
    nothing is known of the rest of it.
    """
    unsafe = None
    if m["plant_contacts"]:
        unsafe = f"{m['plant_contacts']} MuJoCo contact{'s' if m['plant_contacts'] > 1 else ''}"
    elif m["collided"]:
        unsafe = "phi <= r"
    elif m["status"] not in FINISHED:
        unsafe = f"{m['status']} at {_fmt(m['t_end'], 3)} s, no contact before"
    unconverged = None
    if not m["converged"]:
        if m["status"] not in (*FINISHED, "collision"):
            unconverged = m["status"]
        elif m["status"] == "collision":
            unconverged = "stopped at the collision"
        elif m["status"] == "stalled":
            unconverged = f"stalled at {_fmt(m['final_error'], 3)} rad"
        else:
            unconverged = f"final error {_fmt(m['final_error'], 3)} rad"
    return unsafe, unconverged


def _row(scenario: str, sweep: str, key: str, value: Any, m: dict[str, Any],
         duration: float) -> dict[str, Any]:
    unsafe, unconverged = _verdicts(m)
    return {
        "scenario": scenario, "sweep": sweep, "key": key, "value": value,
        "status": m["status"], "message": m["message"], "safe": unsafe is None,
        "unsafe_reason": unsafe, "converged": m["converged"],
        "unconverged_reason": unconverged, "min_distance": m["min_distance"],
        "plant_min_distance": m["plant_min_distance"], "plant_contacts": m["plant_contacts"],
        "final_error": m["final_error"], "convergence_time": m["convergence_time"],
        "plant_saturation_fraction": m["plant_saturation_fraction"],
        "plant_max_torque": m["plant_max_torque"], "max_torque": m["max_torque"],
        "t_end": m["t_end"], "duration": duration, "wall_time_s": m["wall_time_s"],
        "goal_tol": m["goal_tol"],
    }


def run_case(base: Scenario, sweep: Sweep | None, value: Any, duration: float
             ) -> dict[str, Any]:
    """Return the metrics of ``base`` on the MuJoCo plant with ``sweep``'s key at ``value``.

    Args:
        base: The scenario.
        sweep: The sweep, or ``None`` for the nominal run (the perfect plant).
        value: The value of the swept key (an integer for ``delay_periods``).
        duration: The simulated time [s].

    Returns:
        The run's ``metrics.json`` content, the plant's keys included
            (:func:`~coavoid.output.files.run_metrics`).
    """
    plant: dict[str, Any] = {"engine": "mujoco"}
    controller: dict[str, Any] = {}
    if sweep is not None:
        plant.update(sweep.plant)
        plant[sweep.key] = int(value) if sweep.key == "delay_periods" else float(value)
        if sweep.controller is not None:
            controller = sweep.controller(float(value), base)
    s = base.replace(plant=plant, controller=controller, duration=duration)
    return run_metrics(build(s).run())


def _summary(rows: list[dict[str, Any]], nominal: dict[str, Any]) -> dict[str, Any]:
    """Return the thresholds of one sweep.

    That is the first value at which safety, then convergence, stops holding, the last
    value before it, and every failing value.
    """
    unsafe = [r for r in rows if not r["safe"]]
    unconv = [r for r in rows if not r["converged"]]

    def before(fail: dict[str, Any] | None) -> Any:
        if fail is None:
            return rows[-1]["value"] if rows else None
        k = rows.index(fail)
        return rows[k - 1]["value"] if k else "nominal"

    first_u = unsafe[0] if unsafe else None
    first_c = unconv[0] if unconv else None
    return {
        "scenario": rows[0]["scenario"], "sweep": rows[0]["sweep"], "key": rows[0]["key"],
        "values": [r["value"] for r in rows],
        "nominal_safe": nominal["safe"], "nominal_converged": nominal["converged"],
        "safe_up_to": before(first_u),
        "first_unsafe": None if first_u is None else first_u["value"],
        "first_unsafe_reason": None if first_u is None else first_u["unsafe_reason"],
        "unsafe_values": [r["value"] for r in unsafe],
        "converges_up_to": before(first_c),
        "first_unconverged": None if first_c is None else first_c["value"],
        "first_unconverged_reason": None if first_c is None else first_c["unconverged_reason"],
        "unconverged_values": [r["value"] for r in unconv],
    }


def _label(value: Any) -> str:
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e5:
        return str(int(value))
    if isinstance(value, float) and (abs(value) < 1e-2 or abs(value) >= 1e4):
        return f"{value:.0e}".replace("e-0", "e-").replace("e+0", "e")
    return str(value)


def _panels(nominal: dict[str, Any], by_sweep: dict[str, list[dict[str, Any]]],
            summaries: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Return the figure's panels.

    The two directions of a factor share one axis (ideal in the middle), the two
    disturbance variants share one as two series.
    """
    panels: dict[str, dict[str, Any]] = {}
    for name, rows in by_sweep.items():
        key = rows[0]["key"] if rows else name
        panel = panels.setdefault(key, {"title": key, "unit": rows[0].get("unit", "")
                                        if rows else "", "series": {}, "marks": []})
        label = "cooperative" if key != "disturbance" else name.split(", ", 1)[1]
        series = panel["series"].setdefault(label, [nominal])
        if name.endswith("< 1"):
            series[:0] = rows[::-1]
        else:
            series.extend(rows)
        summ = summaries[name]
        for what, kind in (("first_unsafe", "not safe"), ("first_unconverged", "not converged")):
            if summ[what] is not None:
                panel["marks"].append((label, summ[what], kind))
    return list(panels.values())


def _figure(scenario: str, nominal: dict[str, Any], by_sweep: dict[str, list[dict[str, Any]]],
            summaries: dict[str, dict[str, Any]], r: float, path: Path) -> Path:
    panels = _panels(nominal, by_sweep, summaries)
    fig, axes = plt.subplots(len(panels), 2, figsize=(10, 2.4 * len(panels)), squeeze=False)
    styles = {"not safe": dict(color="C3", ls="--"), "not converged": dict(color="C1", ls="-.")}
    for (ax_d, ax_e), panel in zip(axes, panels, strict=True):
        labels: list[str] = []
        for s_i, (label, rows) in enumerate(panel["series"].items()):
            x = np.arange(len(rows))
            labels = ["ideal" if row is nominal else _label(row["value"]) for row in rows]
            phi = [np.nan if row["min_distance"] is None else row["min_distance"]
                   for row in rows]
            pphi = [np.nan if row["plant_min_distance"] is None else row["plant_min_distance"]
                    for row in rows]
            err = [np.nan if row["final_error"] is None else max(row["final_error"], 1e-16)
                   for row in rows]
            tag = "" if len(panel["series"]) == 1 else f" ({label})"
            ax_d.plot(x, phi, "o-", color=f"C{2 * s_i}", label=f"controller's min phi{tag}")
            ax_d.plot(x, pphi, "s--", color=f"C{2 * s_i + 1}", alpha=0.7,
                      label=f"MuJoCo's min distance{tag}")
            ax_e.semilogy(x, err, "o-", color=f"C{2 * s_i}", label=f"final error{tag}")
            for k, row in enumerate(rows):
                if row["status"] != "ok":
                    for ax in (ax_d, ax_e):
                        ax.annotate(row["status"], (k, 0.03 + 0.35 * s_i),
                                    xycoords=("data", "axes fraction"), fontsize=6,
                                    rotation=90, color=f"C{2 * s_i}")
            for m_label, value, kind in panel["marks"]:
                if m_label != label:
                    continue
                k = next(i for i, row in enumerate(rows) if row is not nominal
                         and row["value"] == value)
                for ax in (ax_d, ax_e):
                    ax.axvline(k, lw=1.2, **styles[kind], label=f"first {kind}{tag}")
            ax_d.set_xticks(x, labels, fontsize=7)
            ax_e.set_xticks(x, labels, fontsize=7)
        ax_d.axhline(r, color="k", lw=0.8, ls=":", label="r")
        ax_e.axhline(nominal["goal_tol"], color="k", lw=0.8, ls=":",
                     label=f"goal_tol {nominal['goal_tol']:g} rad")
        unit = f" [{panel['unit']}]" if panel["unit"] else ""
        for ax, ylabel in ((ax_d, "min distance [m]"), (ax_e, "final error [rad]")):
            ax.set_title(f"{panel['title']}{unit}", fontsize=9)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.grid(True, alpha=0.3)
            handles, names = ax.get_legend_handles_labels()
            unique = dict(zip(names, handles, strict=True))  # one entry per label
            ax.legend(unique.values(), unique.keys(), fontsize=6, loc="best")
    fig.suptitle(f"{scenario}: MuJoCo plant, cooperative law", fontsize=11)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.985))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    cols = list(rows[0])
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row[k] is None else row[k]) for k in cols})
    return path


def _values_text(values: list[Any]) -> str:
    return ", ".join(_label(v) for v in values) if values else "none"


def reproduce_robustness(out: Path, *, quick: bool = False, progress: bool = True,
                         scenarios: tuple[str, ...] = SCENARIOS) -> Path:
    """Run every sweep of every scenario and write the report.

    The files written into ``out`` are ``robustness.md``, ``robustness.csv`` (one row
    per run), ``summary.json`` (rows and thresholds) and one figure per scenario.

    Args:
        out: The output directory, created if needed.
        quick: One value per sweep and :data:`QUICK_DURATION` s runs (for tests).
        progress: Print one line per run on stderr.
        scenarios: The built-in scenarios to run.

    Returns:
        The path of ``robustness.md``.
    """
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    all_rows: list[dict[str, Any]] = []
    summaries: list[dict[str, Any]] = []
    figures: dict[str, Path] = {}
    durations: dict[str, float] = {}

    def say(msg: str) -> None:
        if progress:
            print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    for name in scenarios:
        base = load_scenario(name)
        duration = QUICK_DURATION if quick else base.duration
        durations[name] = duration
        m = run_case(base, None, None, duration)
        nominal = _row(name, "ideal", "", "ideal", m, duration)
        all_rows.append(nominal)
        say(f"{name} / ideal plant: {m['status']}, converged {m['converged']}, "
            f"{m['plant_contacts']} contacts")
        by_sweep: dict[str, list[dict[str, Any]]] = {}
        sums: dict[str, dict[str, Any]] = {}
        for sw in sweeps(name, quick):
            rows = []
            for value in sw.values:
                m = run_case(base, sw, value, duration)
                row = _row(name, sw.name, sw.key, value, m, duration)
                row["unit"] = sw.unit
                rows.append(row)
                say(f"{name} / {sw.name} = {_label(value)}: {m['status']}, safe {row['safe']}, "
                    f"converged {m['converged']}, final error {_fmt(m['final_error'], 3)} rad")
            by_sweep[sw.name] = rows
            sums[sw.name] = _summary(rows, nominal) | {"unit": sw.unit}
            all_rows.extend(rows)
            summaries.append(sums[sw.name])
        r = float(np.min(build(base).cell.r))
        figures[name] = _figure(name, nominal, by_sweep, sums, r,
                                out / f"robustness_{name}.png")
    wall = time.perf_counter() - t0
    for row in all_rows:
        row.setdefault("unit", "")
    _write_csv(all_rows, out / "robustness.csv")
    write_json({"coavoid": __version__, "python": platform.python_version(),
                "machine": platform.machine(), "quick": quick, "wall_time_s": wall,
                "disturbance_tau": DISTURBANCE_TAU, "disturbance_freq": DISTURBANCE_FREQ,
                "durations": durations, "thresholds": summaries, "runs": all_rows},
               out / "summary.json")
    report = out / "robustness.md"
    report.write_text(_markdown(all_rows, summaries, figures, durations, quick, wall))
    return report


def _tolerances(rows: list[dict[str, Any]]) -> str:
    """The runs' goal tolerances [rad], as the report names them (``1e-3``, or a list)."""
    return ", ".join(f"{x:g}" for x in sorted({float(r["goal_tol"]) for r in rows}))


def _markdown(rows: list[dict[str, Any]], summaries: list[dict[str, Any]],
              figures: dict[str, Path], durations: dict[str, float], quick: bool,
              wall: float) -> str:
    parts = ["# Robustness on the MuJoCo plant", "",
             "Generated by `coavoid robustness --out DIR" + (" --quick" if quick else "")
             + f"`, coavoid {__version__}, in {wall:.0f} s"
             + (f" (quick: one value per setting, {QUICK_DURATION:g} s runs; the "
                "convergence verdicts of so short runs mean nothing)" if quick else "")
             + ".", "",
             "Each scenario runs on the MuJoCo plant under its own cooperative controller: "
             "first the ideal plant, then one `[plant]` setting at a time along the listed "
             "values (definitions in `docs/mujoco.md`). *Not safe*: MuJoCo reported a "
             "contact between arms, or the controller's distance reached its collision set "
             "(phi <= r, which ends the run), or the run stopped early (diverged) without "
             "either, so that its safety is not shown. *Converged*: final error <= "
             f"goal_tol ({_tolerances(rows)} rad) reached and kept to the end, status ok "
             "(*stalled*: the arms stopped short of it, no 5 % progress over the last "
             "second). *Safe up to* / *converges up to* is the last "
             "value before the first failure (`nominal`: the failure is at the first value "
             "swept). Every failing value is listed, since a sweep need not be monotone. "
             f"The disturbance decays with tau = {DISTURBANCE_TAU:g} s at "
             f"f = {DISTURBANCE_FREQ:g} Hz; with the robust term on, rho = A sqrt(m) "
             "(the bound of |d_i|), no boundary layer. Noise seed 0.", ""]
    for name in figures:
        sel = [s for s in summaries if s["scenario"] == name]
        nominal = next(r for r in rows if r["scenario"] == name and r["sweep"] == "ideal")
        parts += [f"## {name}", "",
                  f"Runs of {_fmt(durations[name])} s. Ideal plant: status "
                  f"{nominal['status']}, min phi {_fmt(nominal['min_distance'])} m, MuJoCo's "
                  f"min distance {_fmt(nominal['plant_min_distance'])} m, "
                  f"{nominal['plant_contacts']} contacts, final error "
                  f"{_fmt(nominal['final_error'], 3)} rad, converged "
                  f"{_fmt(nominal['converged'])}.", "",
                  "| setting | values | safe up to | first not safe | not safe at | converges "
                  "up to | first not converged | not converged at |",
                  "|---|---|---|---|---|---|---|---|"]
        for s in sel:
            unit = f" [{s['unit']}]" if s["unit"] else ""
            fu = "none" if s["first_unsafe"] is None else \
                f"{_label(s['first_unsafe'])} ({s['first_unsafe_reason']})"
            fc = "none" if s["first_unconverged"] is None else \
                f"{_label(s['first_unconverged'])} ({s['first_unconverged_reason']})"
            parts.append(f"| {s['sweep']}{unit} | {_values_text(s['values'])} | "
                         f"{_label(s['safe_up_to'])} | {fu} | {_values_text(s['unsafe_values'])}"
                         f" | {_label(s['converges_up_to'])} | {fc} | "
                         f"{_values_text(s['unconverged_values'])} |")
        parts += ["", "Every run:", "",
                  "| setting | value | status | min phi [m] | MuJoCo min [m] | contacts | "
                  "final error [rad] | converged at [s] | saturated | message |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["scenario"] != name:
                continue
            msg = markdown_cell(r["message"])
            if len(msg) > 90:
                msg = msg[:87] + "..."
            parts.append(f"| {r['sweep']} | {_label(r['value'])} | {r['status']} | "
                         f"{_fmt(r['min_distance'])} | {_fmt(r['plant_min_distance'])} | "
                         f"{r['plant_contacts']} | {_fmt(r['final_error'], 3)} | "
                         f"{_fmt(r['convergence_time'])} | "
                         f"{_fmt(r['plant_saturation_fraction'], 2)} | {msg} |")
        parts += ["", f"![{name}]({figures[name].name})", ""]
    return "\n".join(parts)
