"""The controller contract: what every registered controller kind promises, checked on the
paper's planar two-arm cell and on a 3-D cell of two URDF arms (two Franka Pandas with
link capsules).  A new controller kind is tested by registering it (see
:func:`registered_kinds`); no test names a kind: the few facts that differ between kinds
are the tables below (``BUILD_OPTIONS``, ``KNOWN_REFUSALS``, and the sets ``CERTIFIED``,
``EXACT_AT_GOAL``, ``SLOW_KINDS`` taken from :mod:`coavoid.control.options`).

The contract, per kind and cell:

* the protocol :class:`coavoid.control.base.Controller`: its members exist; ``n_internal``,
  ``initial_internal``, ``goal_offsets``, ``supervise`` have the documented shapes;
  ``__call__`` returns a :class:`~coavoid.control.base.ControlOutput` of the documented
  shapes, finite at safe states, and depends only on its arguments; ``step`` returns
  ``tau = u + G(q)``;
* the certificate: for the closed-form kinds (``CLOSED_FORM_KINDS``) ``Vdot <= VDOT_TOL
  (1 + |V|)`` at safe states, also with the deadlock perturbation acting; the others
  report the tracking-only ``V = P(q) + 1/2 qd^T M qd`` and its exact rate
  ``qd^T (u - u_track)`` (the module texts of :mod:`coavoid.control.cbf_qp.controller` and
  :mod:`coavoid.control.mpc.controller`); for every kind ``Vdot`` is the time derivative
  of ``V`` along the closed loop, by central differences whose error shrinks as ``h^2``;
* the State the controllers read: pair rows ``dphi/dq`` against central differences of
  ``phi``, ``phidot = grad . qd``;
* at the goal, at rest, with no pair within R: ``u = 0``;
* refusal of bad input with :class:`~coavoid.errors.InputError` naming the field (gains
  out of range, wrong lengths of ``q``, ``q_dot``, ``q_goal``, ``z``), of a state inside
  a collision set by ``step`` (:class:`~coavoid.errors.CollisionSetError`) and of a
  step's non-finite torque or certificate (:class:`~coavoid.errors.NonFiniteTorqueError`).

A kind that refuses a cell must do so with an InputError whose message names the kind;
the refusals known today are listed in ``KNOWN_REFUSALS`` and every other pair of kind and
cell must build.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import coavoid
from coavoid.control import options, registry
from coavoid.control.base import Controller, ControlOutput
from coavoid.control.loop import VDOT_TOL, StepResult
from coavoid.errors import CoavoidError, InputError
from conftest import central_fd

# --------------------------------------------------------------------------- the kinds


def registered_kinds() -> tuple[str, ...]:
    """Every controller kind the suite checks: every kind registered in
    ``coavoid.control.registry``, so that a new controller is tested by registering it."""
    return tuple(registry.KINDS)


BUILD_OPTIONS: dict[str, dict[str, Any]] = {options.MPC_KIND: {"control_period": 0.01}}
"""Options a kind cannot be built without (mpc: the period of its plan, s)."""

CELLS: dict[str, str] = {"paper": "paper-dual-2dof", "pandas": "two-pandas-crossing"}
"""The two cells, by the built-in scenario that gives them: the paper's planar two-arm
example (end-effector pairs) and two URDF Pandas facing each other (59 capsule pairs)."""

KNOWN_REFUSALS: frozenset[tuple[str, str]] = frozenset({(options.MPC_KIND, "pandas")})
"""(kind, cell) pairs refused today, with an InputError: the MPC supports planar
end-effector cells only.  Every other pair must build."""

CERTIFIED = frozenset(options.CLOSED_FORM_KINDS)
"""Kinds with a Lyapunov certificate (``Vdot <= 0``); the others report a tracking-only V."""

EXACT_AT_GOAL = frozenset((*options.CLOSED_FORM_KINDS, options.CBF_QP_KIND))
"""Kinds whose ``u`` at the goal at rest is exactly 0 (closed form; the CBF-QP skips its
solver when every row is slack).  Others (optimisers) get ``GOAL_TORQUE_TOL``."""

GOAL_TORQUE_TOL = 1e-6
"""N m: the torque at the goal at rest of an optimisation-based kind (IPOPT's tolerance)."""

N_STATES = 8
"""Safe, engaged states per cell; the costly checks use the first few."""

SLOW_KINDS = frozenset({options.MPC_KIND})
"""Kinds that solve a nonlinear program per call: checked at fewer states."""

kinds = pytest.mark.parametrize("kind", registered_kinds())
cells = pytest.mark.parametrize("cell_name", list(CELLS))


# --------------------------------------------------------------------------- building


@cache
def setup_of(cell_name: str) -> Any:
    """The built-in scenario of ``cell_name`` (cell, gains, start and goal)."""
    return coavoid.from_scenario(CELLS[cell_name])


def build(kind: str, cell_name: str, **opts: Any) -> Any:
    """A fresh controller of ``kind`` for the cell, through the public builder, with the
    scenario's gains unless ``opts`` say otherwise."""
    s = setup_of(cell_name)
    kw: dict[str, Any] = {"q_goal": s.q_goal, "gains": s.controller.gains,
                          **BUILD_OPTIONS.get(kind, {}), **opts}
    return coavoid.make_controller(s.cell, kind, **kw)


def controller(kind: str, cell_name: str, **opts: Any) -> Any:
    """:func:`build`, skipping the test where the refusal is a known one (checked by
    :func:`test_a_refused_cell_is_refused_clearly`); any other refusal fails."""
    try:
        return build(kind, cell_name, **opts)
    except InputError as exc:
        if (kind, cell_name) in KNOWN_REFUSALS:
            pytest.skip(f"{kind} refuses the {cell_name} cell: {exc}")
        raise


@cache
def safe_states(cell_name: str) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``N_STATES`` states ``(q, qd)`` outside every collision set (``phi > 1.5 r``) with
    some pair engaged (``phi < 0.8 R``) and none within 1 cm of R (where the barrier's
    second derivative jumps): ``q`` on the line from the start to the goal plus 0.2 rad of
    noise, ``qd`` normal with 1 rad/s (fixed seed)."""
    s = setup_of(cell_name)
    c = s.cell
    rng = np.random.default_rng(20261216)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(10_000):
        q = s.q0 + rng.uniform() * (s.q_goal - s.q0) + rng.normal(0.0, 0.2, c.n_dof)
        phi = c.state(q, np.zeros(c.n_dof)).phi
        if np.all(phi > 1.5 * c.r) and np.any(phi < 0.8 * c.R) \
                and not np.any(np.abs(phi - c.R) < 0.01):
            out.append((q, rng.normal(0.0, 1.0, c.n_dof)))
            if len(out) == N_STATES:
                return tuple(out)
    raise AssertionError(f"found only {len(out)} safe engaged states of {cell_name}")


def evaluate(ctrl: Any, q: np.ndarray, qd: np.ndarray) -> tuple[Any, np.ndarray, ControlOutput]:
    """The State at ``(q, qd)``, the controller's initial states there, and its output."""
    state = ctrl.cell.state(q, qd)
    z = ctrl.initial_internal(qd)
    return state, z, ctrl(state, z)


def tracking_only(setup: Any, state: Any) -> tuple[float, np.ndarray]:
    """``(P(q) + 1/2 qd^T M qd, u_track)`` written out: eq. 11 reading, no saturation
    (``P_i = k_p^2/2 |q_i - q_goal,i|^2``, ``u_track = -dP/dq``)."""
    V = 0.5 * float(state.qd @ state.M @ state.qd)
    u_track = np.zeros(state.q.shape[0])
    for g, sl in zip(setup.controller.gains, setup.cell.slices, strict=True):
        assert g.mu_o == math.inf
        e = state.q[sl] - setup.q_goal[sl]
        V += 0.5 * g.k_p**2 * float(e @ e)
        u_track[sl] = -(g.k_p**2) * e
    return V, u_track


# --------------------------------------------------------------------------- refused cells


def test_the_suite_covers_every_kind() -> None:
    assert set(registered_kinds()) >= set(options.CONTROLLER_KINDS)
    assert len(set(registered_kinds())) == len(registered_kinds())


@kinds
@cells
def test_a_refused_cell_is_refused_clearly(kind: str, cell_name: str) -> None:
    """Every kind builds on every cell, except the known refusals, which raise an
    InputError (not a crash) of one line that names the kind."""
    if (kind, cell_name) in KNOWN_REFUSALS:
        with pytest.raises(InputError) as exc:
            build(kind, cell_name)
        msg = str(exc.value)
        assert kind in msg and "\n" not in msg, msg
    else:
        ctrl = build(kind, cell_name)
        assert ctrl.cell is setup_of(cell_name).cell


# --------------------------------------------------------------------------- the protocol


def protocol_members() -> set[str]:
    """The attributes and methods of :class:`coavoid.control.base.Controller`."""
    names = set(Controller.__annotations__)
    names |= {n for n, v in vars(Controller).items()
              if not n.startswith("_") and (callable(v) or isinstance(v, property))}
    return names | {"__call__"}


def test_protocol_members_are_the_documented_ones() -> None:
    assert protocol_members() >= {"cell", "kind", "q_goal", "gains", "detour_step",
                                  "n_internal", "initial_internal", "goal_offsets",
                                  "supervise", "__call__"}


@kinds
@cells
def test_protocol_members_and_internal_states(kind: str, cell_name: str) -> None:
    ctrl = controller(kind, cell_name)
    s = setup_of(cell_name)
    c = s.cell
    missing = sorted(n for n in protocol_members() if not hasattr(ctrl, n))
    assert not missing, f"{kind} lacks {missing}"
    assert ctrl.kind == kind
    assert ctrl.cell is c
    np.testing.assert_array_equal(ctrl.q_goal, s.q_goal)
    assert ctrl.q_goal.shape == (c.n_dof,)
    assert len(ctrl.gains) == c.n_arms
    assert all(isinstance(g, coavoid.ArmGains) for g in ctrl.gains)
    assert ctrl.detour_step >= 0.0
    n = ctrl.n_internal
    assert isinstance(n, int) and n >= 0
    for z in (ctrl.initial_internal(), ctrl.initial_internal(s.qd0),
              ctrl.initial_internal(np.ones(c.n_dof))):
        assert z.shape == (n,) and np.all(np.isfinite(z))
        # no goal has moved at the start
        offsets = ctrl.goal_offsets(z)
        assert offsets.shape == (c.n_dof,)
        np.testing.assert_array_equal(offsets, 0.0)


@kinds
@cells
def test_output_shapes_finite_at_safe_states(kind: str, cell_name: str) -> None:
    ctrl = controller(kind, cell_name)
    c = ctrl.cell
    n, p = c.n_dof, c.n_pairs
    for q, qd in safe_states(cell_name)[:3]:
        state, z, out = evaluate(ctrl, q, qd)
        assert isinstance(out, ControlOutput)
        for name in ("u", "u_o", "u_a", "u_d", "u_eps"):
            arr = getattr(out, name)
            assert arr.shape == (n,), (name, arr.shape)
            assert np.all(np.isfinite(arr)), (name, arr)
        for name in ("W", "Va", "dVa"):
            arr = getattr(out, name)
            assert arr.shape == (p,), (name, arr.shape)
            assert np.all(np.isfinite(arr)), (name, arr)
        assert out.zdot.shape == (ctrl.n_internal,) and np.all(np.isfinite(out.zdot))
        assert out.eps_amp.shape == (c.n_arms,) and np.all(np.isfinite(out.eps_amp))
        assert math.isfinite(out.V) and math.isfinite(out.Vdot)
        assert out.V >= 0.0
        assert isinstance(out.feasible, bool | np.bool_) and out.feasible, out.info
        assert isinstance(out.info, str)
        # the supervisor returns states of the same layout and a list of labels
        z_new, events = ctrl.supervise(0.0, state, out, z)
        assert np.asarray(z_new).shape == (ctrl.n_internal,)
        assert isinstance(events, list) and all(isinstance(e, str) for e in events)


@kinds
@cells
def test_output_depends_only_on_the_arguments(kind: str, cell_name: str) -> None:
    """Evaluating elsewhere in between (solver workspaces, warm starts, counters) does not
    change the output at a state."""
    ctrl = controller(kind, cell_name)
    (qa, qda), (qb, qdb) = safe_states(cell_name)[:2]
    first = evaluate(ctrl, qa, qda)[2]
    evaluate(ctrl, qb, qdb)
    again = evaluate(ctrl, qa, qda)[2]
    for name in ("u", "u_o", "u_a", "W", "Va", "dVa", "zdot"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name), err_msg=name)
    assert (again.V, again.Vdot, again.feasible) == (first.V, first.Vdot, first.feasible)


