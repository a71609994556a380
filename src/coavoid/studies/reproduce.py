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
from coavoid.sim.metrics import compute_metrics, end_effector_paths
from coavoid.sim.result import FINISHED
from coavoid.sim.simulate import SimulationResult
from coavoid.sim.status import SOUND
from coavoid.studies.pool import map_jobs

BASELINES = ("none", "distance-only", "apf", "cooperative")
OPTIMISATION_BASELINES = OPTIMISATION_KINDS
STEPS_FULL = (0.01, 2e-3, 1e-3, 5e-4, 2.5e-4)
STEPS_QUICK = (0.01, 1e-3, 5e-4)
CLAIM_TOL = 0.05
"""Relative tolerance of the claims' comparisons: ``x`` is lower than ``y`` when
``x < (1 - CLAIM_TOL) y``, higher when ``x > (1 + CLAIM_TOL) y``, else the same."""
TIMING_MARGIN = 0.25
"""Claim 5: a controller is cheaper per step when the other's interleaved median time is
more than ``1 + TIMING_MARGIN`` times its own (a margin no machine load moves)."""
SWEEP_KA = (0.005, 0.05, 0.5)
"""Claim 3: the avoidance gains ``k_a`` of the sweep (the paper's 0.5 and below)."""
SWEEP_DELTA = (0.02, 0.1, 0.5)
"""Claim 3: the offsets ``delta`` [m/s] of the sweep (the paper's 0.1 in the middle)."""
SWEEP_DT, SWEEP_DURATION = 5e-4, 1.5
"""Claim 3: the sweep's RK4 step [s] (its min distances agree with the event-located
ones to 3e-4 m) and duration [s] (the closest approach is at about 0.1 s)."""


@dataclasses.dataclass(frozen=True)
class _Job:
    """One run of the reproduction: a scenario and how to run and keep it.

    Attributes:
        label: The run's name (its directory under ``runs/``; its key).
        scenario: The scenario.
        overrides: Passed on to :meth:`~coavoid.scenarios.build.Setup.simulate`.
        phidot_form: Replace the cooperative controller's ``phidot_form`` (the paper's
            own distance rate); ``None``: as built.
        write: Write the run's directory when the study writes trajectories
            (``False``: only its metrics, as :func:`compute_metrics` gives them).
        keep: Return the run's log (``False``: only its metrics).
    """

    label: str
    scenario: Scenario
    overrides: tuple[tuple[str, Any], ...] = ()
    phidot_form: str | None = None
    write: bool = True
    keep: bool = True

    @property
    def cost(self) -> float:
        """An estimate of the run's cost (the pool's order): its samples, weighted.

        A sample of the event-locating integrator costs about :data:`ADAPTIVE_WEIGHT`
        compiled RK4 steps, one of an optimisation-based controller (run by the
        reference simulator) about :data:`OPTIMISATION_WEIGHT`.
        """
        steps = self.scenario.duration / self.scenario.dt
        if self.scenario.integrator == "adaptive":
            return ADAPTIVE_WEIGHT * steps
        if self.scenario.controller.kind in OPTIMISATION_KINDS:
            return OPTIMISATION_WEIGHT * steps
        return steps


ADAPTIVE_WEIGHT = 30.0
"""Cost of an event-located sample in compiled RK4 steps (measured on the paper example:
about 0.3 ms against 10 us)."""
OPTIMISATION_WEIGHT = 100.0
"""Cost of a sample of the CBF-QP filter or the MPC in compiled RK4 steps."""
WARM_S = 0.005
"""Simulated time [s] of the warm-up runs (:func:`warm_group`)."""


def warm_group(index: int) -> None:
    """Compile (or load) one group of the numba kernels the reproduction's runs use.

    Group 0: the compiled RK4 engine (every closed-form run at a fixed step); group 1: the
    event-locating integrator's kernels and the CBF-QP filter with the reference
    simulator.  The pool runs one group per worker before the runs
    (:func:`~coavoid.studies.pool.map_jobs`, ``warm``), so each kernel is compiled once
    and no run's wall-time limit pays for a compile.

    Args:
        index: The group, 0 or 1 (others: nothing).
    """
    from coavoid.scenarios.variants import controller_variant

    paper = load_scenario("paper-dual-2dof").replace(duration=WARM_S)
    if index == 0:
        build(paper).simulate(engine="compiled")
    elif index == 1:
        build(paper.replace(integrator="adaptive")).simulate()
        if "cbf-qp" in CONTROLLER_KINDS:
            variant = controller_variant(paper, "cbf-qp")
            assert not isinstance(variant, str)
            build(variant).simulate()


@dataclasses.dataclass(frozen=True)
class _WarmGroup:
    """:func:`warm_group` of one group, picklable for the pool."""

    index: int

    def __call__(self) -> None:
        warm_group(self.index)


def _job(label: str, scenario: Scenario, **overrides: Any) -> _Job:
    return _Job(label=label, scenario=scenario, overrides=tuple(overrides.items()))


def _execute(job: _Job, out: Path, trajectories: bool
             ) -> tuple[SimulationResult | None, dict[str, Any]]:
    """Run one job (in a worker or here) and return its log (if kept) and metrics."""
    setup = build(job.scenario)
    if job.phidot_form is not None:
        ctrl: Any = setup.controller  # a CooperativeController (a dataclass)
        setup = dataclasses.replace(setup, controller=dataclasses.replace(
            ctrl, phidot_form=job.phidot_form))
    res = setup.simulate(**dict(job.overrides))
    if trajectories and job.write:
        m = write_run(res, out / "runs" / job.label, scenario=setup.scenario.to_dict(),
                      figures=False)
    else:
        m = compute_metrics(res)
    if job.write:
        m["label"] = job.label
    return (res if job.keep else None), m


@dataclasses.dataclass(frozen=True)
class _Task:
    """:func:`_execute` with the study's output settings, picklable for the pool."""

    out: Path
    trajectories: bool

    def __call__(self, job: _Job) -> tuple[SimulationResult | None, dict[str, Any]]:
        return _execute(job, self.out, self.trajectories)


