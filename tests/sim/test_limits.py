"""The arms' limits read off a run (coavoid.sim.limits, the limit keys of the metrics).

``max_torque_ratio`` and ``max_velocity_ratio`` are checked against a hand computation
over the log (G sample by sample from ``gravity_vector``, not the vectorised
``gravity_path`` the metrics use); the status ``joint_limit`` on a Panda pushed through
its joint-4 limit, its precedence on synthetic logs, and the compiled campaign core
against the reference on planar runs with limits.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from coavoid.campaign.runner import classify
from coavoid.campaign.store import SCHEMA
from coavoid.errors import ScenarioError
from coavoid.output.format import METRIC_HEADERS
from coavoid.output.html import run_status
from coavoid.scenarios import load_scenario, loads_scenario
from coavoid.scenarios.build import build
from coavoid.sim.batch import run_compiled
from coavoid.sim.limits import (
    JOINT_LIMIT_TOL,
    first_joint_limit,
    joint_limit_status,
)
from coavoid.sim.metrics import LIMIT_KEYS, compute_metrics
from coavoid.sim.simulate import simulate
from coavoid.sim.status import FINISHED, STATUSES

EFFORT = ((50.0, 20.0), (40.0, np.inf))  # per arm; the second arm's joint 2 has none
VELOCITY = (3.0, (np.inf, 2.5))


def _paper(duration: float = 0.2, effort=EFFORT, velocity=VELOCITY):  # noqa: ANN001, ANN202
    sc = load_scenario("paper-dual-2dof")
    def form(x):  # noqa: ANN001, ANN202 - None, one number or one per joint
        return x if x is None or np.isscalar(x) else [float(y) for y in x]

    arms = tuple(dataclasses.replace(a, torque_limit=form(e), velocity_limit=form(v))
                 for a, e, v in zip(sc.arms, effort, velocity, strict=True))
    return dataclasses.replace(sc, duration=duration, arms=arms)


def _run(sc):  # noqa: ANN001, ANN202
    setup = build(sc)
    return simulate(setup.cell, setup.controller, setup.q0, setup.qd0, duration=sc.duration,
                    dt=sc.dt, engine="reference")


def _hand_ratios(res) -> tuple[float, float]:  # noqa: ANN001
    """max |u + G| / effort and max |qd| / velocity, joint by joint, sample by sample."""
    torque, speed = 0.0, 0.0
    ctrl_cell = res.controller.cell
    for k in range(res.t.shape[0]):
        for arm, plant_arm, sl in zip(ctrl_cell.arms, res.cell.arms, res.cell.slices,
                                      strict=True):
            g = arm.gravity_vector(res.q[k, sl])
            for j in range(arm.n_dof):
                if np.isfinite(plant_arm.effort_limit[j]):
                    torque = max(torque, abs(res.u[k, sl][j] + g[j])
                                 / plant_arm.effort_limit[j])
                if np.isfinite(plant_arm.velocity_limit[j]):
                    speed = max(speed, abs(res.qd[k, sl][j]) / plant_arm.velocity_limit[j])
    return torque, speed


def test_the_ratios_are_the_hand_computation_over_the_log() -> None:
    res = _run(_paper())
    assert [list(a.effort_limit) for a in res.cell.arms] == [[50.0, 20.0], [40.0, np.inf]]
    m = compute_metrics(res)
    torque, speed = _hand_ratios(res)
    assert m["max_torque_ratio"] == pytest.approx(torque, rel=1e-12)
    assert m["max_velocity_ratio"] == pytest.approx(speed, rel=1e-12)
    # the gravity torque counts: the ratio of u alone is another number
    u_only = max(np.max(np.abs(res.u[:, j]) / lim) for j, lim in
                 enumerate([50.0, 20.0, 40.0]))
    gravity = np.array([a.gravity_vector(res.q[0, sl])
                        for a, sl in zip(res.cell.arms, res.cell.slices, strict=True)])
    assert np.max(np.abs(gravity)) > 1.0  # the paper's arms hang in gravity
    assert m["max_torque_ratio"] != pytest.approx(u_only, rel=1e-6)
    assert m["joint_limit_time"] is None and m["joint_limit_joint"] is None
    assert m["status"] == "ok"


def test_the_torque_ratio_by_the_closed_form_gravity_of_the_paper_arms() -> None:
    """G of a planar 2-link arm written out: unit masses and links, c = 0.5, g = 9.81.

    U = g (m1 c1 sin q1 + m2 (l1 sin q1 + c2 sin(q1 + q2))), so
    G1 = g (1.5 cos q1 + 0.5 cos(q1 + q2)), G2 = 0.5 g cos(q1 + q2).
    """
    res = _run(_paper(duration=0.05))
    g = 9.81
    tau = res.u.copy()
    for s in (0, 2):  # the two arms' columns; both bases have yaw 0
        q1, q12 = res.q[:, s], res.q[:, s] + res.q[:, s + 1]
        tau[:, s] += g * (1.5 * np.cos(q1) + 0.5 * np.cos(q12))
        tau[:, s + 1] += 0.5 * g * np.cos(q12)
    by_hand = max(np.max(np.abs(tau[:, 0])) / 50.0, np.max(np.abs(tau[:, 1])) / 20.0,
                  np.max(np.abs(tau[:, 2])) / 40.0)  # joint 4 has no effort limit
    assert compute_metrics(res)["max_torque_ratio"] == pytest.approx(by_hand, rel=1e-12)


def test_no_finite_limit_gives_null() -> None:
    res = _run(_paper(duration=0.05, effort=(None, None), velocity=(None, None)))
    assert all(not np.isfinite(a.effort_limit).any() for a in res.cell.arms)
    m = compute_metrics(res)
    assert {k: m[k] for k in LIMIT_KEYS} == dict.fromkeys(LIMIT_KEYS)
    json.dumps(m, allow_nan=False)  # JSON null, not NaN
    got = run_compiled(build(_paper(duration=0.05, effort=(None, None),
                                    velocity=(None, None))))
    assert {k: got[k] for k in LIMIT_KEYS} == dict.fromkeys(LIMIT_KEYS)


def _with_position_limits(setup, lower, upper):  # noqa: ANN001, ANN202
    """Give the planar arms position limits (the model has none; a stand-in for one that has)."""
    for arm, lo, hi in zip(setup.cell.arms, lower, upper, strict=True):
        object.__setattr__(arm, "lower", np.asarray(lo, dtype=float))
        object.__setattr__(arm, "upper", np.asarray(hi, dtype=float))
    return setup


@pytest.mark.parametrize("kernels", ["fast", "reference"])
def test_the_campaign_core_agrees_with_the_reference_on_the_limit_keys(kernels: str) -> None:
    sc = _paper(duration=0.4)
    setup = build(sc)
    # the left arm's joint 1 runs from 2.094 down to 1.047 rad: it leaves [1.9, inf]
    _with_position_limits(setup, [[1.9, -np.inf], [-np.inf, -np.inf]],
                          [[np.inf, np.inf], [np.inf, np.inf]])
    res = simulate(setup.cell, setup.controller, setup.q0, setup.qd0, duration=sc.duration,
                   dt=sc.dt, engine="reference")
    ref = compute_metrics(res)
    got = run_compiled(setup, kernels=kernels)
    assert ref["status"] == got["status"] == "joint_limit"
    assert got["message"] == ref["message"]
    assert ref["joint_limit_joint"] == got["joint_limit_joint"] == "arm0/joint1"
    assert got["joint_limit_time"] == ref["joint_limit_time"]
    k = int(round(ref["joint_limit_time"] / sc.dt))
    assert res.q[k, 0] < 1.9 - JOINT_LIMIT_TOL <= res.q[k - 1, 0]
    for key in ("max_torque_ratio", "max_velocity_ratio"):
        assert ref[key] is not None
        assert got[key] == pytest.approx(ref[key], rel=1e-9), key
    assert ref["converged"] is got["converged"] is False
    assert (ref["joint_limit_time"], "joint_limit") in res.events


def test_the_compiled_engine_and_the_core_give_the_limit_keys_of_the_reference() -> None:
    setup = build(_paper(duration=0.2))
    ref = compute_metrics(simulate(setup.cell, setup.controller, setup.q0, setup.qd0,
                                   duration=0.2, dt=0.001, engine="reference"))
    eng = compute_metrics(simulate(setup.cell, setup.controller, setup.q0, setup.qd0,
                                   duration=0.2, dt=0.001, engine="compiled"))
    core = run_compiled(setup)
    for m in (eng, core):
        assert set(LIMIT_KEYS) <= set(m)
        for key in ("max_torque_ratio", "max_velocity_ratio"):
            assert m[key] == pytest.approx(ref[key], rel=1e-9), key
        assert m["joint_limit_time"] is None and m["joint_limit_joint"] is None


def _synthetic(status: str, events: list[tuple[float, str]]):  # noqa: ANN202
    setup = _with_position_limits(build(_paper(duration=0.01)),
                                  [[-1.0, -1.0], [-np.inf, -np.inf]],
                                  [[1.0, 1.0], [np.inf, np.inf]])
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    q = np.zeros((5, 4))
    q[3, 1] = 1.0 + 2 * JOINT_LIMIT_TOL  # arm0 joint2 outside at t = 0.3
    q[4, 1] = 1.5
    return setup.cell, t, q, joint_limit_status(setup.cell, t, q, status, "why", events)


@pytest.mark.parametrize(("status", "events", "expected"), [
    ("ok", [], "joint_limit"),
    ("uncertified", [], "joint_limit"),
    ("collision", [(0.25, "collision")], "collision"),  # before the limit: it wins
    ("collision", [(0.3, "collision")], "collision"),  # at the limit: it wins
    ("collision", [(0.4, "collision")], "joint_limit"),  # after: the limit came first
    ("diverged", [(0.45, "diverged")], "joint_limit"),
    ("diverged", [(0.3, "diverged")], "diverged"),  # the same sample: the run's own
    ("timeout", [], "timeout"),  # no event: its last sample, after the limit
    ("infeasible", [(0.2, "infeasible")], "infeasible"),
])
def test_the_precedence_of_joint_limit(status: str, events: list, expected: str) -> None:
    cell, t, q, (got, message, new_events) = _synthetic(status, events)
    if status == "timeout":
        expected = "joint_limit"  # t_j = 0.3 < its last sample 0.4
    assert got == expected
    if got == "joint_limit":
        assert "arm0/joint2" in message and "t = 0.3000 s" in message
        assert (0.3, "joint_limit") in new_events
        assert [e[0] for e in new_events] == sorted(e[0] for e in new_events)
    else:
        assert message == "why" and new_events == events


def test_the_tolerance_and_infinite_limits() -> None:
    lo, hi = np.array([-1.0, -np.inf]), np.array([1.0, np.inf])
    q = np.array([[1.0 + 0.5 * JOINT_LIMIT_TOL, 1e9], [0.0, -1e9], [np.nan, 0.0]])
    assert first_joint_limit(q, lo, hi) is None
    q[1, 0] = -1.0 - 2 * JOINT_LIMIT_TOL
    assert first_joint_limit(q, lo, hi) == (1, 0)
    assert first_joint_limit(q, np.full(2, -np.inf), np.full(2, np.inf)) is None


def test_joint_labels_name_the_arm_and_the_joint() -> None:
    cell = build(load_scenario("paper-dual-2dof")).cell
    assert cell.joint_labels() == ["arm0/joint1", "arm0/joint2", "arm1/joint1", "arm1/joint2"]


def test_joint_limit_is_a_status_and_never_a_success() -> None:
    assert "joint_limit" in STATUSES and "joint_limit" not in FINISHED
    m = {"status": "joint_limit", "message": "joint left/panda_joint4 ...", "collided": False,
         "converged": False}
    assert run_status(m)[0] == "fail"
    assert classify(m) == "joint_limit"
    ok = {"status": "ok", "collided": False, "converged": True, "max_torque_ratio": 1.5}
    assert run_status(ok)[:2] == ("warn", "OK, LIMITS EXCEEDED")
    assert run_status({**ok, "max_torque_ratio": 0.5})[1] != "OK, LIMITS EXCEEDED"


def test_the_campaign_schema_and_the_labels_have_the_keys() -> None:
    import pyarrow as pa

    for key in ("max_torque_ratio", "max_velocity_ratio", "joint_limit_time"):
        assert SCHEMA.field(key).type == pa.float64() and SCHEMA.field(key).nullable
    assert SCHEMA.field("joint_limit_joint").type == pa.string()
    for key in (*LIMIT_KEYS, "plant_max_torque_ratio"):
        assert key in METRIC_HEADERS


PANDA = """
name = "panda-joint-limit"
duration = 0.02
dt = 0.001
[controller]
kind = "cooperative"
kp = 6.0
kv = 5.0
limits = "none"
[safety]
r = 0.04
R = 0.2
geometry = "end-effector"
[[arms]]
name = "left"
model = "urdf:panda"
q0 = [0.0, 0.3, 0.0, -0.0698, 0.0, 2.1, 0.8]
qd0 = [0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0]
q_goal = [0.0, 0.3, 0.0, -0.0698, 0.0, 2.1, 0.8]
"""


def test_a_panda_pushed_through_its_joint_4_limit_ends_joint_limit() -> None:
    pytest.importorskip("pinocchio")
    # by default a URDF arm gets the bounded law, which refuses this start: too fast
    with pytest.raises(ScenarioError, match="start's kinetic energy .* is above the level"):
        build(loads_scenario(PANDA.replace('limits = "none"\n', "")))
    setup = build(loads_scenario(PANDA))
    arm = setup.cell.arms[0]
    assert arm.upper[3] == pytest.approx(-0.0698)  # q0 on the limit, moving out of it
    res = setup.simulate(engine="reference")
    m = res.metrics()
    assert m["status"] == res.status == "joint_limit"
    assert m["joint_limit_joint"] == "left/panda_joint4"
    assert m["joint_limit_time"] == pytest.approx(0.001)
    assert "left/panda_joint4" in m["message"] and "outside its range" in m["message"]
    assert not m["converged"]
    # the URDF's efforts and speeds: the ratios are defined
    torque, speed = _hand_ratios(res)
    assert m["max_torque_ratio"] == pytest.approx(torque, rel=1e-9)
    assert m["max_velocity_ratio"] == pytest.approx(speed, rel=1e-12)
    assert m["max_velocity_ratio"] >= 0.5 / 2.175 * (1 - 1e-3)


def test_the_mujoco_plant_reports_the_ratio_of_the_applied_torque() -> None:
    pytest.importorskip("mujoco")
    from coavoid.plant.mujoco_sim import simulate_mujoco

    setup = build(_paper(duration=0.05))
    mj = simulate_mujoco(setup.cell, setup.controller, setup.q0, setup.qd0, duration=0.05,
                         dt=0.001)
    pm = mj.plant_metrics()
    lim = np.array([50.0, 20.0, 40.0])
    by_hand = float(np.max(np.abs(mj.plant_torque[:, :3]) / lim))
    assert pm["plant_max_torque_ratio"] == pytest.approx(by_hand, rel=1e-12)
    # without a delay or a saturation the applied torque is u + G: the same ratio
    assert compute_metrics(mj)["max_torque_ratio"] == pytest.approx(by_hand, rel=1e-9)
    bare = build(_paper(duration=0.01, effort=(None, None), velocity=(None, None)))
    mj = simulate_mujoco(bare.cell, bare.controller, bare.q0, bare.qd0, duration=0.01,
                         dt=0.001)
    assert mj.plant_metrics()["plant_max_torque_ratio"] is None