@kinds
@cells
def test_step_sends_u_plus_gravity(kind: str, cell_name: str) -> None:
    """``step`` returns ``tau = u + G(q)`` with G of the cell's State, and its first call
    after a reset evaluates the law at ``initial_internal(qd)``, like a direct call."""
    ctrl = controller(kind, cell_name)
    c = ctrl.cell
    q, qd = safe_states(cell_name)[0]
    ctrl.reset()
    res = ctrl.step(q, qd, dt=1e-3)
    assert isinstance(res, StepResult)
    G = c.state(q, qd).G
    assert np.any(G != 0.0)  # both cells have gravity
    np.testing.assert_array_equal(res.G, G)
    np.testing.assert_array_equal(res.tau, res.u + G)
    assert res.tau.shape == (c.n_dof,) and np.all(np.isfinite(res.tau))
    assert res.safe and res.t == 0.0
    assert res.V == res.output.V and res.Vdot == res.output.Vdot
    # the same as evaluating the controller directly from its initial states
    _, _, out = evaluate(ctrl, q, qd)
    np.testing.assert_allclose(res.u, out.u, rtol=1e-12, atol=1e-12)
    # a second step keeps the relation
    res2 = ctrl.step(q + 1e-3 * qd, qd, dt=1e-3)
    np.testing.assert_array_equal(res2.tau, res2.u + c.state(q + 1e-3 * qd, qd).G)
    assert res2.t == pytest.approx(1e-3, rel=1e-15)