class _Runner:
    def __init__(self, out: Path, progress: bool, trajectories: bool, workers: int,
                 engine: str = "auto") -> None:
        self.out = out
        self.engine = engine
        self.progress = progress
        self.trajectories = trajectories
        self.workers = workers
        self.t0 = time.perf_counter()

    def say(self, msg: str) -> None:
        if self.progress:
            print(f"[{time.perf_counter() - self.t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    def _done(self, job: _Job, result: tuple[SimulationResult | None, dict[str, Any]]
              ) -> None:
        m = result[1]
        if job.write:
            self.say(f"{job.label}: {m['status']}, min distance {_fmt(m['min_distance'])} m, "
                     f"final error {_fmt(m['final_error'])} rad")

    def run_all(self, jobs: list[_Job]
                ) -> dict[str, tuple[SimulationResult | None, dict[str, Any]]]:
        """Run every job (on the pool when ``workers > 1``), keyed by label."""
        labels = [job.label for job in jobs]
        assert len(set(labels)) == len(labels), "job labels must be unique"
        jobs = [dataclasses.replace(job, overrides=(*job.overrides, ("engine", self.engine)))
                for job in jobs]
        if self.workers > 1:
            from coavoid.model.compile_notice import say_if_cold

            # the workers compile in silence: the parent, which sees the same numba
            # cache, says so before they start
            say_if_cold(m for name, m in list(sys.modules.items())
                        if name.startswith("coavoid.") and m is not None)
            self.say(f"{len(jobs)} runs on {self.workers} worker processes")
        results = map_jobs(_Task(self.out, self.trajectories), jobs, workers=self.workers,
                           cost=lambda job: job.cost, done=self._done,
                           warm=[_WarmGroup(i) for i in range(2)])
        return dict(zip(labels, results, strict=True))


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


def _jobs(paper: Scenario, dead: Scenario, rem: Scenario, rem_app: Scenario, quick: bool
          ) -> list[_Job]:
    """Every run of the reproduction, in the order of the report's sections."""
    from coavoid.scenarios.variants import controller_variant

    jobs = [_job(f"paper-{kind}", paper.replace(controller={"kind": kind}))
            for kind in BASELINES]
    jobs.append(_job("paper-none-continued", paper.replace(controller={"kind": "none"}),
                     stop_on_collision=False))
    jobs += [_job(f"paper-{kind}-adaptive",
                  paper.replace(controller={"kind": kind}, integrator="adaptive"))
             for kind in BASELINES[1:]]
    jobs.append(_job("paper-cooperative-adaptive-0.5ms",
                     paper.replace(integrator="adaptive", dt=5e-4)))
    # 2. step-size study
    for kind in ("cooperative", "distance-only"):
        jobs += [_job(f"step-{kind}-{dt:g}", paper.replace(controller={"kind": kind}, dt=dt))
                 for dt in (STEPS_QUICK if quick else STEPS_FULL)]
        jobs.append(dataclasses.replace(_job(
            f"step-{kind}-adaptive", paper.replace(controller={"kind": kind},
                                                   integrator="adaptive")), keep=False))
    # 3. both readings of k_p, the time scale, the paper's own rate in W
    jobs += [_job(f"reading-{reading}-{kind}",
                  paper.replace(controller={"kind": kind, "kp_reading": reading}),
                  stop_on_collision=False)
             for reading in ("eq11", "section5") for kind in ("none", "cooperative")]
    jobs += [_job(f"timescale-section5-{kind}",
                  paper.replace(controller={"kind": kind, "kp_reading": "section5"},
                                duration=40.0), stop_on_collision=False)
             for kind in ("none", "cooperative")]
    jobs += [_Job(label=f"phidot-{form}-{dt:g}", scenario=paper.replace(dt=dt),
                  phidot_form=form, write=False)
             for dt in (1e-3, 5e-4) for form in ("true", "paper")]
    # 4. deadlock
    jobs += [_job(f"deadlock-{label.replace(' ', '-').replace(',', '')}", scn)
             for label, scn in _deadlock_cases(dead, quick)]
    jobs.append(dataclasses.replace(_job("deadlock-none", dead.replace(
        controller={"kind": "none"})), keep=False))
    # 5. Remark 1
    jobs += [_job(f"remark1-{case.split()[0]}-{kind}", scn.replace(controller={"kind": kind}))
             for case, scn in (("receding to the goals", rem),
                               ("approaching the goals", rem_app))
             for kind in ("cooperative", "distance-only")]
    # 6. optimisation-based baselines
    for kind in OPTIMISATION_BASELINES:
        if kind not in CONTROLLER_KINDS:
            continue
        variant = controller_variant(paper, kind)
        assert not isinstance(variant, str)
        jobs.append(dataclasses.replace(_job(f"paper-{kind}", variant), keep=False))
    # 7. claim 3: the sweep of k_a and delta
    jobs += [_Job(label=f"sweep-{kind}-{k_a:g}-{delta:g}", write=False, keep=False,
                  scenario=paper.replace(controller={"kind": kind, "ka": k_a, "delta": delta},
                                         dt=SWEEP_DT, duration=SWEEP_DURATION))
             for k_a in SWEEP_KA for delta in SWEEP_DELTA
             for kind in ("cooperative", "distance-only")]
    return jobs


def _deadlock_cases(dead: Scenario, quick: bool) -> list[tuple[str, Scenario]]:
    """The deadlock study's runs of the mirror swap: label and scenario."""
    dl_dur = 20.0 if quick else 40.0
    dl_ad = 15.0 if quick else 20.0
    return [
        ("no perturbation", dead.replace(controller={"mu_eps": 0.0}, duration=dl_dur)),
        ("paper detector", dead.replace(controller={"deadlock_detector": "paper",
                                                   "k_eps": 100.0}, duration=dl_dur)),
        ("stall detector", dead.replace(duration=dl_dur)),
        ("no perturbation, adaptive", dead.replace(controller={"mu_eps": 0.0},
                                             integrator="adaptive", duration=dl_ad)),
        ("paper detector, adaptive", dead.replace(controller={"deadlock_detector": "paper",
                                                             "k_eps": 100.0},
                                            integrator="adaptive", duration=dl_ad)),
        ("stall detector, adaptive", dead.replace(integrator="adaptive", duration=dl_ad)),
    ]


