"""Tests of the receding-horizon baseline (coavoid.control.mpc) and of the CasADi form of
the planar model it predicts with (coavoid.arms.planar_symbolic)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from coavoid import PlanarArm
from coavoid.arms import planar_symbolic as sym

# --- the symbolic planar model ----------------------------------------------------------


def _random_arm(rng: np.random.Generator, n: int) -> PlanarArm:
    lengths = rng.uniform(0.3, 1.5, n)
    return PlanarArm(lengths=lengths, masses=rng.uniform(0.2, 3.0, n),
                     com=rng.uniform(0.0, 1.0, n) * lengths, inertias=rng.uniform(0.05, 2.0, n),
                     base=[rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)],
                     gravity=rng.uniform(-10, 10, 2))


@pytest.mark.parametrize("n", [2, 3])
def test_symbolic_model_equals_the_compiled_one(n: int) -> None:
    """M, C qd, G and the end effector of the CasADi model agree with the numba kernels
    to 1e-10 at random states of random arms."""
    rng = np.random.default_rng(10 + n)
    for _ in range(4):
        arm = _random_arm(rng, n)
        q, qd, u = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("u", n)
        M = sym.mass_matrix(arm, q)
        f = ca.Function("f", [q, qd, u], [M, sym.coriolis_vector(arm, q, qd),
                                          sym.gravity_vector(arm, q), sym.end_effector(arm, q),
                                          sym.compensated_acceleration(arm, q, qd, u)])
        for _ in range(5):
            qv, qdv, uv = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n), rng.normal(0, 5, n)
            Ms, hs, Gs, ps, qdds = (np.asarray(v).reshape(-1) for v in f(qv, qdv, uv))
            Mn, hn, Gn = arm.dynamics(qv, qdv)
            pn, _ = arm.end_effector(qv)
            np.testing.assert_allclose(Ms.reshape(n, n, order="F"), Mn, rtol=0, atol=1e-10)
            np.testing.assert_allclose(hs, hn, rtol=0, atol=1e-10)
            np.testing.assert_allclose(Gs, Gn, rtol=0, atol=1e-10)
            np.testing.assert_allclose(ps, pn[:2], rtol=0, atol=1e-10)
            np.testing.assert_allclose(qdds, np.linalg.solve(Mn, uv - hn), rtol=0, atol=1e-9)