# --------------------------------------------------------------------------- the certificate


def check_reported_v(kind: str, cell_name: str, state: Any, out: ControlOutput) -> None:
    """Certified kinds: ``Vdot <= VDOT_TOL (1 + |V|)``.  The others: the documented
    tracking-only V and its exact rate along the plant."""
    if kind in CERTIFIED:
        assert out.Vdot <= VDOT_TOL * (1.0 + abs(out.V)), (out.V, out.Vdot)
        return
    V, u_track = tracking_only(setup_of(cell_name), state)
    assert out.V == pytest.approx(V, rel=1e-12, abs=1e-12)
    Vdot = float(state.qd @ (out.u - u_track))
    scale = float(np.abs(state.qd) @ (np.abs(out.u) + np.abs(u_track)))
    assert out.Vdot == pytest.approx(Vdot, rel=1e-12, abs=1e-12 * scale)


@kinds
@cells
def test_certificate_at_random_safe_states(kind: str, cell_name: str) -> None:
    ctrl = controller(kind, cell_name)
    states = safe_states(cell_name)
    for q, qd in states[:2] if kind in SLOW_KINDS else states:
        state, _, out = evaluate(ctrl, q, qd)
        check_reported_v(kind, cell_name, state, out)


@kinds
@cells
@settings(max_examples=12, deadline=None, derandomize=True)
@given(data=st.data())
def test_certificate_at_any_speed(kind: str, cell_name: str, data: st.DataObject) -> None:
    """As above, at the safe configurations with joint speeds drawn by Hypothesis (zero,
    subnormal, up to 20 rad/s, any direction)."""
    ctrl = controller(kind, cell_name)
    c = ctrl.cell
    q, _ = data.draw(st.sampled_from(safe_states(cell_name)[:4]), label="state")
    qd = np.array(data.draw(st.lists(st.floats(-20.0, 20.0, allow_nan=False), min_size=c.n_dof,
                                     max_size=c.n_dof), label="qd"))
    state, _, out = evaluate(ctrl, q, qd)
    assert math.isfinite(out.V) and math.isfinite(out.Vdot)
    check_reported_v(kind, cell_name, state, out)


