"""The controller's packed call of the compiled law gives the reference
:func:`~coavoid.control.cooperative.law.control_law` bit for bit (every kind, both
detectors, the paper's own rate, branches, disturbance), on the paper example, a mirror
deadlock (perturbation on) and two Pandas."""

from __future__ import annotations

import numpy as np
import pytest

from coavoid import CooperativeController
from coavoid.control.cooperative.law import LawState, control_law
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build

FIELDS = ("u", "u_o", "u_a", "u_d", "u_eps", "W", "Va", "dVa", "V", "Vdot", "zdot", "eps_amp")


def reference(ctrl: CooperativeController, st, z, branch=None, d=None, w_given=None):
    c = ctrl.cell
    return control_law(
        ctrl.compiled_law(),
        LawState(st.q, st.qd, st.M, st.phi, st.grad, st.phidot, st.tangent), z,
        np.zeros(c.n_dof) if d is None else d,
        np.full(c.n_pairs, -1, dtype=np.int64) if branch is None else branch,
        np.zeros(c.n_pairs) if w_given is None else w_given)


def same(out, ref) -> None:
    for name, r in zip(FIELDS, ref, strict=True):
        v = getattr(out, name)
        assert np.array_equal(np.asarray(v), np.asarray(r), equal_nan=True), name  # bit for bit


def engaged(setup, rng: np.random.Generator, k: int = 4):
    """States near the goals' crossing: a random walk from q0 until some pair is inside R."""
    c = setup.cell
    out = []
    for _ in range(200):
        t = rng.uniform(0, 1)
        q = (1 - t) * setup.q0 + t * setup.q_goal + rng.normal(0, 0.05, c.n_dof)
        qd = rng.normal(0, 0.5, c.n_dof)
        st = c.state(q, qd)
        if np.any(st.phi < c.R) and np.all(st.phi > c.r):
            out.append(st)
            if len(out) == k:
                break
    assert out, "no engaged state found"
    return out


@pytest.mark.parametrize("name", ["paper-dual-2dof", "mirror-deadlock", "two-pandas-crossing"])
def test_packed_call_equals_the_reference_law(name: str) -> None:
    setup = build(load_scenario(name))
    c = setup.cell
    rng = np.random.default_rng(3)
    kinds = [("cooperative", {}), ("distance-only", {}), ("apf", {}), ("none", {}),
             ("cooperative", {"detector": "paper"}), ("cooperative", {"w_eps": 0.05})]
    if name != "two-pandas-crossing":
        kinds.append(("cooperative", {"phidot_form": "paper"}))
    for kind, kw in kinds:
        ctrl = CooperativeController(cell=c, kind=kind, q_goal=setup.q_goal,
                                     gains=setup.controller.gains, **kw)
        for st in engaged(setup, rng):
            z = ctrl.initial_internal(st.qd * 0.01)
            z[:] += rng.uniform(0, 3, z.shape)  # timers past the dwell: perturbation on
            same(ctrl(st, z), reference(ctrl, st, z))
            branch = rng.integers(-1, 3, c.n_pairs).astype(np.int64)
            d = rng.normal(0, 1, c.n_dof)
            w = rng.uniform(0, 1, c.n_pairs)
            same(ctrl(st, z, branch=branch, d=d, w_given=w),
                 reference(ctrl, st, z, branch, d, w))
        out1 = ctrl(st, z)
        out2 = ctrl(st, z)
        assert out1.u is not out2.u and not np.shares_memory(out1.u, out2.u)  # fresh outputs