def reproduce_paper(out: Path, *, quick: bool = False, progress: bool = True,
                    trajectories: bool = True, workers: int = 1, engine: str = "auto"
                    ) -> Path:
    """Run the whole reproduction and write ``out/report.md``.

    Beside the report: ``figures/``, ``summary.json`` and, with ``trajectories``, one run
    directory per run under ``runs/`` (as ``coavoid run --out`` writes them; see
    ``docs/formats.md``).  The runs are independent of each other; with ``workers > 1``
    they go through a process pool (:func:`~coavoid.studies.pool.map_jobs`) and the
    report holds the same numbers (except wall times), since every run computes the same
    numbers wherever it runs.

    Args:
        out: The output directory (created if missing).
        quick: Fewer step sizes and shorter deadlock runs (a smoke test, not the
            committed report).
        progress: Print one line per run to stderr.
        trajectories: Write every run's directory under ``out/runs``; ``False``: compute
            the metrics only.
        workers: Worker processes for the runs; ``1``: every run in this process.
        engine: The simulation engine of every run (``"auto"``: the compiled engine where
            it applies, the reference simulator for the rest, e.g. the adaptive
            integrator and the optimisation baselines; ``"reference"``: the reference
            simulator for all; see :func:`~coavoid.sim.simulate.simulate`).

    Returns:
        The path of ``report.md``.
    """
    from coavoid.output import plots

    out.mkdir(parents=True, exist_ok=True)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    R = _Runner(out, progress, trajectories, workers, engine)
    paper = load_scenario("paper-dual-2dof")
    dead = load_scenario("mirror-deadlock")  # deadlock = "given": the paper's settings
    rem = load_scenario("remark1-goals-inside")
    approach_q0 = ((1.5707963267948966, 1.5707963267948966),
                   (0.9491818804748702, 2.0042416468647826))
    rem_app = dataclasses.replace(rem, arms=tuple(
        dataclasses.replace(a, q0=q) for a, q in zip(rem.arms, approach_q0, strict=True)))
    summary: dict[str, Any] = {"coavoid": __version__, "python": platform.python_version(),
                               "machine": platform.machine(), "quick": quick}
    done = R.run_all(_jobs(paper, dead, rem, rem_app, quick))

    def got(label: str) -> tuple[SimulationResult, dict[str, Any]]:
        res, m = done[label]
        assert res is not None, label
        return res, m

    # 1. the paper example under every controller (1 ms RK4) -------------------------------
    runs: dict[str, SimulationResult] = {}
    main: dict[str, dict[str, Any]] = {}
    for kind in BASELINES:
        runs[kind], main[kind] = got(f"paper-{kind}")
    free, m_free = got("paper-none-continued")
    adaptive: dict[str, dict[str, Any]] = {}
    adaptive_runs: dict[str, SimulationResult] = {}
    for kind in BASELINES[1:]:
        adaptive_runs[kind], adaptive[kind] = got(f"paper-{kind}-adaptive")
    # claim 4: every controller applies the same torques until avoidance first acts; the
    # energy and the torque rate are compared after that start-up window
    t_window = min(_avoidance_start(runs[k]) for k in BASELINES[1:])
    free_paths = end_effector_paths(free)
    for kind in BASELINES[1:]:
        for rows, res_k in ((main, runs[kind]), (adaptive, adaptive_runs[kind])):
            rows[kind].update(_task_measures(res_k, t_window, free_paths))
    res_half, m_half = got("paper-cooperative-adaptive-0.5ms")
    m_half.update(_task_measures(res_half, t_window, None))
    summary["paper"] = main
    summary["paper_adaptive"] = adaptive
    summary["claim4_window_s"] = t_window
    summary["paper_adaptive_half_ms"] = m_half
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
            res, m = got(f"step-{kind}-{dt:g}")
            if m["status"] in SOUND:
                m.update(_task_measures(res, t_window, None))
            study.append({"controller": kind, "integrator": "rk4", **m})
        m = done[f"step-{kind}-adaptive"][1]
        study.append({"controller": kind, "integrator": "adaptive", **m})
    summary["step_study"] = study
    plots.step_study(study, figs / "step_study.png")

    # 3. both readings of k_p --------------------------------------------------------------
    readings: list[dict[str, Any]] = []
    for reading in ("eq11", "section5"):
        for kind in ("none", "cooperative"):
            res, m = got(f"reading-{reading}-{kind}")
            readings.append({"reading": reading, "controller": kind, **m,
                             **_time_scale(res)})
    summary["kp_readings"] = readings
    # the time scale: the paper's figures converge in about 8 s (800 steps of 0.01 s)
    # (the eq. 11 rows are the 8 s runs above: that reading converges long before 8 s)
    scale = [m for m in readings if m["reading"] == "eq11"]
    for kind in ("none", "cooperative"):
        res, m = got(f"timescale-section5-{kind}")
        scale.append({"reading": "section5", "controller": kind, **m, **_time_scale(res)})
    summary["time_scale"] = scale

    # the paper's own rate in W (SPEC correction 1 undone), measured on the example
    literal: list[dict[str, Any]] = []
    for dt in (1e-3, 5e-4):
        for form in ("true", "paper"):
            res, m = got(f"phidot-{form}-{dt:g}")
            m.update(form=form, dt=dt, **_rate_disagreement(res))
            R.say(f"phidot {form} at dt {dt:g}: {m['status']}, min distance "
                  f"{_fmt(m['min_distance'])} m")
            literal.append(m)
    summary["phidot_forms"] = literal

    # 4. deadlock -------------------------------------------------------------------------
    dl_rows: list[dict[str, Any]] = []
    dl_runs: dict[str, SimulationResult] = {}
    balance: dict[str, dict[str, float]] = {}
    for label, scn in _deadlock_cases(dead, quick):
        res, m = got(f"deadlock-{label.replace(' ', '-').replace(',', '')}")
        m["case"] = label
        dl_rows.append(m)
        dl_runs[label] = res
        if label.startswith("no perturbation"):
            balance["adaptive" if "adaptive" in label else "rk4"] = _stall_balance(
                build(scn), res)
    m_none_dl = done["deadlock-none"][1]
    summary["deadlock"] = {"runs": dl_rows, "none": m_none_dl, "stall_balance": balance}
    _deadlock_figure(dl_runs, figs / "deadlock.png")
    plots.end_effector_paths_plot(dl_runs["stall detector"], figs / "deadlock_paths.png",
                                  "Mirror swap, perturbation on")

    # 5. Remark 1 --------------------------------------------------------------------------
    rem_rows: list[dict[str, Any]] = []
    rem_runs: dict[str, SimulationResult] = {}
    for case in ("receding to the goals", "approaching the goals"):
        for kind in ("cooperative", "distance-only"):
            res, m = got(f"remark1-{case.split()[0]}-{kind}")
            m.update(case=case, controller=kind, W_final=float(np.max(res.W[-1])))
            rem_rows.append(m)
            rem_runs[f"{kind}, {case.split()[0]}"] = res
    summary["remark1"] = rem_rows
    plots.distance_comparison(rem_runs, figs / "remark1_distance.png",
                              "Remark 1: goals 0.4 m apart, inside R", t_max=2.0)

    # 6. optimisation-based baselines on the paper example (claim 5) ---------------------
    optim: dict[str, dict[str, Any]] = {}
    for kind in OPTIMISATION_BASELINES:
        if kind not in CONTROLLER_KINDS:
            continue
        optim[kind] = done[f"paper-{kind}"][1]
    summary["paper_optimisation"] = optim
    timing = _interleaved_timing(paper, runs["cooperative"], rounds=3 if quick else 7)
    summary["timing"] = timing

    # 7. claim 3: a small sweep of k_a and delta ------------------------------------------
    sweep: list[dict[str, Any]] = []
    for k_a in SWEEP_KA:
        for delta in SWEEP_DELTA:
            row: dict[str, Any] = {"k_a": k_a, "delta": delta}
            for kind in ("cooperative", "distance-only"):
                m = done[f"sweep-{kind}-{k_a:g}-{delta:g}"][1]
                row[kind] = {key: m[key] for key in ("status", "collided", "min_distance",
                                                     "avoidance_active_fraction")}
            sweep.append(row)
            R.say(f"sweep k_a {k_a:g}, delta {delta:g}: min distance cooperative "
                  f"{_fmt(row['cooperative']['min_distance'])} m, distance-only "
                  f"{_fmt(row['distance-only']['min_distance'])} m")
    summary["claim3_sweep"] = sweep

    # 8. claims ----------------------------------------------------------------------------
    claims = _claims(main, adaptive, study, readings, dl_rows, m_none_dl, rem_rows, balance,
                     optim, extra={"window": t_window, "half_ms": m_half, "sweep": sweep,
                                   "timing": timing, "scale": scale, "literal": literal})
    summary["claims"] = claims
    write_json(summary, out / "summary.json")
    report = out / "report.md"
    report.write_text(_report(main, m_free, adaptive, study, readings, dl_rows, m_none_dl,
                              balance, rem_rows, claims, summary, quick))
    R.say(f"report written to {report}")
    return report