@kinds
def test_certificate_with_the_deadlock_perturbation_on(kind: str) -> None:
    """The two Pandas' gains switch the perturbation on (``mu_eps = 10``): ``step`` held
    at an engaged state with a slow joint speed (below ``stall_speed``) for 0.6 s charges
    the stall detector.  The certificate still holds at every step (the perturbation is
    workless, ``qd^T u_eps = 0`` to round-off: what ``VDOT_TOL`` allows), and for the
    closed-form kinds the perturbation did act."""
    ctrl = controller(kind, "pandas")
    s = setup_of("pandas")
    assert all(g.mu_eps > 0 for g in s.controller.gains)
    q, qd = safe_states("pandas")[0]
    qd = 0.5 * min(g.stall_speed for g in s.controller.gains) * qd / np.linalg.norm(qd)
    ctrl.reset()
    amp = 0.0
    for _ in range(600):
        res = ctrl.step(q, qd, dt=1e-3)
        check_reported_v(kind, "pandas", res.state, res.output)
        assert res.vdot_ok or kind not in CERTIFIED
        amp = max(amp, float(np.max(res.eps_amp)))
        if kind in CERTIFIED:
            assert abs(float(qd @ res.u_eps)) <= 1e-12 * (1.0 + np.linalg.norm(res.u_eps))
    if kind in CERTIFIED:
        assert amp > 0.0


