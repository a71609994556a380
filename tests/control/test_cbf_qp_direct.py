"""The CBF-QP filter at its best (coavoid.control.cbf_qp.direct and .curvature): the exact
curvature of capsule pairs on compiled chains against the central difference, and the
compiled assembly with DAQP's C entry against the reference path (problem, then
``daqp.solve``), on engaged states of the paper example and of two Pandas, feasible and
infeasible."""

from __future__ import annotations

import numpy as np
import pytest

from coavoid.control.cbf_qp.controller import CbfQpController
from coavoid.control.cbf_qp.direct import CURV_CHAIN, CURV_PLANAR
from coavoid.model.cell import State
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.simulate import simulate


def make(setup: Setup, **kw: object) -> CbfQpController:
    return CbfQpController(cell=setup.cell, q_goal=setup.q_goal, gains=setup.controller.gains,
                           **kw)  # type: ignore[arg-type]


def reference(setup: Setup, **kw: object) -> CbfQpController:
    ctrl = make(setup, **kw)
    ctrl._direct = None  # the reference path: problem(), then daqp.solve
    return ctrl


@pytest.fixture(scope="module")
def paper() -> Setup:
    return build(load_scenario("paper-dual-2dof"))


@pytest.fixture(scope="module")
def pandas() -> Setup:
    return build(load_scenario("two-pandas-crossing"))


def engaged(setup: Setup, margin: float, duration: float, every: int) -> list[State]:
    """States of a filter run where its correction is active."""
    res = simulate(setup.cell, make(setup, margin=margin), setup.q0, setup.qd0,
                   duration=duration, dt=1e-3)
    assert res.status == "ok", res.message
    active = np.nonzero(np.any(res.u_a != 0.0, axis=1))[0]
    assert active.size > 20
    return [setup.cell.state(res.q[k], res.qd[k]) for k in active[::every]]


@pytest.fixture(scope="module")
def paper_states(paper: Setup) -> list[State]:
    return engaged(paper, 0.0, 0.3, 3)


@pytest.fixture(scope="module")
def panda_states(pandas: Setup) -> list[State]:
    return engaged(pandas, 1e-3, 0.5, 15)


def test_the_direct_entry_is_checked_and_used(paper: Setup, pandas: Setup) -> None:
    a, b = make(paper), make(pandas)
    assert a._direct is not None and a._direct.ok and a._curv_mode == CURV_PLANAR
    assert b._direct is not None and b._direct.ok and b._curv_mode == CURV_CHAIN
    assert make(paper, qp_solver="osqp")._direct is None


def test_chain_curvature_equals_the_central_difference(pandas: Setup, panda_states) -> None:
    exact, central = make(pandas, margin=1e-3), make(pandas, margin=1e-3, curvature="central")
    rng = np.random.default_rng(5)
    n = 0
    for st0 in panda_states:
        for qd in (st0.qd, rng.normal(0, 1.0, pandas.cell.n_dof)):
            st = pandas.cell.state(st0.q, qd)
            rows = np.nonzero(st.phi < pandas.cell.R)[0]
            a, c = exact.curvature_terms(st, rows), central.curvature_terms(st, rows)
            # the difference's own error is ~1e-10 relative; allow for its rounding at small
            # curvatures
            np.testing.assert_allclose(a, c, rtol=1e-6, atol=1e-6 * (1.0 + np.abs(c).max()))
            n += rows.size
    assert n > 100
    st = pandas.cell.state(panda_states[0].q, np.zeros(pandas.cell.n_dof))
    rows = np.nonzero(st.phi < pandas.cell.R)[0]
    assert np.all(exact.curvature_terms(st, rows) == 0.0)


def same(a, b, rtol: float) -> None:
    assert a.feasible == b.feasible and a.info == b.info
    scale = float(np.abs(b.u).max())
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(a.u_a, b.u_a, rtol=0, atol=rtol * scale)
    np.testing.assert_array_equal(a.u_o, b.u_o)
    np.testing.assert_array_equal(a.Va, b.Va)
    assert a.V == b.V
    np.testing.assert_allclose(a.Vdot, b.Vdot, rtol=rtol, atol=rtol * abs(b.V))


@pytest.mark.parametrize("kw", [{}, {"weight": "inverse-inertia"}, {"torque_limit": 60.0}])
def test_direct_step_equals_the_reference(kw: dict, paper: Setup, pandas: Setup, paper_states,
                                          panda_states) -> None:
    d = np.linspace(-1.0, 1.0, pandas.cell.n_dof)
    solved = 0
    for setup, states, extra in ((paper, paper_states, {}), (pandas, panda_states,
                                                            {"margin": 1e-3})):
        fast = make(setup, **kw, **extra)
        central = {"curvature": "central"} if setup is pandas else {}
        ref = reference(setup, **kw, **extra, **central)
        for st in states:
            a, b = fast(st), ref(st)
            same(a, b, 1e-6)
            solved += "optimal" in b.info
        dd = d[:setup.cell.n_dof]
        same(fast(states[0], d=dd), ref(states[0], d=dd), 1e-6)
        assert fast.stats == ref.stats
    assert solved > 20


def test_direct_step_reports_infeasible_as_before(paper: Setup) -> None:
    """Tips sent towards each other at 3 m/s with 20 N m: no torque keeps the barrier."""
    cell = paper.cell
    g = cell.state(paper.q0, np.zeros(4)).grad[0]
    qd0 = -3.0 * g / np.linalg.norm(g)
    fast = make(paper, torque_limit=20.0)
    res = simulate(cell, fast, paper.q0, qd0, duration=1.0, dt=1e-3)
    assert res.status == "infeasible" and "daqp: infeasible" in res.message
    ref = reference(paper, torque_limit=20.0)
    st = cell.state(res.q[-1], res.qd[-1])
    a, b = fast(st), ref(st)
    assert not a.feasible and not b.feasible and a.info == b.info
    np.testing.assert_array_equal(a.u, b.u)
