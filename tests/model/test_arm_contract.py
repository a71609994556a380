"""The contract of :class:`coavoid.model.arms.base.Arm`, checked on every arm model.

A new arm model is tested by adding a factory to ``ARMS``: the protocol and its
capability attributes, the shapes of every term, ``M`` symmetric positive definite,
``Mdot - 2 C`` skew-symmetric, ``dM/dq``, the body frames and the point Jacobians against
finite differences, the end effector as a body point, ``scaled``, and the refusal of bad
input with :class:`~coavoid.InputError`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from coavoid import InputError, PlanarArm
from coavoid.model.arms.base import Arm
from conftest import central_fd


def _urdf(source: str, base: list[float]) -> Arm:
    pytest.importorskip("pinocchio")
    from coavoid.model.arms.urdf import UrdfArm

    return UrdfArm(source=source, base=base, name=source)


#: every arm model, each with a base offset (add a new model here)
ARMS: dict[str, Callable[[], Arm]] = {
    "planar-2": lambda: PlanarArm(lengths=[1.0, 0.8], masses=[1.2, 0.7], com=[0.45, 0.3],
                                  base=[0.3, -0.2, 0.4], gravity=[0.0, -9.81], name="p2"),
    "planar-3": lambda: PlanarArm(lengths=[0.6, 0.5, 0.4], base=[-0.5, 0.1, -0.7],
                                  gravity=[1.0, -9.81], name="p3"),
    "panda": lambda: _urdf("panda", [0.2, -0.3, 0.1, 0.1, -0.2, 0.5]),
    "ur5": lambda: _urdf("ur5", [-0.4, 0.2, 0.05, 0.0, 0.1, -0.8]),
}

_BUILT: dict[str, Arm] = {}


@pytest.fixture(params=sorted(ARMS))
def arm(request: pytest.FixtureRequest) -> Arm:
    name = request.param
    if name not in _BUILT:
        _BUILT[name] = ARMS[name]()
    return _BUILT[name]


def _states(arm: Arm, count: int = 3, seed: int = 11) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    return [(rng.uniform(lo, hi), rng.normal(scale=1.5, size=arm.n_dof)) for _ in range(count)]


def _scale(x: np.ndarray) -> float:
    return max(float(np.abs(x).max()), 1.0)


def test_the_protocol_and_the_capabilities(arm: Arm) -> None:
    assert isinstance(arm, Arm)
    n = arm.n_dof
    assert isinstance(arm.name, str) and arm.name
    assert isinstance(n, int) and n >= 1
    assert len(arm.joint_names) == n and len(set(arm.joint_names)) == n
    assert arm.lower.shape == arm.upper.shape == (n,) and np.all(arm.lower < arm.upper)
    assert isinstance(arm.planar, bool)
    assert arm.compiled_kernel in ("planar", "serial", None)
    assert 0 <= arm.ee_body <= n and np.asarray(arm.ee_local).shape == (3,)
    if arm.planar:
        assert arm.base.shape == (3,) and arm.gravity.shape == (2,)
    else:
        assert arm.base.shape == (6,) and arm.gravity.shape == (3,)
    if arm.compiled_kernel == "planar":  # the parameters of the planar kernels
        for key in ("lengths", "masses", "com", "inertias"):
            assert getattr(arm, key).shape == (n,)
    if arm.compiled_kernel == "serial":
        from coavoid.model.arms.serial_kernels import SerialChain

        chain = arm.serial_chain  # type: ignore[attr-defined]
        assert isinstance(chain, SerialChain) and chain.placements.shape == (n, 4, 4)
    assert arm.urdf_path is None or Path(arm.urdf_path).is_file()


def test_limits(arm: Arm) -> None:
    """Effort and velocity limits: ``n`` values > 0 (inf: none), overridden on a copy."""
    n = arm.n_dof
    for lim in (arm.effort_limit, arm.velocity_limit):
        assert lim.shape == (n,) and np.all(lim > 0)
    if arm.planar:  # a planar arm has none unless given
        assert np.all(np.isinf(arm.effort_limit)) and np.all(np.isinf(arm.velocity_limit))
    else:  # the shipped URDF arms give every joint both
        assert np.all(np.isfinite(arm.effort_limit)) and np.all(np.isfinite(arm.velocity_limit))
    effort = np.arange(1.0, n + 1.0)
    other = arm.with_limits(effort=effort, velocity=2.5)
    assert isinstance(other, Arm) and type(other) is type(arm)
    np.testing.assert_array_equal(other.effort_limit, effort)
    np.testing.assert_array_equal(other.velocity_limit, np.full(n, 2.5))
    np.testing.assert_array_equal(other.with_limits(velocity=np.inf).effort_limit, effort)
    np.testing.assert_array_equal(arm.with_limits().effort_limit, arm.effort_limit)
    assert not np.array_equal(arm.effort_limit, effort)  # the original is untouched
    np.testing.assert_array_equal(other.scaled(mass_factor=2.0).effort_limit, effort)
    q = _states(arm, 1)[0][0]
    np.testing.assert_array_equal(other.gravity_vector(q), arm.gravity_vector(q))
    for bad in (0.0, -1.0, np.nan, np.ones(n + 1), [np.nan] * n, "a"):
        with pytest.raises(InputError):
            arm.with_limits(effort=bad)  # type: ignore[arg-type]
        with pytest.raises(InputError):
            arm.with_limits(velocity=bad)  # type: ignore[arg-type]


def test_gravity_path_is_the_gravity_vector_at_every_sample(arm: Arm) -> None:
    rng = np.random.default_rng(6)
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    path = rng.uniform(lo, hi, size=(40, arm.n_dof))
    want = np.array([arm.gravity_vector(q) for q in path])
    got = arm.gravity_path(path)
    assert got.shape == (40, arm.n_dof) and np.abs(want).max() > 1.0  # gravity acts
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12 * _scale(want))
    assert arm.gravity_path(path[:0]).shape == (0, arm.n_dof)
    with pytest.raises(InputError):
        arm.gravity_path(np.zeros((3, arm.n_dof + 1)))


def test_shapes(arm: Arm) -> None:
    n, B = arm.n_dof, arm.n_dof + 1
    q, qd = _states(arm, 1)[0]
    assert arm.mass_matrix(q).shape == (n, n)
    assert arm.mass_matrix_derivative(q).shape == (n, n, n)
    assert arm.coriolis_matrix(q, qd).shape == (n, n)
    assert arm.gravity_vector(q).shape == (n,)
    M, Cqd, G = arm.dynamics(q, qd)
    assert M.shape == (n, n) and Cqd.shape == (n,) and G.shape == (n,)
    assert arm.joint_positions(q).shape == (B, 3)
    R, o, Jv, Jw = arm.link_frames(q)
    assert R.shape == (B, 3, 3) and o.shape == (B, 3)
    assert Jv.shape == Jw.shape == (B, 3, n)
    p, J = arm.end_effector(q)
    assert p.shape == (3,) and J.shape == (3, n)
    for body in range(B):
        p, J = arm.point(q, body, [0.1, 0.0, 0.0])
        assert p.shape == (3,) and J.shape == (3, n)


def test_dynamics_is_the_separate_terms(arm: Arm) -> None:
    for q, qd in _states(arm):
        M, Cqd, G = arm.dynamics(q, qd)
        np.testing.assert_allclose(M, arm.mass_matrix(q), rtol=0, atol=1e-12 * _scale(M))
        np.testing.assert_allclose(Cqd, arm.coriolis_matrix(q, qd) @ qd, rtol=0,
                                   atol=1e-10 * _scale(Cqd))
        np.testing.assert_allclose(G, arm.gravity_vector(q), rtol=0, atol=1e-12 * _scale(G))


def test_mass_matrix_is_symmetric_positive_definite(arm: Arm) -> None:
    for q, _ in _states(arm):
        M = arm.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_mass_matrix_derivative_and_skew_symmetry(arm: Arm) -> None:
    """``dM/dq`` and ``Mdot = dM/dq qd`` against finite differences of ``M``, and
    ``Mdot - 2 C`` skew-symmetric (the Christoffel form of ``C``)."""
    for q, qd in _states(arm):
        M = arm.mass_matrix(q)
        dM = arm.mass_matrix_derivative(q)
        fd = central_fd(arm.mass_matrix, q)
        np.testing.assert_allclose(dM, fd, rtol=0, atol=1e-7 * _scale(M))
        Mdot = central_fd(lambda h, q=q, qd=qd: arm.mass_matrix(q + h[0] * qd), np.zeros(1))
        Mdot = Mdot[..., 0]
        np.testing.assert_allclose(Mdot, dM @ qd, rtol=0, atol=1e-7 * _scale(M) * _scale(qd))
        N = Mdot - 2.0 * arm.coriolis_matrix(q, qd)
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * _scale(M) * _scale(qd))


def test_body_frames_against_finite_differences(arm: Arm) -> None:
    """``Jv`` is the derivative of each body origin, ``Jw`` the angular velocity of each
    body frame (``dR/dq_j R^T = [Jw[:, j]]x``); body 0 does not move."""
    for q, _ in _states(arm, 2):
        R, o, Jv, Jw = arm.link_frames(q)
        np.testing.assert_allclose(Jv, central_fd(lambda x: arm.link_frames(x)[1], q),
                                   atol=1e-8)
        dR = central_fd(lambda x: arm.link_frames(x)[0], q)  # (B, 3, 3, n)
        for j in range(arm.n_dof):
            W = np.einsum("bik,bjk->bij", dR[..., j], R)
            np.testing.assert_allclose(W, -np.swapaxes(W, 1, 2), atol=1e-8)
            np.testing.assert_allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1),
                                       Jw[:, :, j], atol=1e-8)
        np.testing.assert_array_equal(Jv[0], 0.0)
        np.testing.assert_array_equal(Jw[0], 0.0)
        for b in range(arm.n_dof + 1):
            np.testing.assert_allclose(R[b].T @ R[b], np.eye(3), atol=1e-12)


@pytest.mark.parametrize("local", [(0.0, 0.0, 0.0), (0.07, -0.04, 0.03)])
def test_point_is_a_body_point_with_its_jacobian(arm: Arm, local: tuple[float, ...]) -> None:
    """``point(q, body, x) = o_b + R_b x``, its Jacobian is the finite difference of the
    position and equals ``Jv_b + Jw_b x (p - o_b)``; points of body 0 do not move."""
    x = np.array(local)
    for q, _ in _states(arm, 2):
        R, o, Jv, Jw = arm.link_frames(q)
        for body in range(arm.n_dof + 1):
            p, J = arm.point(q, body, x)
            np.testing.assert_allclose(p, o[body] + R[body] @ x, atol=1e-12)
            lever = p - o[body]
            np.testing.assert_allclose(J, Jv[body] + np.cross(Jw[body].T, lever).T, atol=1e-12)
            fd = central_fd(lambda y, body=body: arm.point(y, body, x)[0], q)
            np.testing.assert_allclose(J, fd, atol=1e-8)
            if body == 0:
                np.testing.assert_array_equal(J, 0.0)
            else:  # joints beyond the body do not move its points
                np.testing.assert_array_equal(J[:, body:], 0.0)


def test_end_effector_is_the_point_of_its_body(arm: Arm) -> None:
    for q, _ in _states(arm):
        p, J = arm.end_effector(q)
        pb, Jb = arm.point(q, arm.ee_body, arm.ee_local)
        np.testing.assert_allclose(p, pb, atol=1e-12)
        np.testing.assert_allclose(J, Jb, atol=1e-12)
        np.testing.assert_allclose(arm.joint_positions(q)[-1], p, atol=1e-12)


def test_scaled_scales_the_inertial_terms(arm: Arm) -> None:
    """Doubling every mass and inertia doubles ``M``, ``C`` and ``G``; the kinematics stay."""
    other = arm.scaled(mass_factor=2.0, inertia_factor=2.0)
    assert isinstance(other, Arm) and other.n_dof == arm.n_dof
    q, qd = _states(arm, 1)[0]
    M, Cqd, G = arm.dynamics(q, qd)
    M2, Cqd2, G2 = other.dynamics(q, qd)
    np.testing.assert_allclose(M2, 2.0 * M, rtol=1e-12, atol=1e-12 * _scale(M))
    np.testing.assert_allclose(Cqd2, 2.0 * Cqd, rtol=1e-10, atol=1e-10 * _scale(Cqd))
    np.testing.assert_allclose(G2, 2.0 * G, rtol=1e-12, atol=1e-12 * _scale(G))
    np.testing.assert_allclose(other.end_effector(q)[0], arm.end_effector(q)[0], atol=1e-14)
    np.testing.assert_array_equal(arm.dynamics(q, qd)[0], M)  # the original is untouched


def _calls(arm: Arm, q: np.ndarray, qd: np.ndarray) -> list[Callable[[], object]]:
    return [lambda: arm.mass_matrix(q), lambda: arm.mass_matrix_derivative(q),
            lambda: arm.coriolis_matrix(q, qd), lambda: arm.gravity_vector(q),
            lambda: arm.dynamics(q, qd), lambda: arm.joint_positions(q),
            lambda: arm.link_frames(q), lambda: arm.end_effector(q),
            lambda: arm.point(q, 1, [0.0, 0.0, 0.0])]


def test_refuses_bad_input(arm: Arm) -> None:
    n = arm.n_dof
    good_q, good_qd = _states(arm, 1)[0]
    bad = [np.zeros(n - 1), np.zeros(n + 1), np.zeros((n, 1)),
           np.where(np.arange(n) == 0, np.nan, good_q), np.full(n, np.inf)]
    for q in bad:
        for call in _calls(arm, q, good_qd):
            with pytest.raises(InputError):
                call()
    for qd in bad:
        with pytest.raises(InputError):
            arm.coriolis_matrix(good_q, qd)
        with pytest.raises(InputError):
            arm.dynamics(good_q, qd)
    for body in (-1, n + 1, 1.5):
        with pytest.raises(InputError):
            arm.point(good_q, body, [0.0, 0.0, 0.0])  # type: ignore[arg-type]
    for local in ([0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]):
        with pytest.raises(InputError):
            arm.point(good_q, 1, local)


def test_end_effector_path_is_the_end_effector_at_every_sample(arm: Arm) -> None:
    rng = np.random.default_rng(5)
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    path = rng.uniform(lo, hi, size=(40, arm.n_dof))
    got = arm.end_effector_path(path)
    want = np.array([arm.end_effector(q)[0] for q in path])
    assert got.shape == (40, 3)
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    assert arm.end_effector_path(path[:0]).shape == (0, 3)


@pytest.mark.parametrize("bad, words", [
    (np.zeros(3), "expected rows of"), (np.zeros((4, 9)), "expected rows of"),
    (np.full((2, 0), 0.0), "expected rows of"), (None, "must be finite")])
def test_end_effector_path_refuses_bad_paths(arm: Arm, bad: np.ndarray | None,
                                             words: str) -> None:
    if bad is None:
        bad = np.zeros((3, arm.n_dof))
        bad[1, 0] = np.nan
    with pytest.raises(InputError, match=words):
        arm.end_effector_path(bad)
