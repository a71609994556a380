"""Tests of the bounded-torque law, its budget and its assumptions (docs/math.md, Bounded
torques; coavoid.control.cooperative.bounded, .budget, .guarantee)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from coavoid.control.cooperative.budget import clearance, torque_bound
from coavoid.errors import ScenarioError
from coavoid.model.bounds import joint_box
from coavoid.scenarios import builtin_scenarios, loads_scenario
from coavoid.scenarios.build import build
from coavoid.sim.simulate import simulate

# The built-in paper-limits: two planar 2-link arms in a vertical plane (gravity along
# -y) with effort and velocity limits, swapping places past each other (the paper's
# geometry) under the bounded law.
BOUNDED_TOML = builtin_scenarios()["paper-limits"].read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def setup():
    return build(loads_scenario(BOUNDED_TOML))


def _unclipped(setup):
    """The setup's bounded law without its final clip (the budget unchanged)."""
    import copy

    ctl = copy.copy(setup.controller)
    ctl.effort_limit = np.full(setup.cell.n_dof, np.inf)
    return ctl


def test_the_scenario_meets_the_assumptions(setup) -> None:
    rep = setup.limits
    assert rep is not None and rep.met and rep.failure() is None
    ctl = setup.controller
    assert 0.0 < ctl.level < ctl.level_torque < math.inf
    # every joint's bound at the level fits its headroom above gravity
    room = ctl.budget.headroom
    assert np.all(torque_bound(ctl.level, ctl.budget) <= room)
    assert np.all(ctl.guaranteed_clearance() > setup.cell.r)


def _state_within_level(setup, fractions, reference_step, direction, energy_share, pair=None):
    """A state, controller states and V: q in the joint box, the reference near q, the
    velocity along ``direction`` (or approaching ``pair`` head-on) with a share of the
    energy left below the level."""
    ctl = setup.controller
    cell = setup.cell
    lo = np.concatenate([joint_box(a)[0] for a in cell.arms])
    hi = np.concatenate([joint_box(a)[1] for a in cell.arms])
    q = lo + np.asarray(fractions) * (hi - lo)
    z = ctl.initial_internal(q0=q)
    # the reference within a tracking potential of half the level (eq. 11: k_p^2 |e|^2/2)
    k_p = max(g.k_p for g in ctl.gains)
    z[-cell.n_dof:] = q + np.asarray(reference_step) * math.sqrt(ctl.level) / (2.0 * k_p)
    still = ctl(cell.state(q, np.zeros(cell.n_dof)), z)
    room = ctl.level - still.V
    assume(room > 0.0)
    M = np.zeros((cell.n_dof, cell.n_dof))
    for arm, s in zip(cell.arms, cell.slices, strict=True):
        M[s, s] = arm.mass_matrix(q[s])
    if pair is not None:  # straight at the other arm: -M^-1 g_k^T
        g = cell.state(q, np.zeros(cell.n_dof)).grad[pair]
        d = -np.linalg.solve(M, g)
    else:
        d = np.asarray(direction, dtype=float)
    assume(float(d @ M @ d) > 1e-12)
    qd = d * math.sqrt(2.0 * energy_share * room / float(d @ M @ d))
    return q, qd, z


unit = st.floats(0.0, 1.0, allow_nan=False)
small = st.floats(-1.0, 1.0, allow_nan=False)
signed = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(fractions=st.lists(unit, min_size=4, max_size=4),
       step=st.lists(small, min_size=4, max_size=4),
       direction=st.lists(signed, min_size=4, max_size=4),
       share=st.floats(0.0, 0.999, allow_nan=False))
def test_torque_bound_holds_on_random_states_within_the_level(setup, fractions, step,
                                                               direction, share) -> None:
    q, qd, z = _state_within_level(setup, fractions, step, direction, share)
    ctl = _unclipped(setup)
    out = ctl(setup.cell.state(q, qd), z)
    assert out.V <= ctl.level * (1 + 1e-9)
    bound = torque_bound(ctl.level, ctl.budget)
    assert np.all(np.abs(out.u) <= bound + 1e-9)
    G = setup.cell.state(q, qd).G
    assert np.all(np.abs(out.u + G) <= ctl.budget.effort + 1e-9)


@pytest.fixture(scope="module")
def edge_states(setup):
    """Joint-box fractions whose pair lies between its guaranteed clearance and R: the
    outer barrier, where the level allows the fastest approach."""
    cell = setup.cell
    lo = np.concatenate([joint_box(a)[0] for a in cell.arms])
    hi = np.concatenate([joint_box(a)[1] for a in cell.arms])
    low = float(setup.controller.guaranteed_clearance()[0])
    rng = np.random.default_rng(7)
    pool = []
    while len(pool) < 64:
        f = rng.uniform(0.0, 1.0, cell.n_dof)
        phi = cell.distances(lo + f * (hi - lo))[0]
        if low < phi < cell.R[0]:
            pool.append(f)
    return pool


