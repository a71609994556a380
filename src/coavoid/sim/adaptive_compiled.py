"""The event-locating integrator's right-hand side in one compiled call per evaluation.

The adaptive integrator (:func:`coavoid.sim.simulate.simulate`, ``integrator =
"adaptive"``) hands scipy's Radau a right-hand side with the branch of ``W`` fixed per
pair, and with the Filippov equivalent weight ``W_eq`` for the pairs that slide on
``phidot = 0`` (:class:`~coavoid.sim.simulate._Filippov`; ``docs/math.md``,
Integration).  The reference evaluates a sliding right-hand side through Python: the
State, then the law twice per sliding pair (``W = 0`` and ``W = delta``, the pair's
``phidd`` either way), then the law with ``W_eq``, each a call of the compiled State and
law kernels with its Python objects around it; and Radau estimates its Jacobian one
column (one right-hand side) at a time.

:class:`CompiledFilippov` does the same arithmetic in one compiled call,
:func:`filippov_columns`, with the reference's own kernels
(:func:`~coavoid.model.cell_kernels.planar_cell_state`,
:func:`~coavoid.control.cooperative.law.control_law_packed` -- the arithmetic of
``CooperativeController.__call__`` -- and :func:`~coavoid.sim.steps.block_solve`), and
it is *vectorised* in scipy's sense (``fun(t, Y)[:, i] == fun(t, Y[:, i])``), so Radau's
finite-difference Jacobian (the same differences, the same steps) costs one call instead
of one per state.  The sliding exits' event functions take their weights from the same
kernel.  What stays in Python: the events of the State (memoised per point), the
Filippov classification at a switch and the logged samples (the reference's
``_Plant.evaluate``, so the log is the reference's at the same states).

Scope: planar end-effector cells (``cell.fast``) under the closed-form controllers
(:class:`~coavoid.control.cooperative.controller.CooperativeController`); others keep
the reference's Python right-hand side.  The agreement with it is asserted by
``tests/sim/test_adaptive_compiled.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from coavoid.control.cooperative.controller import CooperativeController
from coavoid.control.cooperative.law import (
    BRANCH_GIVEN,
    control_law_packed,
    pack_law,
    packed_sizes,
)
from coavoid.model.cell_kernels import planar_cell_state
from coavoid.sim.steps import DIVERGENCE_FACTOR, block_solve

__all__ = ["CompiledFilippov", "applies", "filippov_columns", "first_bad", "log_batch",
           "log_columns"]


def applies(cell: Any, controller: Any) -> bool:
    """Return whether :class:`CompiledFilippov` can evaluate this cell and controller.

    Args:
        cell: The run's :class:`~coavoid.model.cell.Cell`.
        controller: Its controller.

    Returns:
        ``True`` for a planar end-effector cell (``cell.fast``) under a
        :class:`~coavoid.control.cooperative.controller.CooperativeController` whose
        ``__call__`` is the packed compiled law (a subclass that overrides it does not
        apply).
    """
    return (bool(cell.fast) and isinstance(controller, CooperativeController)
            and type(controller).__call__ is CooperativeController.__call__
            and controller.compiled_law() is not None)


@njit(cache=True)
def _qdd(ints, floats, q, qd, z, M, h, G, phi, grad, phidot, tangent, d, branch, w_given,
         out, offsets):  # pragma: no cover - compiled
    """The law into ``out`` (packed layout) and the plant's ``qdd``, as ``_Plant.evaluate``."""
    out[:] = 0.0  # as the reference's fresh output array
    control_law_packed(ints, floats, q, qd, M, phi, grad, phidot, tangent, z, d, branch,
                       w_given, out)
    n = q.shape[0]
    u_star = out[:n] + G  # exact gravity compensation, in the reference's order
    return block_solve(M, u_star - h - G, offsets)