def _avoidance_start(res: SimulationResult) -> float:
    """Return the first sample time [s] at which the run's avoidance torque is non-zero."""
    active = np.any(res.u_a != 0.0, axis=1)
    return float(res.t[int(np.argmax(active))]) if active.any() else float(res.t[-1])


def _task_measures(res: SimulationResult, t_window: float,
                   free_paths: np.ndarray | None) -> dict[str, Any]:
    """Return claim 4's measures of a run: energy and torque rate after ``t_window``.

    ``energy_after`` is the integral of ``|u|^2`` over ``t >= t_window`` (trapezoidal),
    ``torque_rate_after`` that of ``|du/dt|^2`` (forward differences, as the
    ``smoothness`` metric), ``energy_share_before`` the share of the whole run's energy
    built before ``t_window``.  With the no-avoidance run's end-effector paths
    ``free_paths`` (same sample times): ``path_deviation_max`` [m], the largest distance
    of an end effector from where it is at the same instant without avoidance, and
    ``path_deviation_integral`` [m s], its integral summed over the arms.
    """
    t = res.t
    keep = t >= t_window - 1e-12
    usq = np.sum(res.u ** 2, axis=1)

    def trapz(y: np.ndarray, x: np.ndarray) -> float:
        return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x))) if x.size > 1 else 0.0

    total = trapz(usq, t)
    after = trapz(usq[keep], t[keep])
    rate = np.sum((np.diff(res.u, axis=0) / np.diff(t)[:, None]) ** 2, axis=1) * np.diff(t)
    out: dict[str, Any] = {
        "energy_after": after, "energy_share_before": 1.0 - after / total if total else 0.0,
        "torque_rate_after": float(np.sum(rate[t[:-1] >= t_window - 1e-12])),
    }
    if free_paths is not None:
        paths = end_effector_paths(res)
        n = min(paths.shape[0], free_paths.shape[0])
        dev = np.linalg.norm(paths[:n] - free_paths[:n], axis=2)
        out["path_deviation_max"] = float(dev.max())
        out["path_deviation_integral"] = trapz(dev.sum(axis=1), t[:n])
    return out


