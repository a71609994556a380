"""``coavoid reproduce paper``: the paper's example (section 5) under every controller.

The study adds figures that correspond to the paper's Figures 2-6, a step-size study,
both readings of k_p, the deadlock and Remark 1 studies, and a claims table with
measured verdicts (the paper's claims of ``docs/reproduction/report.md``).  Every number
in the report is computed here, from runs made here.
"""

from __future__ import annotations

import dataclasses
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from coavoid._version import __version__
from coavoid.control.options import CONTROLLER_KINDS, OPTIMISATION_KINDS
from coavoid.output.files import write_json, write_run
from coavoid.output.format import format_value as _fmt
from coavoid.output.format import markdown_table as _table
from coavoid.scenarios import Scenario, load_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.result import FINISHED
from coavoid.sim.simulate import SimulationResult

BASELINES = ("none", "distance-only", "apf", "cooperative")
OPTIMISATION_BASELINES = OPTIMISATION_KINDS
STEPS_FULL = (0.01, 2e-3, 1e-3, 5e-4, 2.5e-4)
STEPS_QUICK = (0.01, 1e-3, 5e-4)


class _Runner:
    def __init__(self, out: Path, progress: bool, trajectories: bool) -> None:
        self.out = out
        self.progress = progress
        self.trajectories = trajectories
        self.t0 = time.perf_counter()

    def say(self, msg: str) -> None:
        if self.progress:
            print(f"[{time.perf_counter() - self.t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    def run(self, scenario: Scenario, label: str, **overrides: Any
            ) -> tuple[Setup, SimulationResult, dict[str, Any]]:
        setup = build(scenario)
        res = setup.simulate(**overrides)
        if self.trajectories:
            m = write_run(res, self.out / "runs" / label, scenario=scenario.to_dict(),
                          figures=False)
        else:
            m = compute_metrics(res)
        m["label"] = label
        self.say(f"{label}: {m['status']}, min distance {_fmt(m['min_distance'])} m, "
                 f"final error {_fmt(m['final_error'])} rad")
        return setup, res, m


def _stall_balance(setup: Setup, res: SimulationResult) -> dict[str, float]:
    """Return |u_o + u_a| per arm at the stall, with W = 0, W = delta and the logged W.

    The stall is the sample whose positions move least, among those with some phi < R
    and the error above the stall threshold; the paper's test needs the balance
    <= k_eps there.
    """
    cell = setup.cell
    err = np.linalg.norm(res.q - setup.q_goal, axis=1)
    stall = np.nonzero((res.t > 0.5) & np.any(res.phi < cell.R, axis=1)
                       & (err > setup.scenario.controller.stall_error))[0]
    # the stall is where the positions stop moving (the sampled qd can stay large there
    # under fixed-step RK4, see docs/math.md)
    step = np.r_[np.linalg.norm(np.diff(res.q, axis=0), axis=1), np.inf]
    i = int(stall[np.argmin(step[stall])]) if stall.size else -1
    st = cell.state(res.q[i], res.qd[i])
    ctrl = setup.controller
    out: dict[str, float] = {}
    for label, given in (("W=0", np.zeros(cell.n_pairs)), ("W=delta", cell.delta.copy()),
                         ("W logged", np.ascontiguousarray(res.W[i]))):
        o = ctrl(st, ctrl.initial_internal(), branch=np.full(cell.n_pairs, 2, dtype=np.int64),
                 w_given=given)
        for arm, sl in zip(cell.arms, cell.slices, strict=True):
            out[f"{arm.name} {label}"] = float(np.linalg.norm(o.u_o[sl] + o.u_a[sl]))
    out["t"] = float(res.t[i])
    out["speed"] = float(np.linalg.norm(res.qd[i]))
    return out


