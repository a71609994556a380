"""The compiled ``CooperativeController.step`` against the reference path (issue 14 item 2).

Two controllers of the same setup, one with ``fast_step=False`` (the reference of
:class:`~coavoid.control.loop.StepLoop`), are driven through the same sequence of calls:
engaged states with changing velocities, stall timers short enough that the detour
supervisor switches goals within a few steps, and in between the refusals (a state inside
a collision set, NaN input, a huge q, dt = 0, a wrong length).  At every call both must
return the same tau, V, Vdot, events and the other fields (to 1e-12), or raise the same
error with the same message, and keep the same loop state.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from functools import cache
from typing import Any

import numpy as np
import pytest

import coavoid
from coavoid.control.cooperative.fast_step import LiveStepResult, supports
from coavoid.control.loop import StepResult
from coavoid.control.options import CLOSED_FORM_KINDS
from coavoid.errors import CoavoidError, InputError

TOL = 1e-12
ARRAYS = ("tau", "u", "G", "phi", "W", "u_a", "u_eps", "eps_amp")
SCALARS = ("t", "V", "Vdot", "vdot_ok", "phi_min", "r", "safe", "pair", "pair_index",
           "events", "feasible", "info")


@cache
def setup_of(name: str) -> Any:
    """The built-in scenario ``name`` (built once)."""
    return coavoid.from_scenario(name)


def engaged_state(setup: Any) -> np.ndarray:
    """A configuration on the way from the start to the goal with some pair inside R
    (avoidance acting) and none inside its collision set."""
    c = setup.cell
    for s in np.linspace(0.0, 1.0, 201):
        q = setup.q0 + s * (setup.q_goal - setup.q0)
        phi = c.distances(q)
        if np.any(phi < c.R) and np.all(phi > c.r + 0.02):
            return q
    raise AssertionError("no engaged state on the line from q0 to the goal")


def colliding_state(setup: Any) -> np.ndarray:
    """A configuration on that line with some pair inside its collision set."""
    c = setup.cell
    for s in np.linspace(0.0, 1.0, 401):
        q = setup.q0 + s * (setup.q_goal - setup.q0)
        if np.any(c.distances(q) <= c.r):
            return q
    raise AssertionError("no colliding state on the line from q0 to the goal")


def pair_of(setup: Any, kind: str, **options: Any) -> tuple[Any, Any]:
    """The fast and the reference controller of ``setup``, with stall timers of a few
    milliseconds and short detours (so that goals switch within a few steps)."""
    base = setup.controller
    gains = tuple(dataclasses.replace(g, stall_dwell=2e-3, stall_speed=50.0, stall_error=1e-3,
                                      mu_eps=max(g.mu_eps, 5.0)) for g in base.gains)
    fast = dataclasses.replace(base, kind=kind, gains=gains, detour_timeout=0.006,
                               **options)
    ref = dataclasses.replace(fast, fast_step=False)
    return fast, ref


def outcome(ctrl: Any, q: Any, qd: Any, dt: Any) -> tuple[str, Any]:
    """``("ok", result)`` or ``(error type name, message)``."""
    try:
        return "ok", ctrl.step(q, qd, dt=dt)
    except CoavoidError as exc:
        return type(exc).__name__, str(exc)


def assert_same(fast: Any, ref: Any, q: Any, qd: Any, dt: Any) -> str:
    """One call on both; the same result or the same error, and the same loop state."""
    kind_f, a = outcome(fast, q, qd, dt)
    kind_r, b = outcome(ref, q, qd, dt)
    assert kind_f == kind_r, (a, b)
    if kind_f != "ok":
        assert a == b
    else:
        assert isinstance(a, LiveStepResult) and type(b) is StepResult
        for name in ARRAYS:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=TOL, atol=TOL,
                                       err_msg=name)
        for name in SCALARS:
            x, y = getattr(a, name), getattr(b, name)
            if isinstance(y, float):
                assert x == pytest.approx(y, rel=TOL, abs=TOL, nan_ok=True), name
            else:
                assert x == y, name
        for name in ("q", "qd", "M", "h", "G", "phi", "grad", "phidot", "tangent", "witness"):
            np.testing.assert_allclose(getattr(a.state, name), getattr(b.state, name),
                                       rtol=TOL, atol=TOL, err_msg=name)
        for name in ("u_o", "u_d", "Va", "dVa", "zdot"):
            np.testing.assert_allclose(getattr(a.output, name), getattr(b.output, name),
                                       rtol=TOL, atol=TOL, err_msg=name)
        assert a.output.V == b.output.V and a.output.Vdot == b.output.Vdot
    zf, zr = fast.internal, ref.internal
    assert (zf is None) == (zr is None)
    if zf is not None:
        np.testing.assert_allclose(zf, zr, rtol=TOL, atol=TOL)
    return kind_f if kind_f != "ok" else ",".join(a.events) or "ok"


def drive(fast: Any, ref: Any, setup: Any, steps: int) -> list[str]:
    """The sequence of calls: engaged states with changing velocities, refusals between."""
    rng = np.random.default_rng(7)
    n = setup.cell.n_dof
    q_eng = engaged_state(setup)
    q_in = colliding_state(setup)
    seen = []
    for k in range(steps):
        q = q_eng + rng.normal(0.0, 1e-3, n)
        qd = rng.normal(0.0, 0.05, n)
        seen.append(assert_same(fast, ref, q, qd, 1e-3))
        if k % 7 == 3:
            bad_q = q.copy()
            bad_q[0] = math.nan
            huge = q.copy()
            huge[0] = 1e300
            for args in ((q_in, qd, 1e-3), (bad_q, qd, 1e-3), (q, qd[:-1], 1e-3),
                         (huge, np.zeros(n), 1e-3), (q, qd, 0.0), (q, qd, "fast"),
                         (list(q), list(qd), 1e-3)):
                seen.append(assert_same(fast, ref, *args))
    return seen


OVERFLOW = "ignore:overflow encountered:RuntimeWarning"  # the supervisor at q = 1e300 rad


@pytest.mark.filterwarnings(OVERFLOW)
@pytest.mark.parametrize("kind", CLOSED_FORM_KINDS)
def test_the_compiled_step_is_the_reference_on_the_paper_cell(kind: str) -> None:
    """Every closed-form kind on the paper's cell, with the yield supervisor switching."""
    setup = setup_of("paper-dual-2dof")
    fast, ref = pair_of(setup, kind, detour_step=0.3, detour_mode="yield")
    seen = drive(fast, ref, setup, 30)
    assert {"CollisionSetError", "InputError", "NonFiniteTorqueError"} <= set(seen)
    if kind != "none":  # no avoidance, no engagement: no stall, no yield
        assert any(s.startswith("yield-") for s in seen), seen