def v_along_flow(ctrl: Any, q: np.ndarray, qd: np.ndarray, z: np.ndarray, xdot: np.ndarray,
                 zdot: np.ndarray, h: float) -> float:
    """Central difference ``(V(x + h xdot) - V(x - h xdot)) / 2h``, ``x = (q, qd, z)``."""
    n = q.shape[0]
    vs = []
    for sign in (1.0, -1.0):
        x = np.concatenate([q, qd]) + sign * h * xdot
        vs.append(ctrl(ctrl.cell.state(x[:n], x[n:]), z + sign * h * zdot).V)
    return (vs[0] - vs[1]) / (2.0 * h)


@kinds
@cells
def test_vdot_is_the_derivative_of_v_along_the_closed_loop(kind: str, cell_name: str) -> None:
    """The reported ``Vdot`` against central differences of the reported ``V`` along the
    closed-loop flow ``xdot = (qd, M^-1 (u - h), zdot)`` (gravity compensated: the plant
    gets ``u + G``): the error is ``O(h^2)``, so it falls by 4 each time ``h`` halves
    (until round-off, ``1e3 eps |V| / h``).  A wrong ``Vdot`` would leave the error at a
    plateau (ratios near 1)."""
    ctrl = controller(kind, cell_name)
    n_states = 2 if kind in SLOW_KINDS else 3
    hs = [1e-3 / 2**i for i in range(4)]
    for q, qd in safe_states(cell_name)[:n_states]:
        state, z, out = evaluate(ctrl, q, qd)
        qdd = np.linalg.solve(state.M, out.u - state.h)
        xdot = np.concatenate([qd, qdd])
        fd = [v_along_flow(ctrl, q, qd, z, xdot, out.zdot, h) for h in hs]
        err = [abs(f - out.Vdot) for f in fd]
        floor = [1e3 * np.finfo(float).eps * abs(out.V) / h for h in hs]
        ratios = [err[i] / err[i + 1] for i in range(len(hs) - 1) if err[i + 1] > floor[i + 1]]
        assert all(3.5 < r < 4.5 for r in ratios), (err, ratios)
        rich = abs((4.0 * fd[-1] - fd[-2]) / 3.0 - out.Vdot)
        # and the Richardson extrapolation of the last two removes the h^2 term: what
        # remains is the O(h^4) term, far below it
        assert rich <= 1e-3 * err[-1] + floor[-1], (err, rich)


# --------------------------------------------------------------------------- the State


@cells
def test_pair_rows_are_the_derivatives_of_phi(cell_name: str) -> None:
    """``grad[k] = dphi_k/dq`` against central differences of ``phi`` (pairs within R,
    where the rows are exact; culled pairs keep a lower bound and zero rows), and
    ``phidot = grad . qd``."""
    c = setup_of(cell_name).cell
    checked = 0
    for q, qd in safe_states(cell_name)[:3]:
        state = c.state(q, qd)
        near = state.phi < c.R - 1e-3
        fd = central_fd(lambda x: c.state(x, np.zeros(c.n_dof)).phi, q, 1e-6)
        np.testing.assert_allclose(state.grad[near], fd[near], rtol=0, atol=1e-7)
        np.testing.assert_allclose(state.phidot, state.grad @ qd, rtol=1e-12,
                                   atol=1e-12 * float(np.max(np.abs(state.grad)) + 1))
        # phidot does not depend on anything but the rows and qd
        np.testing.assert_array_equal(c.state(q, 2.0 * qd).phidot[near],
                                      2.0 * state.phidot[near])
        checked += int(near.sum())
    assert checked >= 3


# --------------------------------------------------------------------------- at the goal