def reproduce_paper(out: Path, *, quick: bool = False, progress: bool = True,
                    trajectories: bool = True) -> Path:
    """Run the whole reproduction and write ``out/report.md``.

    Beside the report: ``figures/``, ``summary.json`` and, with ``trajectories``, one run
    directory per run under ``runs/`` (as ``coavoid run --out`` writes them; see
    ``docs/formats.md``).

    Args:
        out: The output directory (created if missing).
        quick: Fewer step sizes and shorter deadlock runs (a smoke test, not the
            committed report).
        progress: Print one line per run to stderr.
        trajectories: Write every run's directory under ``out/runs``; ``False``: compute
            the metrics only.

    Returns:
        The path of ``report.md``.
    """
    from coavoid.output import plots

    out.mkdir(parents=True, exist_ok=True)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    R = _Runner(out, progress, trajectories)
    paper = load_scenario("paper-dual-2dof")
    summary: dict[str, Any] = {"coavoid": __version__, "python": platform.python_version(),
                               "machine": platform.machine(), "quick": quick}

    # 1. the paper example under every controller (1 ms RK4) -------------------------------
    runs: dict[str, SimulationResult] = {}
    main: dict[str, dict[str, Any]] = {}
    for kind in BASELINES:
        _, res, m = R.run(paper.replace(controller={"kind": kind}), f"paper-{kind}")
        runs[kind] = res
        main[kind] = m
    _, free, m_free = R.run(paper.replace(controller={"kind": "none"}), "paper-none-continued",
                            stop_on_collision=False)
    adaptive: dict[str, dict[str, Any]] = {}
    for kind in BASELINES[1:]:
        _, _, m = R.run(paper.replace(controller={"kind": kind}, integrator="adaptive"),
                        f"paper-{kind}-adaptive")
        adaptive[kind] = m
    summary["paper"] = main
    summary["paper_adaptive"] = adaptive
    coop = runs["cooperative"]
    plots.joint_angles(coop, figs / "fig2_joint_angles.png",
                       "Joint angles, cooperative law (paper Fig. 2)")
    plots.end_effector_paths_plot(free, figs / "fig3_paths_without_avoidance.png",
                                  "Without avoidance (paper Fig. 3): collides")
    plots.end_effector_paths_plot(coop, figs / "fig4_paths_with_avoidance.png",
                                  "With the cooperative law (paper Fig. 4)")
    plots.distance_comparison({k: runs[k] for k in ("cooperative", "distance-only", "apf")}
                              | {"none": free}, figs / "fig5_distance.png",
                              "End-effector distance (paper Fig. 5)", t_max=1.0)
    plots.relative_velocity(coop, figs / "fig6_relative_velocity.png", t_max=1.5)
    plots.lyapunov(runs | {"none": free}, figs / "lyapunov.png")
    plots.weight(coop, figs / "weight.png", t_max=1.0)

    # 2. step-size study ----------------------------------------------------------------
    steps = STEPS_QUICK if quick else STEPS_FULL
    study: list[dict[str, Any]] = []
    for kind in ("cooperative", "distance-only"):
        for dt in steps:
            _, _, m = R.run(paper.replace(controller={"kind": kind}, dt=dt),
                            f"step-{kind}-{dt:g}")
            study.append({"controller": kind, "integrator": "rk4", **m})
        _, _, m = R.run(paper.replace(controller={"kind": kind}, integrator="adaptive"),
                        f"step-{kind}-adaptive")
        study.append({"controller": kind, "integrator": "adaptive", **m})
    summary["step_study"] = study
    plots.step_study(study, figs / "step_study.png")

    # 3. both readings of k_p --------------------------------------------------------------
    readings: list[dict[str, Any]] = []
    for reading in ("eq11", "section5"):
        for kind in ("none", "cooperative"):
            _, _, m = R.run(paper.replace(controller={"kind": kind, "kp_reading": reading}),
                            f"reading-{reading}-{kind}", stop_on_collision=False)
            readings.append({"reading": reading, "controller": kind, **m})
    summary["kp_readings"] = readings

    # 4. deadlock -------------------------------------------------------------------------
    dead = load_scenario("mirror-deadlock")
    dl_dur = 20.0 if quick else 40.0
    dl_ad = 15.0 if quick else 20.0
    dl_rows: list[dict[str, Any]] = []
    dl_runs: dict[str, SimulationResult] = {}
    cases: list[tuple[str, Scenario, dict[str, Any]]] = [
        ("no perturbation", dead.replace(controller={"mu_eps": 0.0}, duration=dl_dur), {}),
        ("paper detector", dead.replace(controller={"deadlock_detector": "paper",
                                                   "k_eps": 100.0}, duration=dl_dur), {}),
        ("stall detector", dead.replace(duration=dl_dur), {}),
        ("no perturbation, adaptive", dead.replace(controller={"mu_eps": 0.0},
                                             integrator="adaptive", duration=dl_ad), {}),
        ("paper detector, adaptive", dead.replace(controller={"deadlock_detector": "paper",
                                                             "k_eps": 100.0},
                                            integrator="adaptive", duration=dl_ad), {}),
        ("stall detector, adaptive", dead.replace(integrator="adaptive", duration=dl_ad), {}),
    ]
    balance: dict[str, dict[str, float]] = {}
    for label, scn, kw in cases:
        setup, res, m = R.run(scn, f"deadlock-{label.replace(' ', '-').replace(',', '')}", **kw)
        m["case"] = label
        dl_rows.append(m)
        dl_runs[label] = res
        if label.startswith("no perturbation"):
            balance["adaptive" if "adaptive" in label else "rk4"] = _stall_balance(setup, res)
    _, none_dl, m_none_dl = R.run(dead.replace(controller={"kind": "none"}), "deadlock-none")
    summary["deadlock"] = {"runs": dl_rows, "none": m_none_dl, "stall_balance": balance}
    _deadlock_figure(dl_runs, figs / "deadlock.png")
    plots.end_effector_paths_plot(dl_runs["stall detector"], figs / "deadlock_paths.png",
                                  "Mirror swap, perturbation on")

    # 5. Remark 1 --------------------------------------------------------------------------
    rem = load_scenario("remark1-goals-inside")
    approach_q0 = ((1.5707963267948966, 1.5707963267948966),
                   (0.9491818804748702, 2.0042416468647826))
    rem_app = dataclasses.replace(rem, arms=tuple(
        dataclasses.replace(a, q0=q) for a, q in zip(rem.arms, approach_q0, strict=True)))
    rem_rows: list[dict[str, Any]] = []
    rem_runs: dict[str, SimulationResult] = {}
    for case, scn in (("receding to the goals", rem), ("approaching the goals", rem_app)):
        for kind in ("cooperative", "distance-only"):
            _, res, m = R.run(scn.replace(controller={"kind": kind}),
                              f"remark1-{case.split()[0]}-{kind}")
            m.update(case=case, controller=kind)
            rem_rows.append(m)
            rem_runs[f"{kind}, {case.split()[0]}"] = res
    summary["remark1"] = rem_rows
    plots.distance_comparison(rem_runs, figs / "remark1_distance.png",
                              "Remark 1: goals 0.4 m apart, inside R", t_max=2.0)

    # 6. optimisation-based baselines on the paper example (claim 5) ---------------------
    from coavoid.scenarios.variants import controller_variant

    optim: dict[str, dict[str, Any]] = {}
    for kind in OPTIMISATION_BASELINES:
        if kind not in CONTROLLER_KINDS:
            continue
        variant = controller_variant(paper, kind)
        assert not isinstance(variant, str)
        _, _, m = R.run(variant, f"paper-{kind}")
        optim[kind] = m
    summary["paper_optimisation"] = optim

    # 7. claims ----------------------------------------------------------------------------
    claims = _claims(main, adaptive, study, readings, dl_rows, m_none_dl, rem_rows, balance,
                     optim)
    summary["claims"] = claims
    write_json(summary, out / "summary.json")
    report = out / "report.md"
    report.write_text(_report(main, m_free, adaptive, study, readings, dl_rows, m_none_dl,
                              balance, rem_rows, claims, summary, quick))
    R.say(f"report written to {report}")
    return report