@njit(cache=True)
def filippov_columns(Y, ints, floats, cargs, modes, delta, tau, z_start, d, w_raw, F
                     ):  # pragma: no cover - compiled
    """Write the Filippov right-hand side of every column of ``Y`` into ``F``.

    The arithmetic of :meth:`coavoid.sim.simulate._Filippov.rhs` (and ``weights``,
    ``pair_accel``): per sliding pair ``k`` in pair order, ``phidd_k`` with ``W_k = 0``
    and ``W_k = delta_k`` (the earlier sliding pairs at their clipped ``W_eq``, the later
    at 0), ``W_eq = delta (a* - a(0)) / (a(delta) - a(0))`` with ``a* = -phidot_k / tau``,
    clipped to ``[0, delta]``; then ``xdot`` with those weights.

    Args:
        Y (ndarray): States ``[q, qd, z]``, ``(n_x, m)``.
        ints (ndarray): The law's packed integers (:func:`pack_law`).
        floats (ndarray): The law's packed floats.
        cargs (tuple): The cell's ``kernel_args()``.
        modes (ndarray): Branch per pair (int64, ``-1`` natural, ``0``, ``1``, ``2``
            sliding), ``(P,)``.
        delta (ndarray): The pairs' offsets ``delta`` [m/s], ``(P,)``.
        tau (float): Time constant of the stabilised sliding surface [s].
        z_start (int): Start of ``zdot`` in the law's packed output.
        d (ndarray): Disturbance [N m] (zeros), ``(N,)``.
        w_raw (ndarray): Out: the unclipped ``W_eq`` of the sliding pairs at the last
            column (others untouched), ``(P,)``.
        F (ndarray): Out: ``xdot`` per column, ``(n_x, m)``.

    Returns:
        weights (ndarray): The weights ``W`` given to the sliding pairs at the last
            column (0 for the others), ``(P,)``.
    """
    offsets = cargs[0]
    n = offsets[-1]
    n_x = Y.shape[0]
    n_z = n_x - 2 * n
    n_pairs = modes.shape[0]
    n_out = z_start + n_z + (offsets.shape[0] - 1)
    out = np.zeros(n_out)
    w = np.zeros(n_pairs)
    sliding = False
    for k in range(n_pairs):
        if modes[k] == BRANCH_GIVEN:
            sliding = True
    for c in range(Y.shape[1]):
        q = Y[:n, c].copy()
        qd = Y[n:2 * n, c].copy()
        z = Y[2 * n:, c].copy()
        M, h, G, phi, grad, phidot, tangent, _w = planar_cell_state(
            q, qd, cargs[0], cargs[1], cargs[2], cargs[3], cargs[4], cargs[5], cargs[6],
            cargs[7])
        w[:] = 0.0
        if sliding:
            eps = 1e-7 / max(1.0, np.sqrt(np.dot(qd, qd)))
            shifted = planar_cell_state(
                q + eps * qd, qd, cargs[0], cargs[1], cargs[2], cargs[3], cargs[4],
                cargs[5], cargs[6], cargs[7])
            phidot_s = shifted[5]
            for k in range(n_pairs):
                if modes[k] != BRANCH_GIVEN:
                    continue
                curvature = (phidot_s[k] - phidot[k]) / eps
                w[k] = 0.0
                a0 = curvature + np.dot(grad[k], _qdd(
                    ints, floats, q, qd, z, M, h, G, phi, grad, phidot, tangent, d, modes, w,
                    out, offsets))
                w[k] = delta[k]
                ad = curvature + np.dot(grad[k], _qdd(
                    ints, floats, q, qd, z, M, h, G, phi, grad, phidot, tangent, d, modes, w,
                    out, offsets))
                target = -phidot[k] / tau
                raw = delta[k] * (target - a0) / (ad - a0) if ad != a0 else 0.0
                w_raw[k] = raw
                w[k] = min(max(raw, 0.0), delta[k])
        qdd = _qdd(ints, floats, q, qd, z, M, h, G, phi, grad, phidot, tangent, d, modes, w,
                   out, offsets)
        F[:n, c] = qd
        F[n:2 * n, c] = qdd
        F[2 * n:, c] = out[z_start:z_start + n_z]
    return w.copy()


