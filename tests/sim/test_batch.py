"""The compiled simulation core (coavoid.sim.batch) against the reference simulator.

Tolerances (docs/batch.md): with ``kernels="fast"`` statuses, messages, event times and
counts are identical and every metric agrees to 1e-9 relative, with a floor of 1e-12 for
values at rounding level (measured on these cases: 2.2e-11 at worst, the smoothness;
1.8e-13 for the minimum distance, 3.5e-13 for the energies), the largest rise of V to
1e-9 relative or 1e-12 V(0) (measured: 4.8e-12 V(0) on a diverging run, 1.6e-15 of
itself).  With ``kernels="reference"`` the trajectory is the
reference's bit for bit: only the sums differ, by rounding (1e-13 relative).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from coavoid import InputError
from coavoid.control.cooperative.controller import CooperativeController
from coavoid.control.cooperative.law import BRANCH_NATURAL, LawState, control_law, z_base
from coavoid.model.cell_kernels import planar_cell_state
from coavoid.scenarios import load_scenario, loads_scenario
from coavoid.scenarios.build import build
from coavoid.scenarios.random import random_planar_swap
from coavoid.sim import batch
from coavoid.sim.batch import run_batch, run_compiled
from coavoid.sim.engine import simulate_compiled
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.simulate import block_solve, simulate

THREE_ARMS = """
name = "three-planar"
duration = 3.0
dt = 0.001
[controller]
kind = "cooperative"
deadlock = "given"
mu_eps = 200.0
[safety]
r = 0.1
R = 0.6
geometry = "end-effector"
[[arms]]
name = "a"
model = "planar"
links = [1.0, 1.0]
masses = [1.0, 1.0]
com = [0.5, 0.5]
inertias = [1.0, 1.0]
base = [-0.3, 0.0]
q0 = [0.94918, 2.00424]
q_goal = [0.05002, 1.51952]
[[arms]]
name = "b"
model = "planar"
links = [1.0, 1.0]
masses = [1.0, 1.0]
com = [0.5, 0.5]
inertias = [1.0, 1.0]
base = [0.3, 0.0]
q0 = [2.16765, -1.89125]
q_goal = [3.19161, -1.61957]
[[arms]]
name = "c"
model = "planar"
LINKS_C
base = [0.0, 2.3, -1.5707963267948966]
Q_C
"""
TWO_LINK_C = """links = [1.0, 1.0]
masses = [1.0, 1.0]
com = [0.5, 0.5]
inertias = [1.0, 1.0]"""
THREE_LINK_C = """links = [0.8, 0.7, 0.6]
masses = [1.0, 1.0, 1.0]
com = [0.4, 0.35, 0.3]
inertias = [1.0, 1.0, 1.0]"""


def _three_arms(kind: str, three_link: bool = False) -> object:
    text = THREE_ARMS.replace("LINKS_C", THREE_LINK_C if three_link else TWO_LINK_C).replace(
        "Q_C", "q0 = [-0.9, 1.2, 0.8]\nq_goal = [0.2, -0.3, -0.4]" if three_link
        else "q0 = [-1.18187, 2.53003]\nq_goal = [-0.02, 0.1]")
    return loads_scenario(text.replace('kind = "cooperative"', f'kind = "{kind}"'))


def _kind(scenario, kind: str, **kw):  # noqa: ANN001, ANN202
    return dataclasses.replace(scenario, controller=dataclasses.replace(
        scenario.controller, kind=kind, **kw))


def _cases() -> dict[str, object]:
    paper = load_scenario("paper-dual-2dof")
    mirror = load_scenario("mirror-deadlock")
    remark = load_scenario("remark1-goals-inside")
    short = dict(duration=2.0)
    cases: dict[str, object] = {
        "paper-cooperative": paper,
        "paper-none": _kind(paper, "none"),
        "paper-distance-only": dataclasses.replace(_kind(paper, "distance-only"), **short),
        "paper-apf": dataclasses.replace(_kind(paper, "apf"), **short),
        "mirror-stall": dataclasses.replace(mirror, duration=4.0),
        # no perturbation and W = delta: the arms rest at the saddle from 0.123 s (stalled)
        "mirror-stuck": dataclasses.replace(_kind(mirror, "distance-only", mu_eps=0.0),
                                            duration=4.0),
        "mirror-paper-detector": dataclasses.replace(
            _kind(mirror, "cooperative", deadlock_detector="paper", k_eps=40.0), duration=1.0),
        "remark1": dataclasses.replace(remark, duration=3.0),
        # the other options of the law: saturation, section-5 reading, robust term
        "paper-options": dataclasses.replace(_kind(
            paper, "cooperative", mu_o=2.0, rho=5.0, rho_eps=0.05), **short),
        "paper-section5": dataclasses.replace(_kind(paper, "cooperative", kp_reading="section5",
                                                    kp=2000.0), **short),
        "three-arms-none": _three_arms("none"),
        "three-arms-cooperative": _three_arms("cooperative"),
        "three-arms-3link": dataclasses.replace(_three_arms("cooperative", three_link=True),
                                                duration=1.0),
        "paper-dt-too-large": dataclasses.replace(paper, dt=0.004, duration=0.5),
        "paper-moving-start": dataclasses.replace(paper, duration=2.0, arms=(
            dataclasses.replace(paper.arms[0], qd0=(0.5, -0.3)),
            dataclasses.replace(paper.arms[1], qd0=(-0.2, 0.4)))),
    }
    for seed in (0, 1, 5):
        cases[f"random-{seed}-cooperative"] = dataclasses.replace(random_planar_swap(seed),
                                                                  duration=3.0)
        cases[f"random-{seed}-none"] = _kind(random_planar_swap(seed), "none")
    return cases


CASES = _cases()
EXACT = ("status", "message", "collided", "converged", "convergence_time", "t_min_distance",
         "t_end", "avoidance_active_fraction", "perturbation_active_fraction",
         "n_rhs_evaluations", "goal_switches", "switch_events", "integrator", "dt",
         "duration", "controller", "joint_limit_time", "joint_limit_joint", "goal_tol",
         "stall_pair")
CLOSE = ("min_distance", "final_error", "control_energy", "avoidance_energy", "max_torque",
         "smoothness", "lyapunov_initial", "lyapunov_final", "vdot_max",
         "perturbation_max_power", "max_torque_ratio", "max_velocity_ratio", "stall_error",
         "stall_phi")


@pytest.fixture(scope="module")
def reference() -> dict[str, tuple[object, dict]]:
    """Setup and reference metrics of every case, computed once.

    The reference's run by the compiled engine with the reference's own kernels (bit for
    bit the reference simulator's, and fast; its default fused kernels are not).
    """
    out = {}
    for name, sc in CASES.items():
        setup = build(sc)
        s = setup.scenario
        run = simulate_compiled(setup.cell, setup.controller, setup.q0, setup.qd0,
                                duration=s.duration, dt=s.dt, rtol=s.rtol,
                                kernels="reference")
        out[name] = (setup, compute_metrics(run))
    return out


def _close(a: float | None, b: float | None, rel: float, abs_: float = 0.0) -> bool:
    if a is None or b is None:
        return a is b
    return abs(a - b) <= max(rel * abs(a), abs_)


@pytest.mark.parametrize("name", list(CASES))
def test_fast_core_agrees_with_the_reference_simulator(reference, name: str) -> None:  # noqa: ANN001
    setup, ref = reference[name]
    got = run_compiled(setup)
    for key in EXACT:
        assert got[key] == ref[key], key
    for key in CLOSE:
        assert _close(ref[key], got[key], 1e-9, 1e-12), (key, ref[key], got[key])
    # the last progress record: the same sample, or the next one when rounding moves e
    # across 0.95 x the record
    assert _close(ref["stall_time"], got["stall_time"], 0.0, setup.scenario.dt + 1e-12)
    v0 = abs(ref["lyapunov_initial"] or 1.0)
    assert _close(ref["lyapunov_max_increase"], got["lyapunov_max_increase"], 1e-9, 1e-12 * v0)
    for key in ("path_length", "min_distance_per_pair"):
        assert got[key].keys() == ref[key].keys()
        for k in ref[key]:
            assert _close(ref[key][k], got[key][k], 1e-9, 1e-12), (key, k)
    assert set(ref) <= set(got)
    assert got["step_time_us"] is None and got["simulator"] == "compiled"


@pytest.mark.parametrize("name", ["paper-none", "mirror-stall", "mirror-stuck",
                                  "three-arms-cooperative",
                                  "random-1-cooperative", "paper-dt-too-large"])
def test_reference_kernels_reproduce_the_reference_bit_for_bit(reference, name: str
                                                               ) -> None:  # noqa: ANN001
    setup, ref = reference[name]
    got = run_compiled(setup, kernels="reference")
    for key in EXACT + ("min_distance", "final_error", "max_torque", "lyapunov_initial",
                        "lyapunov_final", "lyapunov_max_increase", "vdot_max", "stall_time",
                        "stall_error", "stall_phi"):
        assert got[key] == ref[key], key
    assert got["min_distance_per_pair"] == ref["min_distance_per_pair"]
    for key in ("control_energy", "avoidance_energy", "smoothness"):  # sums: rounding only
        assert _close(ref[key], got[key], 1e-13), key


def test_the_cases_cover_every_status_and_the_perturbation(reference) -> None:  # noqa: ANN001
    statuses = {name: m["status"] for name, (_, m) in reference.items()}
    assert statuses["paper-none"] == statuses["three-arms-none"] == "collision"
    assert statuses["paper-cooperative"] == statuses["three-arms-cooperative"] == "ok"
    assert statuses["paper-dt-too-large"] == "diverged"
    assert all(statuses[f"random-{s}-none"] == "collision" for s in (0, 1, 5))
    # RK4 at 1 ms lets V rise by 3.2 J (seed 0) and 2.2 J (seed 5) above V(0) ~ 1e4 J
    # at switches of W: beyond rtol V(0), so uncertified (issue 13, item 2)
    assert [statuses[f"random-{s}-cooperative"] for s in (0, 1, 5)] == \
        ["uncertified", "ok", "uncertified"]
    assert statuses["mirror-stall"] == "uncertified"
    assert statuses["mirror-stuck"] == "stalled"
    assert reference["mirror-stuck"][1]["stall_pair"] == "left-right"
    assert reference["mirror-stall"][1]["perturbation_active_fraction"] > 0
    assert reference["paper-cooperative"][1]["converged"]


def _reference_rhs(cell, ctrl, x):  # noqa: ANN001, ANN202
    """The reference kernels at ``x``: (xdot, control_law outputs, State tuple)."""
    n = cell.n_dof
    q, qd, z = x[:n].copy(), x[n:2 * n].copy(), x[2 * n:].copy()
    st = planar_cell_state(q, qd, *cell.kernel_args())
    out = control_law(ctrl.compiled_law(), LawState(q, qd, st[0], st[3], st[4], st[5], st[6]),
                      z, np.zeros(n), np.full(cell.n_pairs, BRANCH_NATURAL),
                      np.zeros(cell.n_pairs))
    qdd = block_solve(st[0], out[0] + st[2] - st[1] - st[2], cell.offsets)
    return np.concatenate((qd, qdd, out[10])), out, st


@pytest.mark.parametrize("name", ["paper-cooperative", "paper-apf", "paper-distance-only",
                                  "paper-none", "paper-options", "paper-section5",
                                  "mirror-stall", "mirror-paper-detector", "three-arms-3link"])
def test_one_closed_loop_evaluation_matches_the_reference_kernels(reference, name: str
                                                                  ) -> None:  # noqa: ANN001
    """Random states near contact, with the stall timer and filter states set so that the
    perturbation is on in some of them (for the paper's detector, which never fires in the
    runs, with a threshold k_eps so large that it fires wherever qd = 0 and u_a != 0)."""
    setup = reference[name][0]
    cell, ctrl = setup.cell, setup.controller
    if ctrl.detector == "paper":
        ctrl = CooperativeController(cell=cell, kind=ctrl.kind, q_goal=ctrl.q_goal,
                                     detector="paper",
                          gains=tuple(dataclasses.replace(g, k_eps=1e9) for g in ctrl.gains))
    n = cell.n_dof
    rng = np.random.default_rng(7)
    jp, ap = batch._pack(cell)
    perturbed = 0
    tried = 0
    while tried < 40:
        q = setup.q0 + rng.uniform(-0.4, 0.4, n)
        if np.any(cell.distances(q) <= 1.05 * cell.r):
            continue  # the law is defined outside the collision sets only
        tried += 1
        qd = rng.normal(0.0, 0.5, n) * rng.choice([0.0, 1.0])
        z = ctrl.initial_internal(qd * rng.uniform(0.0, 0.05))
        for a, sl in enumerate(cell.slices):  # dwell timers between 0 and 2 T_dwell
            zb = z_base(sl.start, a)
            z[zb + sl.stop - sl.start] = rng.uniform(0.0, 2.0) * ctrl.gains[a].stall_dwell
        x = np.concatenate((q, qd, z))
        xd_ref, out, st = _reference_rhs(cell, ctrl, x)
        xd, V, Vdot, lw, ls = batch._closed_loop_once(x, ctrl.compiled_law(), jp, ap)
        scale = np.abs(xd_ref).max()
        np.testing.assert_allclose(xd, xd_ref, rtol=1e-12, atol=1e-12 * scale)
        np.testing.assert_allclose(lw.u, out[0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(lw.u_a, out[2], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(lw.u_eps, out[4], rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(ls.phi, st[3], rtol=1e-14)
        np.testing.assert_allclose(lw.W, out[5], rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(lw.eps_amp, out[11])
        assert math.isclose(V, out[8], rel_tol=1e-12)
        assert math.isclose(Vdot, out[9], rel_tol=1e-10, abs_tol=1e-9 * abs(V))
        perturbed += bool(np.any(out[11] > 0) and np.any(out[4] != 0))
    if ctrl.gains[0].mu_eps > 0:
        assert perturbed >= 5


def test_refusals(reference) -> None:  # noqa: ANN001
    paper_setup = reference["paper-cooperative"][0]
    mirror = load_scenario("mirror-deadlock")
    with pytest.raises(InputError, match="detour"):
        run_compiled(build(_kind(mirror, "cooperative", detour_step=0.3)))
    with pytest.raises(InputError, match="planar end-effector cell"):
        run_compiled(build(dataclasses.replace(load_scenario("four-planar-3link"),
                                               controller=dataclasses.replace(
                                                   load_scenario("four-planar-3link").controller,
                                                   detour_step=0.0))))
    with pytest.raises(InputError, match="RK4"):
        run_compiled(paper_setup, integrator="adaptive")
    with pytest.raises(InputError, match="RK4"):
        run_compiled(build(dataclasses.replace(load_scenario("paper-dual-2dof"),
                                               integrator="adaptive")))
    with pytest.raises(InputError, match="control_period"):
        run_compiled(paper_setup, control_period=0.002)
    with pytest.raises(InputError, match="closed-form law"):
        run_compiled(build(_kind(load_scenario("paper-dual-2dof"), "cbf-qp")))

    class Tweaked(CooperativeController):
        def __call__(self, *args, **kwargs):  # noqa: ANN002, ANN003, ANN204
            return super().__call__(*args, **kwargs)

    c = paper_setup.controller
    tweaked = Tweaked(cell=c.cell, kind=c.kind, q_goal=c.q_goal, gains=c.gains)
    with pytest.raises(InputError, match="closed-form law"):
        run_compiled((c.cell, tweaked, paper_setup.q0, None), 1.0, 1e-3)
    other = build(load_scenario("paper-dual-2dof"))
    with pytest.raises(InputError, match="another cell"):
        run_compiled((paper_setup.cell, other.controller, paper_setup.q0, None), 1.0, 1e-3)
    with pytest.raises(InputError, match="duration and dt"):
        run_compiled((c.cell, c, paper_setup.q0, None))
    with pytest.raises(InputError, match="q0 and qd0"):
        run_compiled((c.cell, c, paper_setup.q0[:3], None), 1.0, 1e-3)
    with pytest.raises(InputError, match="finite"):
        run_compiled(paper_setup, dt=0.0)
    with pytest.raises(InputError, match="kernels"):
        run_compiled(paper_setup, kernels="gpu")
    with pytest.raises(InputError, match="Setup or a tuple"):
        run_compiled("paper-dual-2dof")


def test_collision_and_ok_statuses(reference) -> None:  # noqa: ANN001
    none = run_compiled(reference["paper-none"][0])
    assert none["status"] == "collision" and none["collided"] and not none["converged"]
    # the crossing lies between the 1 ms samples: located there, before the sample
    assert none["message"].startswith("pair arm0-arm1 crossed phi = r = 0.1 m between samples")
    assert none["t_end"] < 0.2 and none["convergence_time"] is None
    coop = run_compiled(reference["paper-cooperative"][0])
    assert coop["status"] == "ok" and not coop["collided"] and coop["converged"]
    assert coop["min_distance"] > 0.1 and coop["t_end"] == 8.0
    assert coop["lyapunov_max_increase"] <= 1e-9 * coop["lyapunov_initial"]
    assert coop["n_rhs_evaluations"] == 4 * 8000 + 1 and coop["time_per_step_us"] > 0


def test_tuple_and_setup_forms_agree_and_runs_are_deterministic(reference) -> None:  # noqa: ANN001
    setup = reference["random-5-cooperative"][0]
    a = run_compiled(setup)
    b = run_compiled((setup.cell, setup.controller, setup.q0, setup.qd0), 3.0, 1e-3)
    volatile = ("wall_time_s", "time_per_step_us")
    assert {k: v for k, v in a.items() if k not in volatile} == \
        {k: v for k, v in b.items() if k not in volatile}


def test_run_batch_threads_give_the_sequential_results(reference) -> None:  # noqa: ANN001
    setups = [reference[name][0] for name in ("random-0-cooperative", "random-1-none",
                                              "three-arms-cooperative", "paper-none")]
    seq = run_batch(setups, duration=0.5)
    par = run_batch(setups, duration=0.5, workers=2)
    volatile = ("wall_time_s", "time_per_step_us")
    for a, b in zip(seq, par, strict=True):
        assert {k: v for k, v in a.items() if k not in volatile} == \
            {k: v for k, v in b.items() if k not in volatile}
    assert [m["status"] for m in seq] == ["uncertified", "collision", "ok", "collision"]
    bad = build(_kind(load_scenario("mirror-deadlock"), "cooperative", detour_step=0.3))
    with pytest.raises(InputError, match="detour"):  # validated before any run starts
        run_batch([*setups, bad], duration=0.5)


def test_options_only_the_python_api_sets(reference) -> None:  # noqa: ANN001
    """Per-joint damping and the receding-side boundary layer of W (``w_eps``)."""
    setup = reference["paper-cooperative"][0]
    c = setup.controller
    gains = tuple(dataclasses.replace(g, k_v_joints=(800.0, 1200.0)) for g in c.gains)
    ctrl = CooperativeController(cell=c.cell, kind="cooperative", q_goal=c.q_goal, gains=gains,
                                 w_eps=0.05)
    run = (c.cell, ctrl, setup.q0, setup.qd0)
    ref = compute_metrics(simulate(*run, duration=1.0, dt=1e-3))
    got = run_compiled(run, 1.0, 1e-3)
    for key in EXACT:
        assert got[key] == ref[key], key
    for key in CLOSE:
        assert _close(ref[key], got[key], 1e-9, 1e-12), key
    assert ref["min_distance"] != reference["paper-cooperative"][1]["min_distance"]