@pytest.mark.filterwarnings(OVERFLOW)
def test_the_compiled_step_is_the_reference_on_two_pandas() -> None:
    """The two Pandas (59 capsule pairs, the deflecting supervisor), detours included."""
    setup = setup_of("two-pandas-crossing")
    assert supports(setup.cell)
    fast, ref = pair_of(setup, "cooperative")
    seen = drive(fast, ref, setup, 24)
    assert any(s.startswith("detour-start") for s in seen), seen
    assert any(s.startswith("detour-end") for s in seen), seen
    assert {"CollisionSetError", "InputError", "NonFiniteTorqueError"} <= set(seen)


def test_a_live_result_keeps_its_values_and_its_state_until_the_next_step() -> None:
    """The compiled step's result owns its fields; its ``state`` and ``output`` read buffers
    the next step overwrites, so reading them after it raises, and ``copy()`` keeps them
    (a frozen StepResult)."""
    setup = setup_of("paper-dual-2dof")
    ctrl = setup.controller
    ctrl.reset()
    first = ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    kept = first.copy()
    assert type(kept) is StepResult and kept.t == 0.0
    tau0, V0 = first.tau.copy(), first.V
    np.testing.assert_array_equal(first.state.q, setup.q0)
    second = ctrl.step(setup.q0 + 0.05, setup.qd0, dt=1e-3)
    np.testing.assert_array_equal(first.tau, tau0)
    assert first.V == V0 and first.t == 0.0 and second.t == pytest.approx(1e-3)
    assert not np.array_equal(second.tau, tau0)
    for name in ("state", "output"):
        with pytest.raises(InputError, match="overwritten by a later step"):
            getattr(first, name)
    np.testing.assert_array_equal(kept.tau, tau0)
    np.testing.assert_array_equal(kept.state.q, setup.q0)
    assert kept.output.V == V0
    np.testing.assert_array_equal(second.state.q, setup.q0 + 0.05)


def test_the_reference_path_is_taken_where_the_compiled_one_does_not_apply() -> None:
    """``fast_step=False`` and a subclass that overrides the law take the reference path;
    a loop that switches between the paths keeps one clock and one set of states."""
    setup = setup_of("paper-dual-2dof")
    ctrl = setup.controller
    assert type(dataclasses.replace(ctrl, fast_step=False).step(setup.q0, setup.qd0, dt=1e-3)) \
        is StepResult
    ctrl.reset()
    ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    base = type(ctrl)
    def own(self: Any, state: Any, z: Any = None, **kw: Any) -> Any:
        return base.__call__(self, state, z, **kw)

    ctrl.__class__ = type("Own", (base,), {"__call__": own})
    try:
        res = ctrl.step(setup.q0, setup.qd0, dt=1e-3)
        assert type(res) is StepResult and res.t == pytest.approx(1e-3)
    finally:
        ctrl.__class__ = base
    res = ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    assert isinstance(res, LiveStepResult) and res.t == pytest.approx(2e-3)


def test_a_copied_or_pickled_controller_has_buffers_of_its_own() -> None:
    """Copies continue the loop where the original was, on buffers of their own."""
    setup = setup_of("paper-dual-2dof")
    ctrl = dataclasses.replace(setup.controller)
    ctrl.reset()
    ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    for other in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
        assert other._fast is not ctrl._fast
        a = other.step(setup.q0 + 0.01, setup.qd0, dt=1e-3)
        assert a.t == pytest.approx(1e-3)
        np.testing.assert_array_equal(a.state.q, setup.q0 + 0.01)
    b = ctrl.step(setup.q0 + 0.01, setup.qd0, dt=1e-3)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(other.internal, ctrl.internal)