def _time_scale(res: SimulationResult) -> dict[str, Any]:
    """Return the first contact time and the error at 8 s of a (long) run."""
    cell = res.cell
    hit = np.nonzero(np.any(res.phi <= cell.r, axis=1))[0]
    err = np.linalg.norm(res.q - res.controller.q_goal, axis=1)
    k8 = min(int(np.searchsorted(res.t, 8.0 - 1e-9)), res.t.size - 1)
    return {"first_contact": float(res.t[hit[0]]) if hit.size else None,
            "error_at_8s": float(err[k8])}


def _rate_disagreement(res: SimulationResult) -> dict[str, Any]:
    """Compare the paper's rate ``dphi/dq_i (qd_i - qd_j)`` with the true one in a run.

    Over the samples with the pair inside R: ``rate_sign_differs`` the share where the
    paper's rate of either arm has another sign than the true ``phidot`` (so ``W`` takes
    the other branch), ``rate_max_difference`` [m/s] the largest difference.
    """
    cell = res.cell
    inside = np.nonzero(np.any(res.phi < cell.R, axis=1))[0]
    differs, worst = 0, 0.0
    (a, b), = cell.pair_arms[:1]
    sa, sb = cell.slices[a], cell.slices[b]
    for k in inside:
        st = cell.state(res.q[k], res.qd[k])
        g, qd = st.grad[0], st.qd
        true = float(st.phidot[0])
        rel = qd[sa] - qd[sb]
        rates = (float(g[sa] @ rel), float(-(g[sb] @ rel)))
        differs += any((x > 0) != (true > 0) for x in rates)
        worst = max(worst, *(abs(x - true) for x in rates))
    return {"rate_sign_differs": differs / inside.size if inside.size else 0.0,
            "rate_max_difference": worst, "samples_inside_R": int(inside.size)}


def _interleaved_timing(paper: Scenario, coop: SimulationResult, rounds: int
                        ) -> dict[str, Any]:
    """Time the cooperative law and the CBF-QP filter on the same states, interleaved.

    The states are every 10th sample of the cooperative run's first second (where the
    avoidance acts); each round evaluates both controllers on each state in turn, so a
    change of machine load reaches both alike.  Returns the median times [us] and their
    ratio.  (The MPC, a digital controller with a warm-started plan, is timed by its own
    run.)
    """
    from coavoid.scenarios.variants import controller_variant

    ctrls = {"cooperative": build(paper).controller}
    if "cbf-qp" in CONTROLLER_KINDS:
        variant = controller_variant(paper, "cbf-qp")
        assert not isinstance(variant, str)
        ctrls["cbf-qp"] = build(variant).controller
    cell = coop.cell
    idx = np.nonzero(coop.t <= 1.0)[0][::10]
    states = [cell.state(coop.q[k], coop.qd[k]) for k in idx]
    zs = {name: c.initial_internal() for name, c in ctrls.items()}
    times: dict[str, list[float]] = {name: [] for name in ctrls}
    for _ in range(rounds):
        for st in states:
            for name, c in ctrls.items():
                t0 = time.perf_counter()
                c(st, zs[name])
                times[name].append(time.perf_counter() - t0)
    med = {name: float(np.median(v)) * 1e6 for name, v in times.items()}
    out: dict[str, Any] = {f"{name}_median_us": v for name, v in med.items()}
    out["evaluations"] = len(states) * rounds
    if "cbf-qp" in med:
        out["cbf-qp_ratio"] = med["cbf-qp"] / med["cooperative"]
    return out


def _time_scale_text(scale: list[dict[str, Any]]) -> str:
    """Return the paragraph on the time scale, from the rows of ``time_scale``."""
    by = {(m["reading"], m["controller"]): m for m in scale}
    e_c, s_n, s_c = (by.get(k, {}) for k in (("eq11", "cooperative"), ("section5", "none"),
                                              ("section5", "cooperative")))
    contact = s_n.get("first_contact")
    return (
        "The paper's figures converge in about 800 time steps of its 0.01 s, about 8 s. "
        f"Neither reading has that time scale: under eq. 11 the cooperative law converges at "
        f"t = {_fmt(e_c.get('convergence_time'))} s; under section 5 it is still "
        f"{_fmt(s_c.get('error_at_8s'))} rad from its goals at 8 s ("
        + (f"converged at {_fmt(s_c.get('convergence_time'))} s" if s_c.get("converged")
           else f"{_fmt(s_c.get('final_error'))} rad, not converged, at the end")
        + f" of a {_fmt(s_c.get('duration'))} s run), and "
        "its arms without avoidance, which stay apart within 8 s, "
        + (f"collide at t = {_fmt(contact)} s" if contact is not None else "never collide")
        + f" in a {_fmt(s_n.get('duration'))} s run. So the 8 s window alone cannot choose "
        "the reading: the eq. 11 reading is chosen because it gives what the figures show "
        "(a collision of the unprotected arms as they cross, about 0.1 s into the motion, "
        "and convergence with avoidance), at a time scale "
        + (f"{8.0 / e_c['convergence_time']:.0f} times shorter than the figures' axis."
           if e_c.get("convergence_time") else "other than the figures' axis."))


