"""Tests of the cooperative law, its baselines and the Lyapunov certificate
(coavoid.control.cooperative.controller; docs/math.md: the law and its certificate), on
the paper's example."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from coavoid import ArmGains, CooperativeController, simulate
from coavoid.control.cooperative.terms import (
    apf_potential,
    apf_potential_derivative,
    orthogonal_direction,
)
from coavoid.errors import InputError
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build

finite = dict(allow_nan=False, allow_infinity=False)
KINDS = ("cooperative", "distance-only", "apf", "none")


# --- fixtures -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def paper():
    return build(load_scenario("paper-dual-2dof"))


@pytest.fixture(scope="module")
def mirror():
    return build(load_scenario("mirror-deadlock"))


def eta_equal(cell) -> np.ndarray:
    """The FIRAS gain that makes the APF barrier equal to k_a delta V_a exactly."""
    return 2.0 * cell.k_a * cell.delta * (cell.R - cell.r) ** 2


def controller(setup, kind: str, **kw) -> CooperativeController:
    kw.setdefault("gains", setup.controller.gains)
    kw.setdefault("q_goal", setup.q_goal)
    if kind == "apf":
        kw.setdefault("eta", eta_equal(setup.cell))
    return CooperativeController(cell=setup.cell, kind=kind, **kw)


@pytest.fixture(scope="module")
def near_state(paper):
    """A configuration near the closest approach of the cooperative run (phi < R)."""
    res = simulate(paper.cell, controller(paper, "cooperative"), paper.q0, paper.qd0,
                   duration=0.2, dt=1e-3)
    k = int(np.argmin(res.phi[:, 0]))
    assert paper.cell.r[0] < res.phi[k, 0] < paper.cell.R[0]
    return res.q[k].copy()


# independent formulas (docs/math.md: the law and its certificate), written out again here
def Va(phi, r, R):
    return ((phi - R) / (phi - r)) ** 2 if phi < R else 0.0


def dVa(phi, r, R):
    return 2 * (R - r) * (phi - R) / (phi - r) ** 3 if phi < R else 0.0


def W_of(phidot, delta):
    return delta - phidot if phidot <= 0 else 0.0


def tracking_P(e, kp, reading="eq11"):
    # mu_o = inf in these tests
    v = 0.5 * kp * float(e @ e)
    return kp * v if reading == "eq11" else v


def states_near(paper, near_state):
    """Hypothesis strategy: (q, qd) near the closest approach, any approach direction."""
    dq = st.lists(st.floats(-0.05, 0.05, **finite), min_size=4, max_size=4).map(np.array)
    qd = st.lists(st.floats(-3.0, 3.0, **finite), min_size=4, max_size=4).map(np.array)
    return st.tuples(dq.map(lambda d: near_state + d), qd)


# --- avoidance term per kind ----------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_no_avoidance_beyond_R(paper, kind):
    ctrl = controller(paper, kind)
    cell = paper.cell
    rng = np.random.default_rng(1)
    # arm 0 folded to the left, arm 1 to the right: end effectors far apart
    for _ in range(50):
        q = np.array([math.pi, 0.0, 0.0, 0.0]) + rng.uniform(-0.5, 0.5, 4)
        qd = rng.uniform(-3, 3, 4)
        s = cell.state(q, qd)
        assert s.phi[0] > cell.R[0]
        out = ctrl(s)
        np.testing.assert_array_equal(out.u_a, 0.0)
        np.testing.assert_array_equal(out.u_eps, 0.0)
        np.testing.assert_array_equal(out.Va, 0.0)
        # the whole law is then tracking + damping
        kp = np.array([g.k_p for g in paper.controller.gains])
        kv = np.array([g.k_v for g in paper.controller.gains])
        e = q - paper.q_goal
        expected = -np.repeat(kp**2, 2) * e - np.repeat(kv, 2) * qd
        np.testing.assert_allclose(out.u, expected, rtol=1e-13, atol=1e-9)


def test_no_avoidance_beyond_R_random(paper):
    """Random configurations: whenever phi > R, u_a == 0 for every kind."""
    cell = paper.cell
    ctrls = [controller(paper, k) for k in KINDS]
    rng = np.random.default_rng(2)
    n_far = 0
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 4)
        qd = rng.uniform(-3, 3, 4)
        s = cell.state(q, qd)
        if s.phi[0] <= cell.R[0]:
            continue
        n_far += 1
        for c in ctrls:
            np.testing.assert_array_equal(c(s).u_a, 0.0)
    assert n_far > 100


def test_kinds(paper, near_state):
    cell = paper.cell
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = near_state + rng.uniform(-0.03, 0.03, 4)
        qd = rng.uniform(-3, 3, 4)
        s = cell.state(q, qd)
        assert cell.r[0] < s.phi[0] < cell.R[0]
        out = {k: controller(paper, k)(s) for k in KINDS}
        # 'none': never an avoidance torque
        np.testing.assert_array_equal(out["none"].u_a, 0.0)
        # distance-only: W == delta always, u_a = -k_a delta V_a' g
        np.testing.assert_array_equal(out["distance-only"].W, cell.delta)
        g = s.grad[0]
        ua_do = -cell.k_a[0] * cell.delta[0] * dVa(s.phi[0], cell.r[0], cell.R[0]) * g
        np.testing.assert_allclose(out["distance-only"].u_a, ua_do, rtol=1e-12)
        # the barrier pushes the two points apart: u_a . g > 0 (phi grows along u_a)
        assert out["distance-only"].u_a @ g > 0
        # cooperative: W = delta - phidot approaching, 0 receding
        W = W_of(s.phidot[0], cell.delta[0])
        assert out["cooperative"].W[0] == pytest.approx(W, rel=1e-14, abs=0)
        ua_c = -cell.k_a[0] * W * dVa(s.phi[0], cell.r[0], cell.R[0]) * g
        np.testing.assert_allclose(out["cooperative"].u_a, ua_c, rtol=1e-12, atol=1e-300)
        # apf with eta = 2 k_a delta (R - r)^2 is exactly the distance-only law
        np.testing.assert_allclose(out["apf"].u_a, out["distance-only"].u_a, rtol=1e-10)
        np.testing.assert_allclose(out["apf"].u, out["distance-only"].u, rtol=1e-10,
                                   atol=1e-9)
        assert out["apf"].V == pytest.approx(out["distance-only"].V, rel=1e-12)
        assert out["apf"].Vdot == pytest.approx(out["distance-only"].Vdot, rel=1e-12)
        # the tracking, damping parts do not depend on the kind
        for k in KINDS:
            np.testing.assert_array_equal(out[k].u_o, out["none"].u_o)
            np.testing.assert_allclose(out[k].u - out[k].u_a, out["none"].u, rtol=1e-14,
                                       atol=1e-10)


def test_cooperative_receding_has_no_avoidance(paper, near_state):
    """Receding (phidot > 0): W = 0, so the cooperative law applies no avoidance torque
    although phi < R (the distance-only law still does)."""
    cell = paper.cell
    s0 = cell.state(near_state, np.zeros(4))
    qd = 2.0 * s0.grad[0] / np.linalg.norm(s0.grad[0])  # steepest ascent of phi
    s = cell.state(near_state, qd)
    assert s.phidot[0] > 0
    out = controller(paper, "cooperative")(s)
    assert out.W[0] == 0.0
    np.testing.assert_array_equal(out.u_a, 0.0)
    assert np.linalg.norm(controller(paper, "distance-only")(s).u_a) > 0
    # approaching along the same line: W = delta + |phidot| > delta
    s2 = cell.state(near_state, -qd)
    out2 = controller(paper, "cooperative")(s2)
    assert out2.W[0] == pytest.approx(cell.delta[0] + s.phidot[0], rel=1e-12)
    assert out2.W[0] > cell.delta[0]


# --- the certificate ----------------------------------------------------------------------

def _with_gains(setup, **kw):
    return tuple(dataclasses.replace(g, **kw) for g in setup.controller.gains)


def _expected_V(setup, ctrl, s, kind):
    cell = setup.cell
    V = 0.0
    for a, sl in enumerate(cell.slices):
        g = ctrl.gains[a]
        V += tracking_P(s.q[sl] - setup.q_goal[sl], g.k_p, ctrl.kp_reading)
        V += 0.5 * s.qd[sl] @ s.M[sl, sl] @ s.qd[sl]
    for k in range(cell.n_pairs):
        if kind in ("cooperative", "distance-only"):
            V += cell.delta[k] * cell.k_a[k] * Va(s.phi[k], cell.r[k], cell.R[k])
        elif kind == "apf":
            V += apf_potential(s.phi[k], cell.r[k], cell.R[k], ctrl.eta[k])
    return V


def _barrier_slope(setup, ctrl, s, kind, k):
    cell = setup.cell
    if kind in ("cooperative", "distance-only"):
        return cell.delta[k] * cell.k_a[k] * dVa(s.phi[k], cell.r[k], cell.R[k])
    if kind == "apf":
        return apf_potential_derivative(s.phi[k], cell.r[k], cell.R[k], ctrl.eta[k])
    return 0.0


@pytest.mark.parametrize("kind", KINDS)
def test_certificate_term_by_term(paper, near_state, kind):
    """V and Vdot against docs/math.md, Certificate term by term, and Vdot against the chain rule
    d/dt V along the closed loop M qdd = u + d - C qd (gravity compensated), which uses
    the controller's total torque u and the arm's Mdot: this checks u, V and Vdot
    against each other.  Robust term, disturbance and perturbation are all switched on."""
    cell = paper.cell
    rho, mu_eps = 3.0, 40.0
    gains = _with_gains(paper, rho=rho, mu_eps=mu_eps)
    ctrl = controller(paper, kind, gains=gains)
    rng = np.random.default_rng(11)
    n_eps = 0
    for trial in range(40):
        q = near_state + rng.uniform(-0.03, 0.03, 4)
        qd = rng.uniform(-3, 3, 4)
        if trial == 0:
            qd[:2] = 0.0  # robust term at qd_i = 0
        d = rng.uniform(-1, 1, 4)
        s = cell.state(q, qd)
        assert cell.r[0] < s.phi[0] < cell.R[0]
        # stall detector primed: filtered speed 0, dwell timer at 1.5 T_dwell (amplitude 0.5)
        z = ctrl.initial_internal()
        for a, sl in enumerate(cell.slices):
            z[sl.stop + a] = 1.5 * gains[a].stall_dwell
        out = ctrl(s, z, d=d)
        # V
        assert out.V == pytest.approx(_expected_V(paper, ctrl, s, kind), rel=1e-12)
        # Vdot, term by term
        Vdot = 0.0
        for a, sl in enumerate(cell.slices):
            qa = s.qd[sl]
            nq = np.linalg.norm(qa)
            u_d = -rho * qa / nq if nq > 0 else np.zeros(2)
            np.testing.assert_allclose(out.u_d[sl], u_d, rtol=1e-13, atol=0)
            Vdot += -gains[a].k_v * nq**2 + qa @ (u_d + d[sl]) + qa @ out.u_eps[sl]
            # q_dot^T u_eps = 0
            assert abs(qa @ out.u_eps[sl]) <= 1e-12 * (1 + nq * np.linalg.norm(out.u_eps[sl]))
            if np.linalg.norm(out.u_eps[sl]) > 0:
                n_eps += 1
        if kind == "cooperative":
            for k in range(cell.n_pairs):
                W = W_of(s.phidot[k], cell.delta[k])
                Vdot += cell.k_a[k] * (cell.delta[k] - W) * dVa(s.phi[k], cell.r[k],
                                                                 cell.R[k]) * s.phidot[k]
        scale = gains[0].k_v * np.sum(qd**2) + 1e3
        assert out.Vdot == pytest.approx(Vdot, rel=1e-12, abs=1e-12 * scale)
        # chain rule with the real plant
        Vdot_true = 0.0
        for a, sl in enumerate(cell.slices):
            arm = cell.arms[a]
            qa, qda = s.q[sl], s.qd[sl]
            Mdot = arm.mass_matrix_derivative(qa) @ qda
            e = qa - paper.q_goal[sl]
            Vdot_true += gains[a].k_p ** 2 * e @ qda  # d/dt P (eq. 11 reading)
            Vdot_true += qda @ (out.u[sl] + d[sl] - s.h[sl]) + 0.5 * qda @ Mdot @ qda
        for k in range(cell.n_pairs):
            Vdot_true += _barrier_slope(paper, ctrl, s, kind, k) * s.phidot[k]
        assert Vdot_true == pytest.approx(out.Vdot, rel=1e-9, abs=1e-9 * scale)
        # the decomposition of u
        u_v = -np.repeat([g.k_v for g in gains], 2) * qd
        np.testing.assert_allclose(out.u, out.u_o + out.u_a + u_v + out.u_d + out.u_eps,
                                   rtol=1e-14, atol=1e-9)
        # every term of Vdot <= 0 without disturbance
        assert ctrl(s, z).Vdot <= 0.0
    if kind != "none":
        assert n_eps > 0  # the perturbation really was on in some trials


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_cooperative_vdot_nonpositive(paper, near_state, data):
    """No disturbance: the cooperative certificate is <= 0 in every state."""
    cell = paper.cell
    q, qd = data.draw(states_near(paper, near_state))
    s = cell.state(q, qd)
    assume(s.phi[0] > cell.r[0])
    out = controller(paper, "cooperative")(s)
    assert out.Vdot <= 0.0
    # relative rounding, and an absolute slack of 1e3 times the smallest normal number:
    # Hypothesis draws speeds like 7e-162 rad/s, whose squares are subnormal and carry
    # only a few significant bits (a clean-clone run found qd.qd = 5.4e-323)
    tiny = 1e3 * np.finfo(float).tiny
    assert out.Vdot <= -paper.controller.gains[0].k_v * float(qd @ qd) * (1 - 1e-12) + tiny


# --- logged Vdot against the derivative of the logged V ----------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_logged_vdot_matches_derivative_of_logged_v(paper, kind):
    """Fourth-order central differences of the logged V against the logged Vdot, on
    samples whose 5-point stencil (plus 2 samples margin) stays on one branch of W
    (same sign of phidot, same side of R, |phidot| larger than its change over a step),
    after the initial fast transient (5 ms).
    dt = 2.5e-4: the differences are accurate to ~1e-6 relative except near the
    closest approach, where the barrier makes the motion stiff (measured < 6e-5)."""
    dt = 2.5e-4
    cell = paper.cell
    res = simulate(cell, controller(paper, kind), paper.q0, paper.qd0, duration=0.6, dt=dt)
    if kind == "none":
        # the paper's claim under the eq. 11 reading: without avoidance the arms collide
        assert res.status == "collision"
    else:
        assert res.status == "ok"
        assert np.max(np.diff(res.V)) <= 0.0
    V, Vdot, t = res.V, res.Vdot, res.t
    assert np.all(np.isfinite(V))
    branch = (res.phidot <= 0).astype(int) + 2 * (res.phi < cell.R).astype(int)
    change = np.any(branch[1:] != branch[:-1], axis=1)
    # a sign change of phidot inside a step (invisible in the log) cannot be ruled out
    # where |phidot| is smaller than its change over one step
    step = np.abs(np.diff(res.phidot, axis=0))
    jump = np.zeros_like(res.phidot)
    jump[1:] = step
    jump[:-1] = np.maximum(jump[:-1], step)
    inside = res.phi < cell.R
    change |= np.any(inside[1:] & (np.abs(res.phidot[1:]) <= 2 * jump[1:]), axis=1)
    ok = np.ones(len(V), dtype=bool)
    ok[:2] = ok[-2:] = False
    for c in np.nonzero(change)[0]:
        ok[max(c - 3, 0): c + 5] = False
    ok &= t > 5e-3
    idx = np.nonzero(ok)[0]
    assert idx.size > (100 if kind == "none" else 1500)
    fd4 = (-V[idx + 2] + 8 * V[idx + 1] - 8 * V[idx - 1] + V[idx - 2]) / (12 * dt)
    err = np.abs(fd4 - Vdot[idx])
    assert np.all(err <= 1e-4 * np.abs(Vdot[idx]) + 1e-9 * np.max(np.abs(Vdot)))
    # and the bulk is much tighter than that
    assert np.median(err / np.abs(Vdot[idx])) < 1e-8
    if kind in ("cooperative", "distance-only", "apf"):
        # the avoidance zone was entered and checked there too
        engaged = res.phi[idx, 0] < cell.R[0]
        assert engaged.sum() > 500
    if kind == "cooperative":
        # the check is sharp enough to see the avoidance part of Vdot: it exceeds the
        # tolerance by a factor 10 on many of the checked samples
        term = np.array([cell.k_a[0] * (cell.delta[0] - w) * dVa(p, cell.r[0], cell.R[0]) * pd
                         for w, p, pd in zip(res.W[idx, 0], res.phi[idx, 0],
                                             res.phidot[idx, 0], strict=True)])
        assert np.sum(np.abs(term) > 1e-3 * np.abs(Vdot[idx])) > 100


# --- deadlock perturbation ----------------------------------------------------------------

def test_perturbation_orthogonal_to_qd_on_mirror_deadlock(mirror):
    res = mirror.simulate()
    cell = mirror.cell
    # 1 ms RK4 lets V rise by 0.98 J at t = 1.62 s, a switch of W (issue 13, item 2)
    assert res.status == "uncertified" and "certificate broke" in res.message
    assert np.any(res.eps_amp > 0), "the perturbation never engaged"
    engaged = 0
    for sl in cell.slices:
        qd, ue = res.qd[:, sl], res.u_eps[:, sl]
        dots = np.einsum("ij,ij->i", qd, ue)
        scale = np.linalg.norm(qd, axis=1) * np.linalg.norm(ue, axis=1)
        assert np.all(np.abs(dots) <= 1e-12 * scale + 1e-300)
        engaged += int(np.sum(np.linalg.norm(ue, axis=1) > 1.0))
    assert engaged > 100
    # it does its job: the arms get past each other and converge, without collision
    assert res.phi.min() > cell.r[0]
    assert np.linalg.norm(res.q[-1] - mirror.q_goal) < 1e-3


def test_mirror_deadlock_stalls_without_perturbation(mirror):
    """docs/math.md, the law measured fact: without the perturbation the arms stay stuck."""
    gains = tuple(dataclasses.replace(g, mu_eps=0.0) for g in mirror.controller.gains)
    ctrl = CooperativeController(cell=mirror.cell, kind="cooperative", q_goal=mirror.q_goal,
                                 gains=gains)
    res = simulate(mirror.cell, ctrl, mirror.q0, mirror.qd0, duration=3.0, dt=1e-3)
    # finished without collision; 1 ms RK4 lets V rise at the switch of W (issue 13, item 2)
    assert res.status == "uncertified" and "certificate broke" in res.message
    assert np.linalg.norm(res.q[-1] - mirror.q_goal) > 0.3
    np.testing.assert_array_equal(res.u_eps, 0.0)


def test_stall_detector_states_and_amplitude(mirror):
    cell = mirror.cell
    gains = mirror.controller.gains
    ctrl = mirror.controller
    # the stalled state of the mirror swap: end effectors near each other, at rest
    res = simulate(cell, CooperativeController(cell=cell, kind="cooperative", q_goal=mirror.q_goal,
                                    gains=tuple(dataclasses.replace(g, mu_eps=0.0)
                                                for g in gains)),
                   mirror.q0, mirror.qd0, duration=2.0, dt=1e-3)
    q = res.q[-1]
    qd = np.array([0.01, -0.02, 0.015, 0.005])
    s = cell.state(q, qd)
    assert s.phi[0] < cell.R[0]
    T = gains[0].stall_dwell
    for c, amp in ((0.0, 0.0), (T, 0.0), (1.25 * T, 0.25), (1.5 * T, 0.5), (2 * T, 1.0),
                   (3 * T, 1.0)):
        z = ctrl.initial_internal()
        sig = np.array([0.001, 0.002])
        for a, sl in enumerate(cell.slices):
            zb, m = ctrl._zb(a), sl.stop - sl.start  # filtered qd (m), then the timer
            z[zb:zb + m] = sig
            z[zb + m] = c
        out = ctrl(s, z)
        np.testing.assert_allclose(out.eps_amp, amp, rtol=1e-12, atol=1e-15)
        for a, sl in enumerate(cell.slices):
            # filter: sigma_dot = (qd - sigma)/tau_f; timer: +1 while stalled below 2 T
            zb, m = ctrl._zb(a), sl.stop - sl.start
            np.testing.assert_allclose(out.zdot[zb:zb + m],
                                       (qd[sl] - sig) / gains[a].stall_filter, rtol=1e-13)
            assert out.zdot[zb + m] == (1.0 if c < 2 * T else 0.0)
            # direction: tangents weighted by -V_a', normalised, projected
            raw = -out.dVa[0] * s.tangent[0, sl]
            direction = orthogonal_direction(raw / np.linalg.norm(raw), out.u_a[sl], qd[sl])
            np.testing.assert_allclose(out.u_eps[sl], gains[a].mu_eps * amp * direction,
                                       rtol=1e-12, atol=1e-12)
            assert abs(out.u_eps[sl] @ qd[sl]) <= 1e-12 * gains[a].mu_eps
    # not stalled (fast filtered speed): the timer decays, c_dot = -c/T
    z = ctrl.initial_internal(np.array([1.0, 1.0, -1.0, 1.0]))
    for a, sl in enumerate(cell.slices):
        z[ctrl._zb(a) + sl.stop - sl.start] = 0.4
    out = ctrl(s, z)
    for a, sl in enumerate(cell.slices):
        assert out.zdot[ctrl._zb(a) + sl.stop - sl.start] == pytest.approx(-0.4 / T, rel=1e-14)


def test_paper_detector(paper, near_state):
    """The paper's activation test: u_a != 0, |u_o + u_a| <= k_eps and u_a anti-parallel
    to qd; then u_eps = mu_eps Phi(pi/2) u_a/|u_a| (m = 2), orthogonal to u_a and qd."""
    cell = paper.cell
    mu_eps = 25.0
    gains = _with_gains(paper, mu_eps=mu_eps, k_eps=1e-6)
    s0 = cell.state(near_state, np.zeros(4))
    qd = -0.5 * s0.grad[0]  # each arm moves its point straight towards the other
    s = cell.state(near_state, qd)
    assert s.phidot[0] < 0
    u_a = controller(paper, "cooperative")(s).u_a
    # a goal that makes u_o = -u_a exactly (eq. 11 reading: u_o = -kp^2 e)
    kp2 = np.repeat([g.k_p**2 for g in gains], 2)
    goal = near_state - u_a / kp2
    ctrl = controller(paper, "cooperative", gains=gains, q_goal=goal, detector="paper")
    out = ctrl(s)
    np.testing.assert_array_equal(out.eps_amp, 1.0)
    for sl in cell.slices:
        ua = out.u_a[sl]
        rot = np.array([-ua[1], ua[0]]) / np.linalg.norm(ua)
        np.testing.assert_allclose(out.u_eps[sl], mu_eps * rot, rtol=1e-9, atol=1e-9)
        assert abs(out.u_eps[sl] @ qd[sl]) <= 1e-9 * mu_eps * np.linalg.norm(qd[sl])
    # the activation test fails when qd is not aligned with -u_a
    s_bad = cell.state(near_state, qd + np.array([0.3, -0.2, 0.1, 0.4]))
    np.testing.assert_array_equal(ctrl(s_bad).eps_amp, 0.0)
    # ... and when |u_o + u_a| > k_eps
    far = controller(paper, "cooperative", gains=gains, detector="paper")
    np.testing.assert_array_equal(far(s).eps_amp, 0.0)
    np.testing.assert_array_equal(far(s).u_eps, 0.0)


# --- construction and purity --------------------------------------------------------------

@pytest.mark.parametrize(
    "kw",
    [
        dict(kind="cbf-qp"),
        dict(kind="Cooperative"),
        dict(kind="cooperative", kp_reading="eq12"),
        dict(kind="cooperative", detector="magic"),
        dict(kind="cooperative", w_eps=-1.0),
        dict(kind="cooperative", w_eps=float("nan")),
        dict(kind="cooperative", q_goal=np.zeros(3)),
        dict(kind="cooperative", gains=(ArmGains(),)),
    ],
)
def test_bad_controller_input_raises(paper, kw):
    kw = dict(kw)
    kind = kw.pop("kind")
    with pytest.raises(InputError):
        controller(paper, kind, **kw)


def test_section5_reading(paper, near_state):
    ctrl = controller(paper, "none", kp_reading="section5")
    s = paper.cell.state(near_state, np.zeros(4))
    out = ctrl(s)
    np.testing.assert_allclose(out.u_o, -100.0 * (near_state - paper.q_goal), rtol=1e-14)
    assert out.V == pytest.approx(0.5 * 100.0 * float(np.sum((near_state - paper.q_goal) ** 2)),
                                  rel=1e-13)


@pytest.mark.parametrize("kind", KINDS)
def test_controller_output_depends_only_on_arguments(paper, near_state, kind):
    cell = paper.cell
    gains = _with_gains(paper, rho=2.0, mu_eps=30.0)
    ctrl = controller(paper, kind, gains=gains)
    rng = np.random.default_rng(5)
    s1 = cell.state(near_state, rng.uniform(-2, 2, 4))
    s2 = cell.state(near_state + 0.02, rng.uniform(-2, 2, 4))
    z = ctrl.initial_internal()
    z[2] = z[5] = 0.5
    z_copy = z.copy()
    q_copy = s1.q.copy()
    a = ctrl(s1, z)
    b = ctrl(s1, z)
    ctrl(s2, np.zeros_like(z))
    c = ctrl(s1, z)
    for f in dataclasses.fields(a):
        va, vb, vc = getattr(a, f.name), getattr(b, f.name), getattr(c, f.name)
        np.testing.assert_array_equal(va, vb, err_msg=f.name)
        np.testing.assert_array_equal(va, vc, err_msg=f.name)
    # the inputs are not modified
    np.testing.assert_array_equal(z, z_copy)
    np.testing.assert_array_equal(s1.q, q_copy)
    # and a different state does give a different answer
    assert not np.array_equal(ctrl(s2).u, a.u)


def test_perturbation_direction_inside_the_collision_set(mirror):
    """On a plant with contacts the arms can sit inside phi <= r, where V_a' = -inf.  The
    stall perturbation's direction is then the limit phi -> r+ (finite, and still
    orthogonal to qd); it used to be inf/inf = NaN."""
    cell = mirror.cell
    gains = tuple(dataclasses.replace(g, mu_eps=5.0) for g in mirror.controller.gains)
    ctrl = CooperativeController(cell=cell, kind="none", q_goal=mirror.q_goal, gains=gains)
    # the arms head-on, end effectors 0.05 m apart (r = 0.1)
    q = mirror.q0.copy()
    for _ in range(60):  # walk the start toward the goal until phi <= r / 2
        s = cell.state(q, np.zeros(cell.n_dof))
        if s.phi[0] <= 0.5 * cell.r[0]:
            break
        q = q + 0.02 * (mirror.q_goal - mirror.q0)
    qd = np.array([0.001, -0.002, 0.0015, 0.0005])
    s = cell.state(q, qd)
    assert s.phi[0] <= cell.r[0]
    z = ctrl.initial_internal()
    for a, sl in enumerate(cell.slices):
        z[ctrl._zb(a) + sl.stop - sl.start] = 2.0 * gains[a].stall_dwell  # amplitude 1
    out = ctrl(s, z)
    assert np.all(np.isfinite(out.u)) and np.all(out.eps_amp == 1.0)
    for sl in cell.slices:
        assert np.linalg.norm(out.u_eps[sl]) > 0
        assert abs(qd[sl] @ out.u_eps[sl]) <= 1e-12
