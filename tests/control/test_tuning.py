"""Tests of the ``gains = "auto"`` rule (coavoid.control.cooperative.tuning; docs/math.md,
Gains that fit the robot): a stable closed loop at 1 kHz, with one and two periods of
delay, on every shipped robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

import coavoid
from coavoid.control.cooperative.tuning import C_OMEGA, C_V, ZETA, auto_gains
from coavoid.model.arms.robots import robot_names
from coavoid.model.arms.urdf import UrdfArm
from coavoid.model.bounds import cell_bounds, joint_box
from coavoid.plant.mujoco_sim import simulate_mujoco

PERIOD = 1e-3


@pytest.fixture(scope="module", params=robot_names())
def robot(request):
    arm = UrdfArm(source=request.param, name=request.param)
    cell = coavoid.make_cell([arm])
    bounds = cell_bounds(cell, samples=400)
    return arm, cell, bounds


def test_the_rule_bounds_the_damping_rate_and_the_stiffness(robot) -> None:
    arm, cell, bounds = robot
    (g,) = auto_gains(cell, control_period=PERIOD, bounds=bounds)
    kv = np.asarray(g.k_v_joints)
    # the damping loop's rate at every sampled configuration is within c_v / T
    root = np.sqrt(kv)
    lam = np.linalg.eigvalsh(root[None, :, None] * bounds.inv_mass_samples[0]
                             * root[None, None, :])[:, -1]
    assert np.max(lam) * (1 + bounds.margin) <= C_V / PERIOD * (1 + 1e-9)
    # one damping ratio on every joint's largest inertia, at most ZETA
    ratio = kv / (2.0 * g.k_p * np.sqrt(bounds.mass))
    assert np.allclose(ratio, ratio[0]) and ratio[0] <= ZETA * (1 + 1e-12)
    assert g.k_p * math.sqrt(float(np.sum(bounds.inv_mass))) == pytest.approx(C_OMEGA / PERIOD)
    finite = np.isfinite(arm.effort_limit)
    if finite.any():  # the saturated tracking torque fits a quarter of the tightest room
        room = float(np.min((arm.effort_limit - bounds.gravity)[finite]))
        assert g.k_p * g.mu_o == pytest.approx(0.25 * max(room, 1e-3))


def test_explicit_gains_win(robot) -> None:
    _, cell, bounds = robot
    (g,) = auto_gains(cell, control_period=PERIOD, bounds=bounds, k_p=3.0, k_v=2.0)
    assert g.k_p == 3.0 and g.k_v == 2.0 and g.k_v_joints is None


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_auto_gains_keep_the_loop_stable_at_1_kHz(robot, delay) -> None:
    arm, cell, bounds = robot
    lo, hi = joint_box(arm)
    lo, hi = np.maximum(lo, -3.0), np.minimum(hi, 3.0)
    mid, span = 0.5 * (lo + hi), hi - lo
    q0, goal = mid - 0.15 * span, mid + 0.15 * span
    gains = auto_gains(cell, control_period=PERIOD, bounds=bounds)
    ctl = coavoid.make_controller(cell, "cooperative", q_goal=goal, gains=gains)
    res = simulate_mujoco(cell, ctl, q0, duration=4.0, dt=PERIOD, control_period=PERIOD,
                          delay_periods=delay)
    # before the damping aimed at each joint's largest inertia (it was capped at twice the
    # critical damping of the smallest), so100, xarm7 and z1 came within 0.011, 0.13 and
    # 0.044 rad of their goals at 1.8-2.0 s and swung back out, stalled at 3 s
    assert res.status == "ok", res.message
    err = np.linalg.norm(res.q - goal, axis=1)
    assert err[-1] < 0.5 * err[0]
    # no sustained oscillation: the energy function ends below where it started and the
    # speeds of the last second are well below the peak (the unbounded law does not keep
    # the speeds within the velocity limits: a light wrist runs fast; the bounded law
    # does, tests/control/test_bounded.py)
    assert res.V[-1] < res.V[0]
    speed = np.max(np.abs(res.qd), axis=1)
    assert np.all(np.isfinite(speed)) and np.max(speed[-1000:]) < 0.5 * np.max(speed)


def test_make_controller_on_urdf_arms_defaults_to_auto_gains_within_limits() -> None:
    """The user's two-UR5 swap: with the paper's default gains it commanded 8,698 N m at
    the first step and diverged at t = 0.001 s; with nothing but arms, bases and goals
    it now gets the auto gains, and its torques stay within the UR5's limits."""
    from coavoid.sim.metrics import limit_metrics

    arms = [UrdfArm(source="ur5", name="a", base=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
            UrdfArm(source="ur5", name="b", base=(1.0, 0.0, 0.0, 0.0, 0.0, math.pi))]
    cell = coavoid.make_cell(arms, geometry="capsules", r=0.04, R=0.2)
    start = np.array([0.6, -1.2, 1.4, -1.8, -1.57, 0.0])
    goal = np.array([-0.6, -1.2, 1.4, -1.8, -1.57, 0.0])
    ctl = coavoid.make_controller(cell, "cooperative", q_goal=np.concatenate([goal, goal]))
    rule = auto_gains(cell, bounds=cell_bounds(cell))
    assert [g.k_p for g in ctl.gains] == pytest.approx([g.k_p for g in rule], rel=1e-6)
    res = coavoid.simulate(cell, ctl, np.concatenate([start, start]), duration=3.0, dt=1e-3,
                           control_period=1e-3)
    # measured: the forearms meet at 0.090 m (R = 0.2 m) and the arms rest 1.11 rad from
    # their goals, no record since 1.44 s: stalled at 3 s (still closing in at 2 s)
    assert res.status == "stalled", res.message
    assert res.metrics()["stall_pair"] == "a:forearm_link-b:forearm_link"
    assert limit_metrics(res)["max_torque_ratio"] <= 1.0
    # explicit gains still win, and the paper's defaults are what a planar cell gets
    paper = coavoid.make_controller(cell, "cooperative", q_goal=np.concatenate([goal, goal]),
                                    k_p=6.0)
    assert paper.gains[0].k_p == 6.0 and paper.gains[0].k_v == 1000.0
