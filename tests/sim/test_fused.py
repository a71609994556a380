"""The fused chain closed loop (coavoid.sim.fused) against the reference's kernels.

At states of a two-Panda crossing where capsule pairs are narrow, engaged and culled:
the same State where the law reads it (rows of the pairs with ``phi < R``, bit for bit;
zero rows elsewhere; ``phi`` bit for bit; ``phidot`` and the tangential speed to
rounding) and the same ``xdot`` to rounding (plain sums and LU against BLAS and LAPACK).
"""

from __future__ import annotations

import numpy as np
import pytest

from coavoid.control.cooperative.law import BRANCH_NATURAL, PAIR_RMAX, law_work
from coavoid.model.cell_kernels import chain_cell_state
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.engine import _evaluate_reference
from coavoid.sim.fused import chain_closed_loop, chain_loop_work


@pytest.fixture(scope="module")
def crossing() -> tuple:
    setup = build(load_scenario("two-pandas-crossing"))
    run = setup.simulate(engine="reference", duration=1.0, dt=2e-3)
    return setup, run


@pytest.mark.parametrize("t", [0.4, 0.7, 1.0])
def test_one_evaluation_matches_the_reference(crossing: tuple, t: float) -> None:
    setup, run = crossing
    cell, ctrl = setup.cell, setup.controller
    k = int(round(t / run.dt))
    q, qd = run.q[k], run.qd[k]
    law = ctrl.compiled_law()
    z = ctrl.initial_internal(qd)
    x = np.concatenate((q, qd, z))
    cull = np.ascontiguousarray(cell.R, dtype=float)
    cw = chain_loop_work(law, cell._chain, z.shape[0])
    xd = np.zeros_like(x)
    V, Vdot = chain_closed_loop(x, xd, law, cell._chain, cull, *cw)
    ws, ls = cw[0], cw[1]
    ref = chain_cell_state(q, qd, *cell._chain, cull, False)
    phi, grad, phidot, tangent, narrow = ref[3], ref[4], ref[5], ref[6], ref[8]
    rows = phi < law.pair[PAIR_RMAX]
    assert narrow.sum() > rows.sum() > 0  # narrow pairs with and without rows
    np.testing.assert_array_equal(ls.phi, phi)
    np.testing.assert_array_equal(ls.grad[rows], grad[rows])
    np.testing.assert_array_equal(ls.tangent[rows], tangent[rows])
    assert not ls.grad[~rows].any() and not ls.tangent[~rows].any()
    scale = np.abs(phidot).max()
    np.testing.assert_allclose(ls.phidot, phidot, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(ws[2][7], tangent @ qd, rtol=0, atol=1e-12 * scale)
    n, p = cell.n_dof, cell.n_pairs
    lw = law_work(law.offsets, p, z.shape[0])
    ls_ref = cw[1]._replace(phi=np.zeros(p), phidot=np.zeros(p), tangent=np.zeros((p, n)))
    xd_ref = np.zeros_like(x)
    V_ref, Vdot_ref = _evaluate_reference(
        x, xd_ref, law, q.copy(), qd.copy(), *ref[:7], lw, ls_ref, np.zeros(n),
        np.full(p, BRANCH_NATURAL, dtype=np.int64), np.zeros(p))
    np.testing.assert_allclose(xd, xd_ref, rtol=1e-10, atol=1e-10 * np.abs(xd_ref).max())
    assert V == pytest.approx(V_ref, rel=1e-12)
    assert Vdot == pytest.approx(Vdot_ref, rel=1e-9, abs=1e-12)