class CompiledFilippov:
    """Mixin for :class:`~coavoid.sim.simulate._Filippov`: the compiled right-hand side.

    Overrides ``weights`` and ``rhs`` (vectorised: pass ``vectorized=True`` to
    ``solve_ivp``); ``pair_accel``, ``full`` and ``classify`` stay the reference's (they
    call ``weights``).  The simulator combines it with ``_Filippov`` and calls
    :meth:`setup` once (this module does not import the simulator).
    """

    plant: Any
    cell: Any
    tau: float
    modes: np.ndarray
    w_raw: np.ndarray

    def setup(self) -> None:
        """Pack the law's and the cell's parameters for the compiled kernels."""
        ctrl = self.plant.ctrl
        cell = self.cell
        self._ints, self._floats = pack_law(ctrl.compiled_law())
        self._z_start = packed_sizes(cell.n_dof, cell.n_pairs, ctrl.n_internal,
                                     cell.n_arms)[8]
        self._cargs = cell.kernel_args()
        self._delta = np.ascontiguousarray(cell.delta, dtype=float)
        self._d = np.zeros(cell.n_dof)

    def _columns(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Y = np.ascontiguousarray(Y, dtype=float)  # one layout: one compiled specialization
        F = np.empty(Y.shape)
        w = filippov_columns(Y, self._ints, self._floats, self._cargs, self.modes,
                             self._delta, float(self.tau), self._z_start, self._d,
                             self.w_raw, F)
        n_slide = int(np.count_nonzero(self.modes == BRANCH_GIVEN))
        self.plant.n_rhs += Y.shape[1] * (1 + 2 * n_slide)  # as the reference counts
        return F, w

    def weights(self, y: np.ndarray) -> np.ndarray:
        """Equivalent weights of the sliding pairs at ``y`` (others 0), compiled.

        Args:
            y: The state ``[q, qd, z]``, ``(n_x,)``.

        Returns:
            The weights [m/s], ``(P,)``; ``w_raw`` holds the unclipped ones.
        """
        if not np.any(self.modes == BRANCH_GIVEN):
            return np.zeros(self.cell.n_pairs)
        n_rhs = self.plant.n_rhs
        w = self._columns(np.ascontiguousarray(y, dtype=float).reshape(-1, 1))[1]
        self.plant.n_rhs = n_rhs + 2 * int(np.count_nonzero(self.modes == BRANCH_GIVEN))
        return w

    def rhs(self, y: np.ndarray) -> np.ndarray:
        """``xdot`` at ``y``, ``(n_x,)``, or at every column of ``y``, ``(n_x, m)``.

        Args:
            y: One state ``(n_x,)`` or states ``(n_x, m)``.

        Returns:
            The right-hand side, of the shape of ``y``.
        """
        if y.ndim == 1:
            return self._columns(y.reshape(-1, 1))[0][:, 0]
        return self._columns(y)[0]


@njit(cache=True)
def log_columns(Y, ints, floats, cargs, modes, delta, tau, z_start, d, n_arms, q, qd, u, u_o,
                u_a, u_eps, phi, phidot, W, V, Vdot, eps_amp):  # pragma: no cover - compiled
    """Write the logged fields of every column of ``Y``, as ``_Filippov.full`` gives them.

    Per column ``c``: the State (``q``, ``qd``, ``phi``, ``phidot``) and the law's output
    with the branches ``modes`` and, for the sliding pairs, the weights of
    :func:`filippov_columns` (``u``, ``u_o``, ``u_a``, ``u_eps``, ``W``, ``V``,
    ``Vdot``, ``eps_amp``), into row ``c`` of each output array (the fields of
    :class:`~coavoid.sim.simulate.RunLog`, ``(m, ...)``).

    Args:
        Y (ndarray): States ``[q, qd, z]``, ``(n_x, m)``.
        ints (ndarray): The law's packed integers.
        floats (ndarray): The law's packed floats.
        cargs (tuple): The cell's ``kernel_args()``.
        modes (ndarray): Branch per pair (int64), ``(P,)``.
        delta (ndarray): The pairs' ``delta`` [m/s], ``(P,)``.
        tau (float): Time constant of the stabilised sliding surface [s].
        z_start (int): Start of ``zdot`` in the law's packed output.
        d (ndarray): Disturbance [N m] (zeros), ``(N,)``.
        n_arms (int): Arms A.
        q (ndarray): Out: joint angles [rad], ``(m, N)``.
        qd (ndarray): Out: joint velocities [rad/s], ``(m, N)``.
        u (ndarray): Out: torque without gravity compensation [N m], ``(m, N)``.
        u_o (ndarray): Out: tracking torque [N m], ``(m, N)``.
        u_a (ndarray): Out: avoidance torque [N m], ``(m, N)``.
        u_eps (ndarray): Out: deadlock perturbation [N m], ``(m, N)``.
        phi (ndarray): Out: pair distances [m], ``(m, P)``.
        phidot (ndarray): Out: their rates [m/s], ``(m, P)``.
        W (ndarray): Out: velocity weights [m/s], ``(m, P)``.
        V (ndarray): Out: the certificate [J], ``(m,)``.
        Vdot (ndarray): Out: its rate [W], ``(m,)``.
        eps_amp (ndarray): Out: perturbation amplitude per arm [N m], ``(m, A)``.
    """
    offsets = cargs[0]
    n = offsets[-1]
    n_x = Y.shape[0]
    n_pairs = modes.shape[0]
    n_out = z_start + (n_x - 2 * n) + n_arms
    out = np.zeros(n_out)
    w_raw = np.zeros(n_pairs)
    F = np.empty((n_x, 1))
    for c in range(Y.shape[1]):
        col = Y[:, c:c + 1].copy()
        w = filippov_columns(col, ints, floats, cargs, modes, delta, tau, z_start, d, w_raw, F)
        qc = col[:n, 0].copy()
        qdc = col[n:2 * n, 0].copy()
        zc = col[2 * n:, 0].copy()
        M, _h, _G, ph, grad, phd, tangent, _w = planar_cell_state(
            qc, qdc, cargs[0], cargs[1], cargs[2], cargs[3], cargs[4], cargs[5], cargs[6],
            cargs[7])
        out[:] = 0.0
        v, vdot = control_law_packed(ints, floats, qc, qdc, M, ph, grad, phd, tangent, zc, d,
                                     modes, w, out)
        q[c] = qc
        qd[c] = qdc
        u[c] = out[:n]
        u_o[c] = out[n:2 * n]
        u_a[c] = out[2 * n:3 * n]
        u_eps[c] = out[4 * n:5 * n]
        phi[c] = ph
        phidot[c] = phd
        W[c] = out[5 * n:5 * n + n_pairs]
        V[c] = v
        Vdot[c] = vdot
        eps_amp[c] = out[z_start + n_x - 2 * n:z_start + n_x - 2 * n + n_arms]


def log_batch(fil: CompiledFilippov, Y: np.ndarray) -> dict[str, np.ndarray]:
    """Return the logged fields at the states ``Y`` (columns), by :func:`log_columns`.

    Args:
        fil: The run's compiled Filippov right-hand side (its modes are the segment's).
        Y: States ``[q, qd, z]``, ``(n_x, m)``.

    Returns:
        The :class:`~coavoid.sim.simulate.RunLog` fields but ``t``, ``(m, ...)`` each.
    """
    cell = fil.cell
    m, n, p, a = Y.shape[1], cell.n_dof, cell.n_pairs, cell.n_arms
    f: dict[str, np.ndarray] = {name: np.empty((m, k)) for name, k in (
        ("q", n), ("qd", n), ("u", n), ("u_o", n), ("u_a", n), ("u_eps", n), ("phi", p),
        ("phidot", p), ("W", p), ("eps_amp", a))}
    f["V"] = np.empty(m)
    f["Vdot"] = np.empty(m)
    log_columns(np.ascontiguousarray(Y, dtype=float), fil._ints, fil._floats, fil._cargs,
                fil.modes, fil._delta, float(fil.tau), fil._z_start, fil._d, a, f["q"],
                f["qd"], f["u"], f["u_o"], f["u_a"], f["u_eps"], f["phi"], f["phidot"], f["W"],
                f["V"], f["Vdot"], f["eps_amp"])
    n_slide = int(np.count_nonzero(fil.modes == BRANCH_GIVEN))
    fil.plant.n_rhs += m * (1 + 2 * n_slide)  # as the reference's fil.full per sample
    return f


def first_bad(f: dict[str, np.ndarray], r: np.ndarray, v_ref: float) -> np.ndarray:
    """Return the rows of ``f`` that may fail :func:`~coavoid.sim.steps.check_step`.

    Args:
        f: Logged fields (:func:`log_batch`).
        r: The pairs' collision radii [m], ``(P,)``.
        v_ref: The divergence test's reference V [J] (not finite: no test).

    Returns:
        The candidate rows, ascending (``check_step`` decides on each).
    """
    bad = np.any(f["phi"] <= r, axis=1)
    if np.isfinite(v_ref):
        bad |= f["V"] > DIVERGENCE_FACTOR * (v_ref + 1.0)
    bad |= ~(np.all(np.isfinite(f["q"]), axis=1) & np.all(np.isfinite(f["qd"]), axis=1)
             & np.all(np.isfinite(f["u"]), axis=1))
    return np.nonzero(bad)[0]