@kinds
@cells
def test_at_the_goal_at_rest_the_torque_is_zero(kind: str, cell_name: str) -> None:
    ctrl = controller(kind, cell_name)
    s = setup_of(cell_name)
    c = s.cell
    zero = np.zeros(c.n_dof)
    state, _, out = evaluate(ctrl, s.q_goal, zero)
    assert np.all(state.phi > c.R), "the goals must lie outside R for this check"
    tol = 0.0 if kind in EXACT_AT_GOAL else GOAL_TORQUE_TOL
    assert np.max(np.abs(out.u)) <= tol, out.u
    assert out.V == 0.0 and out.Vdot == 0.0
    ctrl.reset()
    res = ctrl.step(s.q_goal, zero, dt=1e-3)
    np.testing.assert_allclose(res.tau, state.G, rtol=0, atol=tol)


# --------------------------------------------------------------------------- refusals


@kinds
@cells
def test_wrong_lengths_are_refused(kind: str, cell_name: str) -> None:
    ctrl = controller(kind, cell_name)
    s = setup_of(cell_name)
    n = s.cell.n_dof
    with pytest.raises(InputError, match=rf"^q: expected {n} stacked joint values"):
        ctrl.step(s.q0[:-1], s.qd0, dt=1e-3)
    with pytest.raises(InputError, match=rf"^q_dot: expected {n} stacked joint values"):
        ctrl.step(s.q0, np.zeros(n + 1), dt=1e-3)
    with pytest.raises(InputError, match=r"^q_goal: expected"):
        build(kind, cell_name, q_goal=s.q_goal[:-1])
    # a State of another cell
    other = setup_of(next(name for name in CELLS if name != cell_name))
    with pytest.raises(InputError, match=r"^state(/z)? do(es)? not fit this controller's cell"):
        ctrl(other.cell.state(other.q0, other.qd0), ctrl.initial_internal())