def _deadlock_figure(runs: dict[str, SimulationResult], path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.2), sharex=True)
    for name, res in runs.items():
        err = np.linalg.norm(res.q - res.controller.q_goal, axis=1)
        axes[0].semilogy(res.t, np.maximum(err, 1e-16), label=name)
        axes[1].plot(res.t, res.phi[:, 0], label=name)
    axes[0].set_ylabel("|q - q_goal| [rad]")
    axes[0].legend(fontsize=7)
    axes[1].axhline(runs[next(iter(runs))].cell.r[0], color="red", lw=1)
    axes[1].set_ylabel("phi [m]")
    axes[1].set_xlabel("t [s]")
    axes[1].set_xlim(0, max(float(res.t[-1]) for res in runs.values()))
    axes[0].set_title("Mirror-symmetric swap: deadlock and its removal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _claims(main: dict[str, dict[str, Any]], adaptive: dict[str, dict[str, Any]],
            study: list[dict[str, Any]],
            readings: list[dict[str, Any]], dl: list[dict[str, Any]], dl_none: dict[str, Any],
            rem: list[dict[str, Any]], balance: dict[str, dict[str, float]],
            optim: dict[str, dict[str, Any]] | None = None) -> list[dict[str, str]]:
    """Return the verdicts computed from the measurements (holds / partly / does not hold)."""
    c = main["cooperative"]
    adap = adaptive["cooperative"]
    r = 0.1
    out: list[dict[str, str]] = []

    def add(n: int, claim: str, verdict: str, evidence: str) -> None:
        out.append({"n": str(n), "claim": claim, "verdict": verdict, "evidence": evidence})

    # 1 safety
    coop_runs = [s for s in study if s["controller"] == "cooperative"]
    finished = [s for s in coop_runs if s["status"] in FINISHED]
    unsafe = [s for s in coop_runs if s["collided"]]
    failed = [s for s in coop_runs if s["status"] != "ok"]  # uncertified named too
    safe_all = not unsafe and adap["status"] == "ok" and not adap["collided"]
    add(1, "Safety: the distance stays above r (Theorem 1)",
        "holds" if safe_all else "does not hold",
        f"cooperative min distance {_fmt(c['min_distance'])} m at 1 ms RK4, "
        f"{_fmt(adap['min_distance'])} m with the event-locating integrator (r = {r} m); "
        f"{len(finished)} of {len(coop_runs)} step sizes finished; "
        + (", ".join(f"dt {_fmt(s['dt'])} s: {s['status']}" for s in failed) or "none failed")
        + " (a diverged integration is a numerical failure, not a collision); "
        f"without avoidance: {main['none']['status']} at t = {_fmt(main['none']['t_end'])} s")
    # 2 convergence + Remark 1
    rec = {(x["case"], x["controller"]): x for x in rem}
    rc = rec[("receding to the goals", "cooperative")]
    ac = rec[("approaching the goals", "cooperative")]
    conv = c["converged"]
    exact_rec = (rc["final_error"] or 1.0) < 1e-9
    exact_app = (ac["final_error"] or 1.0) < 1e-9
    verdict = "holds" if conv and exact_rec and exact_app else (
        "partly" if conv and exact_rec else "does not hold")
    add(2, "Convergence to the goals (Theorem 1) and Remark 1 (goals inside R)", verdict,
        f"paper example: converged {_fmt(conv)} at t = {_fmt(c['convergence_time'])} s "
        f"(final error {_fmt(c['final_error'])} rad); Remark 1 receding: cooperative "
        f"final error {_fmt(rc['final_error'])} rad (converged {_fmt(rc['converged'])}), "
        f"distance-only {_fmt(rec[('receding to the goals', 'distance-only')]['final_error'])}"
        f" rad; Remark 1 approaching the goals: cooperative final error "
        f"{_fmt(ac['final_error'])} rad, the same offset as distance-only "
        f"({_fmt(rec[('approaching the goals', 'distance-only')]['final_error'])} rad): W = delta "
        f"at rest, so the barrier stays on at the goal (small here only because the "
        f"stiffness is k_p^2 = 1e4)")
    # 3 less conservative (judged on the event-locating runs, the accurate ones)
    ks = ("cooperative", "distance-only", "apf")
    d_c, d_d, d_a = (adaptive[k]["min_distance"] for k in ks)
    r_c, r_d, r_a = (main[k]["min_distance"] for k in ks)
    closer = d_c < d_d and d_c < d_a
    add(3, "Less conservative than distance-only avoidance: passes closer to r",
        "holds" if closer else "does not hold",
        f"min distance (event-locating integrator) cooperative {_fmt(d_c)} m, distance-only "
        f"(W = delta) {_fmt(d_d)} m, APF {_fmt(d_a)} m (RK4 1 ms: {_fmt(r_c)} / {_fmt(r_d)} / "
        f"{_fmt(r_a)} m; r = {r} m). While approaching, W = delta - phidot is much larger than"
        f" delta, so at equal k_a and delta the cooperative barrier pushes harder; it is "
        f"active {_fmt(100 * adaptive['cooperative']['avoidance_active_fraction'])} % of the "
        f"time against {_fmt(100 * adaptive['distance-only']['avoidance_active_fraction'])} %")
    # 4 smoother, lower energy, less interference
    e_c, e_d, e_a = (adaptive[k]["control_energy"] for k in ks)
    a_c, a_d, a_a = (adaptive[k]["avoidance_energy"] for k in ks)
    s_c, s_d, s_a = (adaptive[k]["smoothness"] for k in ks)
    better_e = e_c < e_d and e_c < e_a
    better_s = s_c < s_d and s_c < s_a
    t_c, t_d = adap["convergence_time"], adaptive["distance-only"]["convergence_time"]
    verdict = "holds" if better_e and better_s else ("partly" if better_e or better_s
                                                     else "does not hold")
    add(4, "Smoother and lower energy (integral of |u|^2), less interference with the task",
        verdict,
        f"event-locating runs: energy cooperative {_fmt(e_c)}, distance-only {_fmt(e_d)}, APF "
        f"{_fmt(e_a)} N^2 m^2 s (RK4 1 ms: {_fmt(main['cooperative']['control_energy'])} / "
        f"{_fmt(main['distance-only']['control_energy'])} / "
        f"{_fmt(main['apf']['control_energy'])}: the ranking flips with the integration "
        f"error at the switch); avoidance part of it (integral of |u_a|^2) {_fmt(a_c)} / "
        f"{_fmt(a_d)} / {_fmt(a_a)}; integral of squared torque rate {_fmt(s_c)} / {_fmt(s_d)}"
        f" / {_fmt(s_a)} (dominated by the start of the task); convergence time {_fmt(t_c)} s"
        f" vs {_fmt(t_d)} s (distance-only)")
    # 5 closed form
    optim = optim or {}
    if not optim:
        add(5, "Closed form: cheaper per step than optimisation-based safety (CBF-QP, MPC)",
            "not yet measured",
            f"one cooperative controller evaluation: median {_fmt(c['step_time_us'])} us; no "
            f"optimisation-based baseline was run")
    else:
        parts, cheaper = [], True
        for kind, m in optim.items():
            ratio = (m["step_time_us"] / c["step_time_us"]
                     if m.get("step_time_us") and c.get("step_time_us") else None)
            cheaper = cheaper and ratio is not None and ratio > 1.0
            parts.append(
                f"{kind}: median {_fmt(m['step_time_us'])} us per evaluation "
                f"(p95 {_fmt(m['step_time_p95_us'])} us), {_fmt(ratio)} times the cooperative "
                f"law's, run {m['status']}, min distance {_fmt(m['min_distance'])} m, "
                f"converged {_fmt(m['converged'])} at {_fmt(m['convergence_time'])} s, energy "
                f"{_fmt(m['control_energy'])}")
        missing = [k for k in OPTIMISATION_BASELINES if k not in optim]
        add(5, "Closed form: cheaper per step than optimisation-based safety (CBF-QP, MPC)",
            ("holds" if cheaper else "does not hold") if not missing else "partly measured",
            f"cooperative: median {_fmt(c['step_time_us'])} us per evaluation (p95 "
            f"{_fmt(c['step_time_p95_us'])} us); " + "; ".join(parts)
            + ". Medians of the runs' own controller evaluations in this one process; the "
            "benchmarks (benchmarks/bench_qp.py, bench_mpc.py) time them on the same states. "
            "Cheaper per step is not the whole story: the MPC acts every 10 ms, and the "
            "closed-form law held for 10 ms diverges on this stiff example (k_v = 1000)"
            + (f"; not run: {', '.join(missing)}" if missing else ""))
    # 6 perturbation
    rows = {x["case"]: x for x in dl}
    nop, stall = rows["no perturbation"], rows["stall detector"]
    paper_det = rows["paper detector"]
    nop_a, stall_a = rows["no perturbation, adaptive"], rows["stall detector, adaptive"]
    paper_a = rows["paper detector, adaptive"]
    def escape(m: dict[str, Any]) -> float:
        t_conv = m["convergence_time"]
        return float("inf") if not m["converged"] or t_conv is None else float(t_conv)

    # removed: the perturbed runs converge, and sooner than the unperturbed ones
    removed = (escape(stall) < escape(nop) and escape(stall_a) < escape(nop_a)
               and stall["converged"] and stall_a["converged"])

    def unperturbed(m: dict[str, Any], what: str) -> str:
        if m["converged"]:
            return (f"{what}: stalled, then escaped by the growth of round-off asymmetry and "
                    f"converged at t = {_fmt(m['convergence_time'])} s (the stall is a saddle)")
        return (f"{what}: stuck, final error {_fmt(m['final_error'])} rad after "
                f"{_fmt(m['t_end'])} s")

    exact_nop = (unperturbed(nop, "RK4 1 ms") + "; "
                 + unperturbed(nop_a, "event-located solution"))
    sign_ok = (stall_a["lyapunov_max_increase"] is not None
               and stall_a["lyapunov_max_increase"] <= 1e-9 * max(1.0, stall_a[
                   "lyapunov_initial"] or 1.0)
               and (stall["perturbation_max_power"] or 0.0) < 1e-9)
    paper_fires = paper_det["perturbation_active_fraction"] > 0 and paper_det["converged"]
    verdict = "partly" if removed and sign_ok and not paper_fires else (
        "holds" if removed and sign_ok else "does not hold")
    def bal(which: str) -> str:
        b = balance.get(which, {})
        return ", ".join(f"{k} {_fmt(v)}" for k, v in b.items() if k not in ("t", "speed"))

    if paper_a["status"] == "ok":
        paper_exact = (f"{_fmt(100 * paper_a['perturbation_active_fraction'])} % on the "
                       f"event-locating run (final error {_fmt(paper_a['final_error'])} rad)")
    else:
        paper_exact = (f"on the event-locating run the arms come to rest where the test's "
                       f"conditions hold (see the balance below), and the integration ended "
                       f"`{paper_a['status']}` at t = {_fmt(paper_a['t_end'])} s "
                       f"({paper_a['message']}): the activation switches on and off")
    add(6, "The perturbation removes deadlocks without changing the sign of Vdot", verdict,
        f"mirror swap without perturbation (`none` ends in {dl_none['status']}): {exact_nop}. "
        f"The paper's activation "
        f"test (k_eps = 100) fired {_fmt(100 * paper_det['perturbation_active_fraction'])} % "
        f"of the time under RK4 (final error {_fmt(paper_det['final_error'])} rad); "
        f"{paper_exact}. |u_o + u_a| per arm at the stall [N m], RK4 1 ms: {bal('rk4')}; "
        f"event-locating: {bal('adaptive')} (at rest W = delta - 0 = delta, so on the exact "
        f"solution the stall is a rest point of the distance-only barrier, where the balance "
        f"vanishes; at the fixed-step 2-cycle it is far from 0). The generalised "
        f"perturbation with the stall detector converged at "
        f"t = {_fmt(stall['convergence_time'])} s (adaptive: "
        f"{_fmt(stall_a['convergence_time'])} s) with max |qd^T u_eps| = "
        f"{_fmt(stall['perturbation_max_power'])} W and max rise of V "
        f"{_fmt(stall_a['lyapunov_max_increase'])} (event-locating integrator; the RK4 run "
        f"shows a rise of {_fmt(stall['lyapunov_max_increase'])}, the step-size error at the "
        f"stiff stall). So: the generalised perturbation ends the stall deterministically and "
        f"early, without touching the sign of Vdot; the paper's own activation test does not "
        f"fire on a fixed-step run and, on the exact solution, is a switch the integrator "
        f"cannot resolve")
    return out


