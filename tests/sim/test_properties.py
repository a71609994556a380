"""Property-based tests of the closed loop (docs/math.md, Certificate, Theorem 1): on random safe
two- and three-arm planar scenarios the Lyapunov function V never rises beyond
integration error and no pair ever reaches phi <= r.

Numerical notes (measured on this code).  The avoidance weight W = delta - phidot acts
as a damping of coefficient k_a |V_a'(phi)| along the pair gradient, which becomes very
stiff near r, and W switches discontinuously at phidot = 0; fixed-step RK4 then lets V
rise at a stall by an amount that shrinks quickly with the step (on the paper example:
~1 at 1 ms, 0.2 at 0.5 ms, 2e-4 at 0.25 ms).  The random scenarios therefore use
moderate gains (k_p = 10 under the eq. 11 reading, i.e. stiffness 100; k_v 20..50;
k_a = 0.5; delta = 0.1) and dt = 5e-4, and allow V to rise by at most 1e-6 V(0) between
samples; a larger rise must vanish when the step is halved (at most twice).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from coavoid import ArmGains, Cell, CooperativeController, Pair, PlanarArm, simulate
from coavoid.sim.metrics import certificate_check
from coavoid.sim.result import FINISHED

finite = dict(allow_nan=False, allow_infinity=False)
R_COLL, R_DET = 0.1, 0.4
DT = 5e-4
V_RISE_TOL = 1e-6  # relative to V(0)


def fl(lo: float, hi: float):
    return st.floats(lo, hi, **finite)


@st.composite
def scenarios(draw, n_arms: int | None = None):
    """Arms of 2 or 3 links with bases on a small circle (so that their workspaces
    overlap), random start and goal configurations, random initial joint speeds."""
    k = draw(st.sampled_from([2, 3])) if n_arms is None else n_arms
    radius = draw(fl(0.3, 0.45)) if k == 2 else draw(fl(0.4, 0.6))
    phase = draw(fl(-math.pi, math.pi))
    arms = []
    for a in range(k):
        n = draw(st.integers(2, 3))
        L = np.array(draw(st.lists(fl(0.3, 0.7), min_size=n, max_size=n)))
        ang = phase + 2 * math.pi * a / k
        base = (radius * math.cos(ang) + draw(fl(-0.1, 0.1)),
                radius * math.sin(ang) + draw(fl(-0.1, 0.1)), draw(fl(-math.pi, math.pi)))
        arms.append(PlanarArm(
            lengths=L, masses=draw(st.lists(fl(0.5, 2.0), min_size=n, max_size=n)),
            com=np.array(draw(st.lists(fl(0.3, 0.7), min_size=n, max_size=n))) * L,
            inertias=draw(st.lists(fl(0.05, 0.5), min_size=n, max_size=n)), base=base,
            name=f"arm{a}"))
    pairs = [Pair(arm_i=i, arm_j=j, r=R_COLL, R=R_DET, k_a=0.5, delta=0.1)
             for i, j in itertools.combinations(range(k), 2)]
    cell = Cell(arms, pairs)
    N = cell.n_dof
    angles = st.lists(fl(-math.pi, math.pi), min_size=N, max_size=N).map(np.array)
    q0 = draw(angles)
    q_goal = draw(angles)
    qd0 = draw(st.lists(fl(-1.0, 1.0), min_size=N, max_size=N).map(np.array))
    kv = draw(fl(20.0, 50.0))
    return cell, q0, qd0, q_goal, kv


def _check_run(cell, ctrl, q0, qd0, duration):
    """Safe, finite, Vdot <= 0 at every sample, and V never rising beyond integration
    error: a rise above V_RISE_TOL V(0) at DT must go away under step refinement (it did,
    on every case found so far: e.g. a light arm with k_v = 49 starting at 1 rad/s rose
    by 2e-5 V(0) in the first 0.5 ms step, and not at all at 0.25 ms or event-located)."""
    dt = DT
    for _attempt in range(3):
        res = simulate(cell, ctrl, q0, qd0, duration=duration, dt=dt)
        # uncertified: V rose beyond rtol V(0); refined below like any rise
        assert res.status in FINISHED, res.message
        assert np.all(res.phi > cell.r)
        assert np.all(np.isfinite(res.V))
        # the logged certificate agrees: Vdot <= 0 at every sample
        assert np.all(res.Vdot <= 0.0)
        # the rise of V above its running minimum (Vdot <= 0: no work admitted)
        rise, _, tol = certificate_check(res.t, res.V, res.Vdot, [], V_RISE_TOL)
        # (the 1e-12 only matters for a start at rest on the goal, where V(0) = 0)
        if rise <= tol + 1e-12:
            return res
        dt /= 2.0
    raise AssertionError(f"V rose by {rise:.3g} (V0 = {res.V[0]:.4g}) even at dt = {2 * dt:g}")


@settings(max_examples=20, deadline=None)
@given(scenarios())
def test_cooperative_v_nonincreasing_and_safe(sc):
    cell, q0, qd0, q_goal, kv = sc
    assume(np.min(cell.distances(q0)) > R_COLL + 0.02)
    gains = tuple(ArmGains(k_p=10.0, k_v=kv) for _ in cell.arms)
    ctrl = CooperativeController(cell=cell, kind="cooperative", q_goal=q_goal, gains=gains)
    _check_run(cell, ctrl, q0, qd0, 1.5)


@settings(max_examples=12, deadline=None)
@given(scenarios(), st.sampled_from(["distance-only", "apf"]))
def test_baselines_v_nonincreasing_and_safe(sc, kind):
    """The smooth baselines carry the same certificate (without the switch)."""
    cell, q0, qd0, q_goal, kv = sc
    assume(np.min(cell.distances(q0)) > R_COLL + 0.02)
    gains = tuple(ArmGains(k_p=10.0, k_v=kv) for _ in cell.arms)
    eta = 2.0 * cell.k_a * cell.delta * (cell.R - cell.r) ** 2
    ctrl = CooperativeController(cell=cell, kind=kind, q_goal=q_goal, gains=gains, eta=eta)
    _check_run(cell, ctrl, q0, qd0, 1.0)


def _swap_cell(n_arms: int) -> tuple[Cell, np.ndarray, np.ndarray]:
    """Identical 2-link arms on a circle of radius 0.6 facing the centre; each end
    effector starts 0.35 m from the centre on its own side and is sent through the centre
    to the opposite side (a crowded head-on swap)."""
    arms = []
    q0, qg = [], []
    for a in range(n_arms):
        ang = 2 * math.pi * a / n_arms + 0.3
        base = (0.6 * math.cos(ang), 0.6 * math.sin(ang), ang + math.pi)
        arms.append(PlanarArm(lengths=[0.5, 0.5], masses=[1.0, 1.0], com=[0.25, 0.25],
                              inertias=[0.1, 0.1], base=base, name=f"arm{a}"))
        # reach a (target distance from the base along the base direction) elbow-up
        for reach, out in ((0.6 - 0.35, q0), (0.6 + 0.3, qg)):
            c2 = (reach**2 - 0.5) / 0.5
            q2 = math.acos(max(-1.0, min(1.0, c2)))
            q1 = -math.atan2(0.5 * math.sin(q2), 0.5 + 0.5 * math.cos(q2))
            out.extend([q1, q2])
    pairs = [Pair(arm_i=i, arm_j=j, r=R_COLL, R=R_DET, k_a=0.5, delta=0.1)
             for i, j in itertools.combinations(range(n_arms), 2)]
    return Cell(arms, pairs), np.array(q0), np.array(qg)


def test_crowded_swap_needs_avoidance_and_stays_safe():
    """A deterministic case where avoidance must act: without it three arms collide;
    with the cooperative law they do not and V decreases monotonically."""
    cell, q0, qg = _swap_cell(3)
    assert np.min(cell.distances(q0)) > R_DET  # safe start, outside every detection radius
    gains = tuple(ArmGains(k_p=10.0, k_v=30.0) for _ in cell.arms)
    none = simulate(cell, CooperativeController(cell=cell, kind="none", q_goal=qg, gains=gains), q0,
                    duration=1.5, dt=DT)
    assert none.status == "collision"
    ctrl = CooperativeController(cell=cell, kind="cooperative", q_goal=qg, gains=gains)
    res = _check_run(cell, ctrl, q0, None, 1.5)
    assert np.min(res.phi) < R_DET  # the avoidance zone was entered
    assert np.any(np.abs(res.u_a) > 0)