@settings(max_examples=150, deadline=None)
@given(index=st.integers(0, 63), step=st.lists(small, min_size=4, max_size=4),
       share=st.floats(0.5, 0.999, allow_nan=False))
def test_torque_bound_holds_at_the_edge_of_R_approaching_fast(setup, edge_states, index,
                                                               step, share) -> None:
    cell = setup.cell
    q, qd, z = _state_within_level(setup, edge_states[index], step, None, share, pair=0)
    ctl = _unclipped(setup)
    state = cell.state(q, qd)
    assert state.phidot[0] < 0.0  # approaching
    out = ctl(state, z)
    assert np.all(np.abs(out.u) <= torque_bound(ctl.level, ctl.budget) + 1e-9)
    assert np.all(np.abs(out.u + state.G) <= ctl.budget.effort + 1e-9)


def test_a_run_stays_within_its_limits_its_level_and_its_clearance(setup) -> None:
    res = simulate(setup.cell, setup.controller, setup.q0, setup.qd0, duration=3.0,
                   dt=1e-3, control_period=1e-3)
    assert res.status == "ok"
    ctl = setup.controller
    G = np.array([setup.cell.state(q, np.zeros(4)).G for q in res.q[::10]])
    assert np.max(np.abs(res.u[::10] + G) / ctl.budget.effort) <= 1.0
    assert np.max(np.abs(res.qd) / ctl.velocity_limit) <= 1.0
    assert np.max(res.V) <= ctl.level * (1 + 1e-6)
    assert np.min(res.phi) >= np.min(ctl.guaranteed_clearance()) - 1e-6
    # the reference moves: the arms make progress toward their goals
    err = np.linalg.norm(res.q - setup.q_goal, axis=1)
    assert err[-1] < 0.9 * err[0]


def test_clearance_is_r_plus_the_share_of_R_minus_r_the_level_allows() -> None:
    r, R, ka, d = np.array([0.1]), np.array([0.6]), np.array([0.5]), np.array([0.1])
    assert clearance(0.0, r, R, ka, d)[0] == pytest.approx(0.6)
    # barrier energy delta k_a ((phi - R)/(phi - r))^2 at the clearance equals the level
    phi = clearance(0.02, r, R, ka, d)[0]
    assert d[0] * ka[0] * ((phi - R[0]) / (phi - r[0])) ** 2 == pytest.approx(0.02)


def test_a_joint_without_room_above_gravity_is_refused_by_name() -> None:
    text = BOUNDED_TOML.replace("torque_limit = [60.0, 30.0]", "torque_limit = [60.0, 5.0]",
                                1)
    with pytest.raises(ScenarioError) as exc:
        build(loads_scenario(text))
    msg = str(exc.value)
    assert "arm0/joint2" in msg and "effort limit 5 N m" in msg
    assert "allow_unguaranteed" in msg


def test_a_start_inside_the_barrier_above_the_level_names_the_pair_and_R() -> None:
    # the second arm starts in the first one's pose, shifted by its base: the hands are
    # 0.3 m apart, well inside R = 0.6 m; the barrier energy is above the level, and a
    # smaller R would fit
    text = BOUNDED_TOML.replace("q0 = [1.0471975511965976, 2.356194490192345]",
                                "q0 = [2.0943951023931953, 1.5707963267948966]", 1)
    with pytest.raises(ScenarioError) as exc:
        build(loads_scenario(text))
    msg = str(exc.value)
    assert "pair arm0-arm1" in msg and "R <= " in msg and "R = 0.6 m now" in msg
    needed = float(msg.split("R <= ")[1].split(" m")[0])
    # the radius named does meet the assumption
    fixed = text.replace("R = 0.6", f"R = {needed * 0.999:.6g}", 1)
    assert build(loads_scenario(fixed)).limits.met
    allowed = text.replace("geometry = \"end-effector\"",
                           "geometry = \"end-effector\"\nallow_unguaranteed = true", 1)
    assert not build(loads_scenario(allowed)).limits.met


def test_validate_prints_the_report_and_exits_2_where_run_would_refuse(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(BOUNDED_TOML.replace("torque_limit = [60.0, 30.0]",
                                        "torque_limit = [60.0, 5.0]", 1))
    for cmd in (["validate", str(bad)], ["run", str(bad), "--out", str(tmp_path / "o")]):
        p = subprocess.run([sys.executable, "-m", "coavoid", *cmd], capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and "arm0/joint2" in lines[0] and "Traceback" not in p.stderr
    good = tmp_path / "good.toml"
    good.write_text(BOUNDED_TOML)
    p = subprocess.run([sys.executable, "-m", "coavoid", "validate", str(good)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "torque guarantee met" in p.stdout and "pair arm0-arm1" in p.stdout


def test_limits_urdf_is_refused_for_kinds_without_the_bounded_law() -> None:
    for kind in ("apf", "cbf-qp"):
        text = BOUNDED_TOML.replace('kind = "cooperative"', f'kind = "{kind}"', 1)
        text = text.replace('gains = "auto"\n', "", 1)
        with pytest.raises(ScenarioError, match="controller.limits"):
            loads_scenario(text)