def _literal_summary(rows: list[dict[str, Any]]) -> str:
    """Return one sentence on what the correction changes, from the paired runs."""
    pairs: dict[float, dict[str, dict[str, Any]]] = {}
    for m in rows:
        pairs.setdefault(m["dt"], {})[m["form"]] = m
    dt = min(pairs)
    t, p = pairs[dt].get("true"), pairs[dt].get("paper")
    if not t or not p:
        return ""
    return (f"At the finest step ({_fmt(dt)} s) the paper's rate has the other sign than "
            f"the true one in {_fmt(100 * p['rate_sign_differs'])} % of the samples inside R "
            f"(by up to {_fmt(p['rate_max_difference'])} m/s); the min distance moves from "
            f"{_fmt(t['min_distance'])} m to {_fmt(p['min_distance'])} m, the energy from "
            f"{_fmt(t['control_energy'])} to {_fmt(p['control_energy'])}, and the "
            f"largest sampled Vdot is {_fmt(p['vdot_max'])} W against "
            f"{_fmt(t['vdot_max'])} W. With one W per arm the pair term of Vdot, "
            f"k_a V_a' ((delta - W_i) g_i qd_i + (delta - W_j) g_j qd_j), has no sign of its "
            f"own: the proof's argument needs the true rate, whatever this example shows.")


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
            optim: dict[str, dict[str, Any]] | None = None,
            extra: dict[str, Any] | None = None) -> list[dict[str, str]]:
    """Return the verdicts computed from the measurements (holds / partly / does not hold).

    ``extra`` carries claim 3's sweep (``sweep``), claim 4's window (``window`` [s]) and
    half-step run (``half_ms``), and claim 5's interleaved timing (``timing``).
    """
    ex = extra or {}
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
    failed = [s for s in coop_runs if s["status"] not in SOUND]  # uncertified named too
    safe_all = not unsafe and adap["status"] in SOUND and not adap["collided"]
    add(1, "Safety: the distance stays above r (Theorem 1)",
        "holds" if safe_all else "does not hold",
        f"cooperative min distance {_fmt(c['min_distance'])} m at 1 ms RK4, "
        f"{_fmt(adap['min_distance'])} m with the event-locating integrator (r = {r} m); "
        f"{len(finished)} of {len(coop_runs)} step sizes finished; "
        + (", ".join(f"dt {_fmt(s['dt'])} s: {s['status']}" for s in failed) or "none failed")
        + " (a diverged integration is a numerical failure, not a collision); "
        f"without avoidance: {main['none']['status']} at t = {_fmt(main['none']['t_end'])} s")
    # 2 convergence + Remark 1 (converged: the scenario's goal_tol)
    rec = {(x["case"], x["controller"]): x for x in rem}
    rc = rec[("receding to the goals", "cooperative")]
    ac = rec[("approaching the goals", "cooperative")]
    rd = rec[("receding to the goals", "distance-only")]
    conv = c["converged"] and (c["final_error"] or 1.0) <= c["goal_tol"]
    conv_rec = rc["converged"] and (rc["final_error"] or 1.0) <= rc["goal_tol"]
    verdict = "holds" if conv and conv_rec else (
        "partly" if conv or conv_rec else "does not hold")
    add(2, "Convergence to the goals (Theorem 1) and Remark 1 (goals inside R)", verdict,
        f"paper example: converged {_fmt(conv)} at t = {_fmt(c['convergence_time'])} s "
        f"(final error {_fmt(c['final_error'])} rad; converged means the error stays "
        f"within {_fmt(c['goal_tol'])} rad). Remark 1, the arms receding as they reach "
        f"their goals (the case it covers): cooperative final error "
        f"{_fmt(rc['final_error'])} rad, W = {_fmt(rc['W_final'])} at the end (converged "
        f"{_fmt(conv_rec)}); distance-only {_fmt(rd['final_error'])} rad (converged "
        f"{_fmt(rd['converged'])}: with stiffness k_p^2 = 1e4 the barrier's offset at the "
        f"goal is below the tolerance, so the Remark's contrast with distance-only "
        f"avoidance shows only below it). Outside the Remark's condition, the arms at rest "
        f"while approaching (not counted against the claim): W = {_fmt(ac['W_final'])} "
        f"at rest and the cooperative final error is {_fmt(ac['final_error'])} "
        f"rad, the same offset as distance-only "
        f"({_fmt(rec[('approaching the goals', 'distance-only')]['final_error'])} rad)")
    # 3 less conservative (judged on the event-locating runs, the accurate ones)
    ks = ("cooperative", "distance-only", "apf")
    d_c, d_d, d_a = (adaptive[k]["min_distance"] for k in ks)
    r_c, r_d, r_a = (main[k]["min_distance"] for k in ks)
    closer = d_c < d_d and d_c < d_a
    sweep = ex.get("sweep", [])

    def safe(m: dict[str, Any]) -> bool:
        return m["status"] in SOUND and not m["collided"]

    both = [x for x in sweep if safe(x["cooperative"]) and safe(x["distance-only"])]
    closer_at = [x for x in both if x["cooperative"]["min_distance"]
                 < x["distance-only"]["min_distance"]]
    safe_c = [x for x in sweep if safe(x["cooperative"])]
    safe_d = [x for x in sweep if safe(x["distance-only"])]
    best_c = min(safe_c, key=lambda x: x["cooperative"]["min_distance"], default=None)
    best_d = min(safe_d, key=lambda x: x["distance-only"]["min_distance"], default=None)

    def at(x: dict[str, Any] | None, kind: str) -> str:
        if x is None:
            return "none safe"
        return (f"{_fmt(x[kind]['min_distance'])} m at k_a = {_fmt(x['k_a'])}, "
                f"delta = {_fmt(x['delta'])}")

    sweep_text = (
        f"Sweep over k_a in {{{', '.join(_fmt(v) for v in SWEEP_KA)}}} and delta in "
        f"{{{', '.join(_fmt(v) for v in SWEEP_DELTA)}}} m/s (RK4 {_fmt(SWEEP_DT)} s): "
        f"both laws safe at {len(both)} of {len(sweep)} settings; the cooperative law "
        f"passes closer than distance-only at the same setting in {len(closer_at)} of them"
        + (" (" + "; ".join(f"k_a = {_fmt(x['k_a'])}, delta = {_fmt(x['delta'])}: "
                            f"{_fmt(x['cooperative']['min_distance'])} against "
                            f"{_fmt(x['distance-only']['min_distance'])} m"
                            for x in closer_at) + ")" if closer_at else "")
        + f"; closest safe pass over the sweep: cooperative {at(best_c, 'cooperative')}, "
        f"distance-only {at(best_d, 'distance-only')}") if sweep else "no sweep run"
    verdict3 = "holds" if closer and (not sweep or len(closer_at) == len(both)) else (
        "partly" if closer or closer_at else "does not hold")
    add(3, "Less conservative than distance-only avoidance: passes closer to r", verdict3,
        f"at the paper's gains, min distance (event-locating integrator) cooperative "
        f"{_fmt(d_c)} m, distance-only (W = delta) {_fmt(d_d)} m, APF {_fmt(d_a)} m (RK4 1 ms: "
        f"{_fmt(r_c)} / {_fmt(r_d)} / {_fmt(r_a)} m; r = {r} m). The evidence the paper "
        f"would use: the cooperative avoidance acts "
        f"{_fmt(100 * adaptive['cooperative']['avoidance_active_fraction'])} % of the time "
        f"against {_fmt(100 * adaptive['distance-only']['avoidance_active_fraction'])} % "
        f"(distance-only) and {_fmt(100 * adaptive['apf']['avoidance_active_fraction'])} % "
        f"(APF): it acts less often, but while approaching W = delta - phidot is far larger "
        f"than delta, so when it acts it pushes harder. {sweep_text}")
    # 4 smoother, lower energy, less interference (after the start-up window)
    t_w = ex.get("window", 0.0)

    def cmp(x: float | None, y: float | None) -> str:
        if x is None or y is None:
            return "n/a"
        return "lower" if x < (1 - CLAIM_TOL) * y else (
            "higher" if x > (1 + CLAIM_TOL) * y else "same")

    measures = (("energy_after", "energy after the window"),
                ("avoidance_energy", "avoidance energy"),
                ("torque_rate_after", "torque-rate integral after the window"),
                ("convergence_time", "convergence time"),
                ("path_deviation_max", "largest deviation from the no-avoidance path"))
    ranks = {key: [cmp(adaptive["cooperative"].get(key), adaptive[b].get(key))
                   for b in ("distance-only", "apf")] for key, _ in measures}
    better = {key: all(v == "lower" for v in r_) for key, r_ in ranks.items()}
    worse = {key: any(v == "higher" for v in r_) for key, r_ in ranks.items()}
    parts = {"energy": better["energy_after"],  # the claim's measure; u_a's is context
             "smoother": better["torque_rate_after"],
             "interference": (better["convergence_time"] or better["path_deviation_max"])
             and not (worse["convergence_time"] or worse["path_deviation_max"])}
    verdict4 = "holds" if all(parts.values()) else (
        "partly" if any(parts.values()) else "does not hold")

    def trio(key: str, rows: dict[str, dict[str, Any]]) -> str:
        return " / ".join(_fmt(rows[k].get(key)) for k in ks)

    rk_half = [x for x in study if x["controller"] in ("cooperative", "distance-only")
               and x["integrator"] == "rk4" and x["status"] in SOUND]
    by_dt: dict[float, dict[str, Any]] = {}
    for x in rk_half:
        by_dt.setdefault(x["dt"], {})[x["controller"]] = x
    paired = {dt: v for dt, v in sorted(by_dt.items(), reverse=True) if len(v) == 2}
    rk_text = "; ".join(
        f"dt {_fmt(dt)} s: {_fmt(v['cooperative']['energy_after'])} / "
        f"{_fmt(v['distance-only']['energy_after'])} (torque rate "
        f"{_fmt(v['cooperative']['torque_rate_after'])} / "
        f"{_fmt(v['distance-only']['torque_rate_after'])})" for dt, v in paired.items())
    lower_at = [dt for dt, v in paired.items() if cmp(
        v["cooperative"]["energy_after"], v["distance-only"]["energy_after"]) == "lower"]
    not_at = [dt for dt in paired if dt not in lower_at]
    rk_verdict = (f"the cooperative energy after the window is lower at dt "
                  f"{', '.join(_fmt(d) for d in lower_at) or 'none'} s and not at "
                  f"{', '.join(_fmt(d) for d in not_at) or 'none'} s (where the switch of W "
                  f"chatters)")
    half = ex.get("half_ms", {})
    add(4, "Smoother and lower energy (integral of the squared torque), less interference "
        "with the task", verdict4,
        f"until t = {_fmt(t_w)} s, when avoidance first acts, every controller applies the "
        f"same torques: that start-up transient holds "
        f"{_fmt(100 * adaptive['cooperative']['energy_share_before'])} % of the cooperative "
        f"run's energy (whole-run energies {trio('control_energy', adaptive)}: the 2 % "
        f"differences of the whole run flip with the integrator, RK4 1 ms "
        f"{trio('control_energy', main)}). Compared over t >= {_fmt(t_w)} s on the "
        f"event-located runs, cooperative / distance-only / APF, with a tolerance of "
        f"{_fmt(100 * CLAIM_TOL)} % (lower, same or higher against distance-only, APF): "
        + "; ".join(f"{label} {trio(key, adaptive)} ({', '.join(ranks[key])})"
                    for key, label in measures)
        + f" (energies in N^2 m^2 s, torque rate in N^2 m^2 / s, times in s, deviations "
        f"in m). So: lower energy {_fmt(parts['energy'])}, smoother {_fmt(parts['smoother'])}"
        f", less interference {_fmt(parts['interference'])}. The event-located cooperative "
        f"run logged at 0.5 ms gives {_fmt(half.get('energy_after'))} and "
        f"{_fmt(half.get('torque_rate_after'))}. Under RK4, cooperative / distance-only: "
        f"{rk_text}: {rk_verdict}; the cooperative torque rate under RK4 is dominated by "
        f"that chatter, so smoothness is judged on the event-located runs")
    # 5 closed form (interleaved timing with a margin; the MPC from its own run)
    optim = optim or {}
    timing = ex.get("timing", {})
    margin = 1.0 + TIMING_MARGIN

    def rank(ratio: float | None) -> str:
        if ratio is None:
            return "not measured"
        return "cheaper" if ratio > margin else (
            "dearer" if ratio < 1.0 / margin else "not distinguishable")

    ratios: dict[str, float | None] = {}
    if "cbf-qp_ratio" in timing:
        ratios["cbf-qp"] = timing["cbf-qp_ratio"]
    for kind, m in optim.items():
        if kind not in ratios:
            ratios[kind] = (m["step_time_us"] / c["step_time_us"]
                            if m.get("step_time_us") and c.get("step_time_us") else None)
    missing = [k for k in OPTIMISATION_BASELINES if k not in ratios]
    outcome = {k: rank(v) for k, v in ratios.items()}
    if not ratios:
        verdict5 = "not yet measured"
    elif missing:
        verdict5 = "partly measured"
    elif all(v == "cheaper" for v in outcome.values()):
        verdict5 = "holds"
    elif any(v == "cheaper" for v in outcome.values()):
        verdict5 = "partly"
    else:
        verdict5 = "does not hold"
    parts5 = []
    for kind, ratio in ratios.items():
        m = optim.get(kind, {})
        how = (f"interleaved with the cooperative law on {timing.get('evaluations')} "
               f"evaluations of the same states: median {_fmt(timing.get('cbf-qp_median_us'))}"
               f" us against {_fmt(timing.get('cooperative_median_us'))} us"
               if kind == "cbf-qp" and "cbf-qp_ratio" in timing else
               f"its run's median {_fmt(m.get('step_time_us'))} us against the cooperative "
               f"run's {_fmt(c['step_time_us'])} us")
        parts5.append(f"{kind}: {_fmt(ratio)} times the cooperative law's time per "
                      f"evaluation ({how}), so the closed form is {outcome[kind]}; its run "
                      f"{m.get('status', 'n/a')}, min distance "
                      f"{_fmt(m.get('min_distance'))} m, converged at "
                      f"{_fmt(m.get('convergence_time'))} s")
    add(5, "Closed form: cheaper per step than optimisation-based safety (CBF-QP, MPC)",
        verdict5,
        f"cheaper means the other takes more than {_fmt(margin)} times as long (a margin "
        f"machine load does not move when both are timed together); "
        + "; ".join(parts5)
        + ". Cheaper per step is not the whole story: the MPC acts every 10 ms, and the "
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

    if paper_a["status"] in SOUND:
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
        "for identical Jacobians; its effect on this example is measured below, under "
        "\"The paper's own distance rate\"); the deadlock perturbation is generalised to "
        "any m.",
        "",
        "## Claims of the paper, measured",
        "",
        _table([{**c, "verdict": f"**{c['verdict']}**"} for c in claims],
               [("n", "#"), ("claim", "claim"), ("verdict", "verdict"), ("evidence", "evidence")]),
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
        "### The time scale",
        "",
        _time_scale_text(summary["time_scale"]),
        "",
        _table(summary["time_scale"], [
            ("reading", "reading"), ("controller", "controller"), ("duration", "run [s]"),
            ("status", "status"),
            ("min_distance", "min phi [m]"), ("first_contact", "first phi <= r at [s]"),
            ("error_at_8s", "error at 8 s [rad]"), ("final_error", "error at the end [rad]"),
            ("convergence_time", "converged at [s]")]),
        "",
        "## The paper's own distance rate (correction 1 undone)",
        "",
        "The paper's weight reads the rate dphi/dq_i (qd_i - qd_j) for arm i (and "
        "dphi/dq_j (qd_j - qd_i) for arm j), which is the distance rate only when both arms "
        "have the same Jacobian. `phidot_form = \"paper\"` (an option of the cooperative "
        "controller, fixed-step RK4 only) gives each arm of the pair the paper's own W; "
        "`true` is the corrected law. Rows with the same dt are the same run but for W.",
        "",
        _table(summary["phidot_forms"], [
            ("form", "rate in W"), ("dt", "dt [s]"), ("status", "status"),
            ("min_distance", "min phi [m]"), ("final_error", "final error [rad]"),
            ("convergence_time", "converged at [s]"), ("control_energy", "energy"),
            ("avoidance_active_fraction", "avoidance active"),
            ("lyapunov_max_increase", "max rise of V"), ("vdot_max", "max Vdot [W]"),
            ("rate_sign_differs", "share inside R with the other sign"),
            ("rate_max_difference", "largest rate error [m/s]")]),
        "",
        _literal_summary(summary["phidot_forms"]),
        "",
        "## Claim 3: a sweep of k_a and delta",
        "",
        "Each setting runs both laws (RK4, "
        f"{_fmt(SWEEP_DT)} s, {_fmt(SWEEP_DURATION)} s); min phi over the run, r = 0.1 m.",
        "",
        _table([{"k_a": x["k_a"], "delta": x["delta"],
                 **{f"{k}_{key}": x[k][key] for k in ("cooperative", "distance-only")
                    for key in ("status", "min_distance", "avoidance_active_fraction")}}
                for x in summary["claim3_sweep"]], [
            ("k_a", "k_a"), ("delta", "delta [m/s]"),
            ("cooperative_status", "cooperative"), ("cooperative_min_distance", "min phi [m]"),
            ("cooperative_avoidance_active_fraction", "avoidance active"),
            ("distance-only_status", "distance-only"),
            ("distance-only_min_distance", "min phi [m]"),
            ("distance-only_avoidance_active_fraction", "avoidance active")]),
        "",
        "## Claim 4: energy, smoothness and interference after the start-up window",
        "",
        f"Window: t >= {_fmt(summary['claim4_window_s'])} s, the first sample at which any "
        "controller's avoidance torque is non-zero (before it the runs are identical). "
        "Path deviation: distance of each end effector from where it is at the same "
        "instant in the no-avoidance run (continued past its collision).",
        "",
        _table([{"label": m["label"], **m} for m in
                [main[k] for k in BASELINES[1:]] + [adaptive[k] for k in BASELINES[1:]]], [
            ("label", "run"), ("control_energy", "energy, whole run"),
            ("energy_share_before", "share before the window"),
            ("energy_after", "energy after"), ("avoidance_energy", "avoidance energy"),
            ("torque_rate_after", "torque-rate integral after"),
            ("convergence_time", "converged at [s]"),
            ("path_deviation_max", "largest path deviation [m]"),
            ("path_deviation_integral", "integrated path deviation [m s]")]),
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