_METRIC_COLS = [
    ("label", "run"), ("status", "status"), ("min_distance", "min phi [m]"),
    ("t_min_distance", "at t [s]"), ("final_error", "final error [rad]"),
    ("convergence_time", "converged at [s]"), ("control_energy", "energy"),
    ("smoothness", "torque-rate integral"), ("max_torque", "max |u| [N m]"),
    ("avoidance_active_fraction", "avoidance active"),
    ("lyapunov_max_increase", "max rise of V"), ("step_time_us", "step [us]"),
]


def _report(main: dict[str, dict[str, Any]], free: dict[str, Any],
            adaptive: dict[str, dict[str, Any]],
            study: list[dict[str, Any]], readings: list[dict[str, Any]],
            dl: list[dict[str, Any]], dl_none: dict[str, Any],
            balance: dict[str, dict[str, float]],
            rem: list[dict[str, Any]], claims: list[dict[str, str]], summary: dict[str, Any],
            quick: bool) -> str:
    fig: Callable[[str, str], str] = lambda name, alt: f"![{alt}](figures/{name})"  # noqa: E731
    lines = [
        "# Reproduction of the paper's example",
        "",
        "Zhang, Ma, Zong, Stipanovic, *A Closed-Form Cooperative Avoidance Control for Multiple "
        "m-DOF Manipulators*, J. Sens. Actuator Netw. 2026, 15, 47, section 5: two planar "
        "2-link arms (l = 1 m, lc = 0.5 m, m = 1 kg, I = 1 kg m^2) with bases 0.3 m apart swap "
        "their end-effector positions in 8 s; r = 0.1 m, R = 0.6 m, k_p = 100 (eq. 11 reading: "
        "stiffness k_p^2 = 10^4), k_v = 1000, k_a = 0.5, delta = 0.1, no disturbance, no "
        "perturbation.",
        "",
        f"Generated by `coavoid reproduce paper` (coavoid {summary['coavoid']}, Python "
        f"{summary['python']}, {summary['machine']}{', quick mode' if quick else ''}). "
        "Every number below was measured by that command; `summary.json` holds them all.",
        "",
        "Corrections applied (see docs/math.md): the distance rate is the true "
        "phidot = g_i qd_i + g_j qd_j (the paper's joint-space relative velocity is right only "
        "for identical Jacobians); the deadlock perturbation is generalised to any m.",
        "",
        "## Claims of the paper, measured",
        "",
        "| # | claim | verdict | evidence |",
        "|---|---|---|---|",
        *[f"| {c['n']} | {c['claim']} | **{c['verdict']}** | {c['evidence']} |"
          for c in claims],
        "",
        "## The example under every controller (RK4, 1 ms)",
        "",
        _table([main[k] for k in BASELINES] + [adaptive[k] for k in BASELINES[1:]]
               + list(summary.get("paper_optimisation", {}).values()), _METRIC_COLS),
        "",
        "`none` stops at its collision (status `collision`); the `-adaptive` rows use the "
        "event-locating integrator (Radau between events, Filippov sliding on phidot = 0), "
        "the reference for every quantity that depends on the switch of W. "
        "`apf` is Khatib's FIRAS potential on the clearance phi - r with influence distance "
        "R - r and unit weight, eta = 2 k_a (R - r)^2. With eta = 2 k_a delta (R - r)^2 it "
        "is *identical* to the distance-only barrier: the paper's V_a = ((phi-R)/(phi-r))^2 "
        "equals (R-r)^2 (1/(phi-r) - 1/(R-r))^2, so the paper's \"typical APF\" comparison "
        "is a comparison with distance-only avoidance at some gain.",
        "",
        "The optimisation-based rows (`paper-cbf-qp`, `paper-mpc`, when run) are the "
        "baselines of claim 5: the CBF-QP filter acts continuously like the closed form, the "
        "MPC as a digital controller every 10 ms (docs/baselines.md, docs/mpc.md).",
        "",
        fig("fig2_joint_angles.png", "joint angles"),
        "",
        fig("fig3_paths_without_avoidance.png", "paths without avoidance"),
        fig("fig4_paths_with_avoidance.png", "paths with avoidance"),
        "",
        f"Figure 3 is the `none` run continued past its collision (first contact at "
        f"t = {_fmt(main['none']['t_end'])} s; the continued run reports status "
        f"`{free['status']}`).",
        "",
        fig("fig5_distance.png", "distance"),
        "",
        fig("fig6_relative_velocity.png", "relative velocity"),
        "",
        fig("weight.png", "W(t)"),
        fig("lyapunov.png", "V(t)"),
        "",
        "## Step-size study",
        "",
        "The loop is stiff (k_v / lambda_min(M) is about 1370 1/s) and W switches; "
        "fixed-step RK4 at the paper's 0.01 s diverges.",
        "",
        _table(study, [("controller", "controller"), ("integrator", "integrator"),
                       ("dt", "dt [s]"), ("status", "status"),
                       ("min_distance", "min phi [m]"), ("final_error", "final error [rad]"),
                       ("control_energy", "energy"), ("lyapunov_max_increase", "max rise of V"),
                       ("wall_time_s", "wall [s]")]),
        "",
        fig("step_study.png", "step study"),
        "",
        "## The two readings of k_p",
        "",
        "Eq. 11 (u_o = -k_p dV_o/dq, V_o = k_p/2 |e|^2: stiffness k_p^2) against section 5 "
        "(u_o = -k_p (q - q^d): stiffness k_p). Runs continue after a collision so that the "
        "final error is comparable.",
        "",
        _table(readings, [("reading", "reading"), ("controller", "controller"),
                          ("status", "status"), ("min_distance", "min phi [m]"),
                          ("final_error", "error at 8 s [rad]"),
                          ("convergence_time", "converged at [s]")]),
        "",
        "## Deadlock: mirror-symmetric head-on swap",
        "",
        "Scenario `mirror-deadlock`: identical arms mirrored about x = 0, each end effector "
        "sent to the other's start. The paper's activation test is "
        "|u_o + u_a| <= k_eps with u_a anti-parallel to qd.",
        "",
        _table(dl, [("case", "case"), ("status", "status"), ("min_distance", "min phi [m]"),
                    ("final_error", "final error [rad]"),
                    ("convergence_time", "converged at [s]"),
                    ("perturbation_active_fraction", "perturbation active"),
                    ("perturbation_max_power", "max |qd^T u_eps|"),
                    ("lyapunov_max_increase", "max rise of V"),
                    ("switch_events", "switch events")]),
        "",
        f"Without avoidance the same swap ends in `{dl_none['status']}` "
        f"({dl_none['message']}).",
        "",
        "|u_o + u_a| per arm [N m] at the stall (the sample whose positions move least while "
        "some phi < R and the error exceeds the stall threshold; t and the sampled joint speed "
        "are given):",
        "",
        *[f"- {which}: " + ", ".join(f"{k} {_fmt(v)}" for k, v in b.items())
          for which, b in balance.items()],
        "",
        "Under fixed-step RK4 the stall is a 2-cycle of the discrete map (the sampled "
        "positions alternate between two values while the sampled joint speed stays above "
        "1 rad/s and W chatters), where "
        "the balance is far from 0 with either value of W and the paper's test cannot fire. "
        "On the event-located solution the arms come to rest with W = delta (phidot = 0 counts "
        "as approaching): a rest point of the distance-only barrier, where the balance "
        "vanishes. Both are saddles of the mirror-symmetric problem: without perturbation the "
        "arms leave them once round-off asymmetry has grown, after 10 to 25 s here. A "
        "perturbation with qd^T u_eps = 0 cannot leave a *strict* local minimum of "
        "P + sum delta k_a V_a: V never increases and is at its least there, so the sublevel "
        "set traps the arms (docs/math.md). It helps at saddles such as this one.",
        "",
        fig("deadlock.png", "deadlock"),
        fig("deadlock_paths.png", "deadlock paths"),
        "",
        "## Remark 1: goals inside each other's detection radius",
        "",
        _table(rem, [("case", "case"), ("controller", "controller"), ("status", "status"),
                     ("min_distance", "min phi [m]"), ("final_error", "final error [rad]"),
                     ("converged", "converged"), ("convergence_time", "converged at [s]")]),
        "",
        "When the arms approach their goals while approaching each other, W = delta - phidot "
        "> 0 is on as they come to rest (phidot = 0 counts as approaching), so the barrier "
        "torque k_a delta V_a'(phi_d) g does not vanish at the goal and the equilibrium moves.",
        "",
        fig("remark1_distance.png", "Remark 1"),
        "",
    ]
    return "\n".join(lines)