@kinds
@cells
@pytest.mark.parametrize("where", ["q", "q_dot"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_joint_values_are_refused_by_step(kind: str, cell_name: str, where: str,
                                                     bad: float) -> None:
    ctrl = controller(kind, cell_name)
    s = setup_of(cell_name)
    q, qd = s.q0.copy(), np.zeros(s.cell.n_dof)
    (q if where == "q" else qd)[1] = bad
    with pytest.raises(InputError, match=rf"^{where}: values must be finite"):
        ctrl.step(q, qd, dt=1e-3)


@kinds
def test_non_finite_goal_and_dt_are_refused(kind: str) -> None:
    s = setup_of("paper")
    goal = s.q_goal.copy()
    goal[0] = math.nan
    with pytest.raises(InputError, match=r"^q_goal: .*finite"):
        build(kind, "paper", q_goal=goal)
    ctrl = controller(kind, "paper")
    for dt in (0.0, -1e-3, math.nan, math.inf):
        with pytest.raises(InputError, match=r"^dt must be finite and > 0"):
            ctrl.step(s.q0, s.qd0, dt=dt)
    with pytest.raises(InputError, match=r"^dt: expected a number"):
        ctrl.step(s.q0, s.qd0, dt="fast")


@kinds
def test_a_non_finite_state_is_left_to_the_simulator(kind: str) -> None:
    """``__call__`` on a non-finite State does not raise (the simulator ends such a run
    as ``diverged``); its V is not finite: the certificate is undefined there."""
    ctrl = controller(kind, "paper")
    s = setup_of("paper")
    q = s.q0.copy()
    q[0] = math.nan
    out = ctrl(s.cell.state(q, np.zeros(s.cell.n_dof)), ctrl.initial_internal())
    assert out.u.shape == (s.cell.n_dof,)
    assert not math.isfinite(out.V)


@kinds
def test_an_unknown_option_is_refused_by_name(kind: str) -> None:
    with pytest.raises(InputError, match=r"unknown option\(s\) no_such_option for controller"
                       ) as exc:
        build(kind, "paper", no_such_option=1.0)
    assert repr(kind) in str(exc.value)
    assert "valid:" in str(exc.value)


@pytest.mark.parametrize("kind", ["magic", "Cooperative", "", "cbf_qp"])
def test_an_unknown_kind_is_refused_by_name(kind: str) -> None:
    with pytest.raises(InputError, match=r"^unknown controller kind") as exc:
        build(kind, "paper")
    msg = str(exc.value)
    assert repr(kind) in msg
    assert all(k in msg for k in registered_kinds())


@kinds
@pytest.mark.parametrize("gain", [{"k_p": math.nan}, {"k_v": -1.0}, {"mu_eps": -1.0}],
                         ids=["k_p=nan", "k_v<0", "mu_eps<0"])
def test_bad_gain_values_are_refused(kind: str, gain: dict[str, float]) -> None:
    """NaN or negative gains (NaN or energy-injecting torques would follow) are refused
    when the controller is built (issue 13 item 6)."""
    name = next(iter(gain))
    try:
        build(kind, "paper", gains=None, **gain)
    except InputError as exc:
        assert name in str(exc)
        return
    raise AssertionError(f"{kind} accepted {gain}")


@cache
def colliding_state() -> np.ndarray:
    """A configuration of the paper cell with the tips inside the collision set: near the
    line from the start to the goal, where the tips of the swapping arms meet."""
    s = setup_of("paper")
    c = s.cell
    q = s.q0 + 0.5 * (s.q_goal - s.q0)
    rng = np.random.default_rng(3)
    while c.state(q, np.zeros(c.n_dof)).phi[0] >= c.r[0]:
        q = s.q0 + rng.uniform() * (s.q_goal - s.q0) + rng.normal(0.0, 0.2, c.n_dof)
    return q


def step_or_refusal(ctrl: Any, q: np.ndarray, qd: np.ndarray) -> StepResult | None:
    """``ctrl.step(q, qd)``, or ``None`` where it raises a CoavoidError (a refusal)."""
    try:
        return ctrl.step(q, qd, dt=1e-3)
    except CoavoidError:
        return None


@kinds
def test_step_inside_the_collision_set_raises(kind: str) -> None:
    """Issue 13 item 6: it returned +-inf torques or NaN Vdot with only ``safe=False``."""
    c = setup_of("paper").cell
    res = step_or_refusal(controller(kind, "paper"), colliding_state(), np.ones(c.n_dof))
    assert res is None, f"{kind}: step inside the collision set did not raise"


@kinds
def test_a_huge_finite_q_gives_finite_values_or_is_refused(kind: str) -> None:
    """Issue 13 items 3 and 6: a finite but huge q gave V = inf (cbf-qp: NaN torques with
    feasible=True)."""
    s = setup_of("paper")
    q = s.q0.copy()
    q[0] = 1e300
    res = step_or_refusal(controller(kind, "paper"), q, np.zeros(s.cell.n_dof))
    assert res is None or (np.all(np.isfinite(res.tau)) and math.isfinite(res.V)), res


@kinds
@cells
def test_a_wrong_length_z_is_refused(kind: str, cell_name: str) -> None:
    """Every kind refuses controller states of another length (the CBF-QP and the MPC,
    which have none, ignored them before issue 13 item 6); ``None`` means the initial ones."""
    ctrl = controller(kind, cell_name)
    s = setup_of(cell_name)
    state = s.cell.state(*safe_states(cell_name)[0])
    n = ctrl.n_internal
    for z in (np.zeros(n + 1), np.zeros((1, n)), *([np.zeros(n - 1)] if n else [])):
        with pytest.raises(InputError, match=r"^state/z do not fit this controller's cell") \
                as exc:
            ctrl(state, z)
        assert f"{n} controller states" in str(exc.value) and "\n" not in str(exc.value)
    if kind not in SLOW_KINDS:
        np.testing.assert_array_equal(ctrl(state, None).u, ctrl(state, np.zeros(n)).u)


def instrument(ctrl: Any, change: Any) -> list[int]:
    """Make ``ctrl``'s ``__call__`` pass its output through ``change`` and count the calls
    (the instance gets a subclass of its own class: special methods are looked up on the
    type)."""
    base = type(ctrl)
    calls: list[int] = []

    def call(self: Any, state: Any, z: Any = None, **kw: Any) -> ControlOutput:
        calls.append(1)
        return change(base.__call__(self, state, z, **kw))

    ctrl.__class__ = type(f"Instrumented{base.__name__}", (base,), {"__call__": call})
    return calls




@kinds
def test_collision_set_error_names_the_pair_and_changes_nothing(kind: str) -> None:
    """The refusal inside the collision set is a :class:`CollisionSetError` (an
    InputError) with the pair, its distance and radius; the law is not evaluated and the
    loop (clock, states) is as before the call."""
    ctrl = controller(kind, "paper")
    s = setup_of("paper")
    c = s.cell
    q_in = colliding_state()
    calls = instrument(ctrl, lambda out: out)
    ctrl.reset()
    ctrl.step(s.q0, s.qd0, dt=1e-3)
    z_before = ctrl.internal
    with pytest.raises(coavoid.CollisionSetError) as exc:
        ctrl.step(q_in, np.ones(c.n_dof), dt=1e-3)
    err = exc.value
    assert isinstance(err, InputError)
    phi = c.state(q_in, np.zeros(c.n_dof)).phi
    assert (err.pair, err.pair_index) == (c.pair_names()[0], 0)
    assert err.distance == phi[0] and err.r == c.r[0]
    msg = str(err)
    assert msg.startswith("q: inside the collision set of pair " + c.pair_names()[0])
    assert f"{phi[0]:.6g}" in msg and "\n" not in msg
    assert len(calls) == 1, "the law was evaluated inside the collision set"
    np.testing.assert_array_equal(ctrl.internal, z_before)
    res = ctrl.step(s.q0, s.qd0, dt=1e-3)
    assert res.t == pytest.approx(1e-3, rel=1e-15) and res.safe


@kinds
@pytest.mark.parametrize("what", ["tau", "tau=-inf", "V", "Vdot"])
@pytest.mark.filterwarnings("ignore:invalid value encountered in dot:RuntimeWarning")
def test_a_non_finite_torque_or_certificate_is_never_returned(kind: str, what: str) -> None:
    """Whatever the controller computes, ``step`` never returns a non-finite ``tau``,
    ``V`` or ``Vdot``: it raises :class:`NonFiniteTorqueError` naming the kind and the
    quantity, and the loop is as before the call."""
    ctrl = controller(kind, "paper")
    s = setup_of("paper")
    bad = {"tau": lambda o: dataclasses.replace(o, u=np.where(np.arange(o.u.size) == 2,
                                                              math.nan, o.u)),
           "tau=-inf": lambda o: dataclasses.replace(o, u=np.where(np.arange(o.u.size) == 2,
                                                                   -math.inf, o.u)),
           "V": lambda o: dataclasses.replace(o, V=math.inf),
           "Vdot": lambda o: dataclasses.replace(o, Vdot=math.nan)}[what]
    ctrl.reset()
    ctrl.step(s.q0, s.qd0, dt=1e-3)
    z_before = ctrl.internal
    instrument(ctrl, bad)
    with pytest.raises(coavoid.NonFiniteTorqueError) as exc:
        ctrl.step(s.q0, s.qd0, dt=1e-3)
    err = exc.value
    assert isinstance(err, CoavoidError) and not isinstance(err, InputError)
    assert (err.kind, err.quantity) == (kind, what.split("=")[0])
    msg = str(err)
    assert msg.startswith(f"{kind}: ") and "\n" not in msg
    if what.startswith("tau"):
        assert f"joints 2: {'-inf' if '=' in what else 'nan'}" in msg
    np.testing.assert_array_equal(ctrl.internal, z_before)


@kinds
def test_huge_but_finite_torques_are_returned(kind: str) -> None:
    """Huge values are no refusal while they are finite (even where their sum would
    overflow): ``step`` refuses what is not finite, nothing else."""
    ctrl = controller(kind, "paper")
    s = setup_of("paper")
    instrument(ctrl, lambda o: dataclasses.replace(o, u=np.full(o.u.size, 1e308), V=1e308))
    ctrl.reset()
    res = ctrl.step(s.q0, s.qd0, dt=1e-3)
    assert np.all(np.isfinite(res.tau)) and res.V == 1e308
    assert np.all(res.tau > 1e307)


@kinds
def test_the_huge_q_refusal_says_what_is_not_finite(kind: str) -> None:
    """At q = 1e300 rad the tracking potential overflows: ``V`` (or, for the CBF-QP, which
    finds no torque there, ``tau``) is what the refusal names."""
    s = setup_of("paper")
    q = s.q0.copy()
    q[0] = 1e300
    with pytest.raises(coavoid.NonFiniteTorqueError) as exc:
        controller(kind, "paper").step(q, np.zeros(s.cell.n_dof), dt=1e-3)
    assert exc.value.quantity == ("tau" if kind == options.CBF_QP_KIND else "V"), str(exc.value)
