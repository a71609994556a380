"""The CBF-QP filter's step on its fastest path: compiled assembly, DAQP called directly.

:func:`assemble_into` computes the whole filter problem of one state (nominal torque,
certificate, ``M^-1``, curvature terms, normalised barrier rows, torque bounds; the
mathematics of :mod:`coavoid.control.cbf_qp.filter`, with the same helpers) in one
compiled call and writes it straight into the preallocated arrays of a DAQP problem.
:class:`DaqpDirect` then calls DAQP's C entry ``daqp_quadprog`` through ``ctypes`` on
those arrays: no Python-level argument parsing, copying or result dictionary per solve.
The problem DAQP receives is the one :class:`~coavoid.control.cbf_qp.solvers.DaqpSolver`
builds (``H``, ``f = 0``, the rows, ``[box; rows]`` bounds, all constraints inequalities,
DAQP's default settings), so the answers are the same.

The C structs (``DAQPProblem``, ``DAQPResult``, ``DAQPSettings`` of DAQP's
``include/types.h`` and ``include/api.h``) are laid out by hand for the DAQP versions in
:data:`KNOWN_VERSIONS`; :class:`DaqpDirect` checks the layout on construction against
``daqp.solve`` and reports itself unusable (:attr:`DaqpDirect.ok`) on another version or
any difference, in which case the controller keeps the Python API.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic

from coavoid.control.cbf_qp.curvature import chain_curvature
from coavoid.control.cbf_qp.filter import (
    PSI1_TOL,
    _barrier_rows,
    _block_inverse,
    _nominal,
    planar_tip_curvature,
)

__all__ = ["CURV_CHAIN", "CURV_GIVEN", "CURV_PLANAR", "KNOWN_VERSIONS", "DaqpDirect",
           "assemble_into", "filter_packed", "pack_filter"]

KNOWN_VERSIONS = ("0.11.",)
"""DAQP versions (prefixes) whose struct layout the direct path was written for."""
CURV_PLANAR = 0
"""Curvature terms of planar end-effector pairs, computed in the kernel."""
CURV_CHAIN = 1
"""Curvature terms of capsule pairs on compiled chains (:mod:`.curvature`), in the kernel."""
CURV_GIVEN = 2
"""Curvature terms given (the central difference, computed before the call)."""

# word offsets (int32 units) of the fields of DAQP's structs that are written or read
_P_N, _P_M, _P_MS = 0, 1, 2  # DAQPProblem: int n, m, ms, then 7 pointers, int nh, type
_R_EXITFLAG, _R_ITER = 8, 9  # DAQPResult: 2 pointers, 2 doubles, int exitflag, iter
# DaqpDirect.wi (int32 words): DAQPProblem (80 bytes) | DAQPResult (64 bytes) |
# DAQPSettings (<= 136 bytes) | sense, each with spare room
_RES0, _SET0, _SENSE0 = 24, 48, 112

# the header of the packed integer parameters of :func:`filter_packed`
_H_N, _H_A, _H_P, _H_C, _H_READING, _H_CURV, _H_IDENTITY, _H_SOLVER = range(8)
N_HEAD = 8


@njit(cache=True)
def assemble_into(q, qd, M, bias, grad, phi, phidot, R, q_goal, r0, tau, offsets, k_p, mu_o,
                  k_v, reading, alpha1, alpha2, curv_mode, identity, lengths, bases, pair_arms,
                  kinds, prim0, place, axes, s_bases, prim_body, prim_a, prim_b, pair_prims,
                  curv_given, H, A, bu, bl, sense, prob, out):  # pragma: no cover - compiled
    """Compute the filter problem at one state into DAQP's preallocated arrays.

    The same arithmetic as :func:`~coavoid.control.cbf_qp.filter.filter_problem`.

    Args:
        q (ndarray): Stacked joint angles ``(N,)`` [rad].
        qd (ndarray): Stacked joint velocities ``(N,)`` [rad/s].
        M (ndarray): Inertia matrix ``(N, N)`` [kg m^2].
        bias (ndarray): ``h - d`` ``(N,)`` [N m].
        grad (ndarray): Pair rows ``(P, N)`` [m/rad].
        phi (ndarray): Pair distances ``(P,)`` [m].
        phidot (ndarray): Pair rates ``(P,)`` [m/s].
        R (ndarray): Detection radii ``(P,)`` [m]: the pairs with ``phi < R`` have rows.
        q_goal (ndarray): Goals ``(N,)`` [rad].
        r0 (ndarray): The barrier's zero level per pair ``(P,)`` [m].
        tau (ndarray): Torque limits ``(N,)`` [N m] (``inf``: none).
        offsets (ndarray): Column offsets of the arms ``(A + 1,)``.
        k_p (ndarray): Tracking gain per arm ``(A,)``.
        mu_o (ndarray): Tracking saturation per arm ``(A,)``.
        k_v (ndarray): Damping per joint ``(N,)``.
        reading (int): The ``k_p`` reading's code.
        alpha1 (float): First class-K gain [1/s].
        alpha2 (float): Second class-K gain [1/s].
        curv_mode (int): ``CURV_PLANAR``, ``CURV_CHAIN`` or ``CURV_GIVEN``.
        identity (bool): ``H = I`` (else ``M^-1``).
        lengths (ndarray): Link lengths of planar arms ``(N,)`` [m].
        bases (ndarray): Planar bases ``(A, 3)`` (``CURV_PLANAR``).
        pair_arms (ndarray): The two arms of each pair ``(P, 2)``.
        kinds (ndarray): Chain kernel of each arm ``(A,)`` (``CURV_CHAIN``).
        prim0 (ndarray): First primitive of each arm ``(A + 1,)``.
        place (ndarray): Serial joint placements ``(N, 4, 4)``.
        axes (ndarray): Serial joint axes ``(N, 3)``.
        s_bases (ndarray): Serial bases ``(A, 4, 4)``.
        prim_body (ndarray): Body of each primitive ``(C,)``.
        prim_a (ndarray): First ends ``(C, 3)`` [m].
        prim_b (ndarray): Second ends ``(C, 3)`` [m].
        pair_prims (ndarray): Primitives of each pair ``(P, 2)``.
        curv_given (ndarray): Curvature terms of the rows (``CURV_GIVEN``) [m/s^2].
        H (ndarray): DAQP's ``H`` ``(N, N)``, written.
        A (ndarray): DAQP's rows ``(P, N)``, the first ``m`` written.
        bu (ndarray): Upper bounds ``(N + P,)``, written (``[box; rows]``).
        bl (ndarray): Lower bounds ``(N + P,)``, written.
        sense (ndarray): Constraint flags (int32) ``(N + P,)``, zeroed.
        prob (ndarray): The ``DAQPProblem`` struct as int32 words; ``n``, ``m``, ``ms``
            written.
        out (ndarray): ``u_o``, ``u_nom`` (N each) and ``h`` (P) in a row, written.

    Returns:
        summary (tuple): ``(V, Vdot, n_rows, slack, finite, negative)``: the certificate
            and its rate under ``u_nom``, the rows, whether ``u_nom`` is admissible as it
            is, whether the data are finite and the rows with ``psi1 < -PSI1_TOL``.
    """
    n = q.shape[0]
    n_pairs = phi.shape[0]
    m = 0
    for k in range(n_pairs):
        if phi[k] < R[k]:
            m += 1
    rows = np.empty(m, dtype=np.int64)
    m = 0
    for k in range(n_pairs):
        if phi[k] < R[k]:
            rows[m] = k
            m += 1
    u_o, u_nom, V = _nominal(q, qd, q_goal, M, offsets, k_p, mu_o, k_v, reading)
    Minv = _block_inverse(M, offsets)
    if curv_mode == CURV_PLANAR:
        curv = planar_tip_curvature(q, qd, offsets, lengths, bases, pair_arms, rows)
    elif curv_mode == CURV_CHAIN:
        curv = chain_curvature(q, qd, offsets, kinds, prim0, lengths, bases, place, axes,
                               s_bases, prim_body, prim_a, prim_b, pair_prims, rows)
    else:
        curv = curv_given
    Ar, c, psi1, _, _ = _barrier_rows(Minv, bias, u_nom, grad, phi, phidot, r0, curv, rows,
                                      alpha1, alpha2)
    slack = True
    Vdot = 0.0
    box = 0
    for j in range(n):
        if np.isfinite(tau[j]):
            box = 1
    finite = np.isfinite(V)
    for j in range(n):
        lo = -tau[j] - u_nom[j]
        hi = tau[j] - u_nom[j]
        if lo > 0.0 or hi < 0.0:
            slack = False
        Vdot += qd[j] * (u_nom[j] - u_o[j])
        finite = finite and np.isfinite(u_nom[j])
        if box:
            bu[j] = hi
            bl[j] = lo
        out[j] = u_o[j]
        out[n + j] = u_nom[j]
    ms = n if box else 0
    negative = 0
    for i in range(m):
        if c[i] > 0.0:
            slack = False
        if psi1[i] < -PSI1_TOL:
            negative += 1
        finite = finite and np.isfinite(c[i])
        bu[ms + i] = np.inf
        bl[ms + i] = c[i]
        for j in range(n):
            A[i, j] = Ar[i, j]
            finite = finite and np.isfinite(Ar[i, j])
    for k in range(n_pairs):
        out[2 * n + k] = phi[k] - r0[k]
    for i in range(ms + m):
        sense[i] = 0
    for i in range(n):
        for j in range(n):
            H[i, j] = (1.0 if i == j else 0.0) if identity else Minv[i, j]
    prob[_P_M] = ms + m
    prob[_P_MS] = ms
    return V, Vdot, m, slack, finite, negative


@intrinsic
def _call_c3(typingctx, address, a, b, c):  # pragma: no cover - compiled
    """Call the C function ``void f(void*, void*, void*)`` at ``address`` (int64).

    The address is data, not a constant of the compiled code, so the kernel that calls
    it stays cacheable (a ``ctypes`` function object would be frozen into it).
    """
    if not all(isinstance(t, types.Integer) for t in (address, a, b, c)):
        return None
    sig = types.void(address, a, b, c)

    def codegen(context, builder, signature, args):
        voidp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [voidp, voidp, voidp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(x, voidp) for x in args[1:]])
        return context.get_dummy_value()

    return sig, codegen


@njit(inline="always")
def _take(a, start, m):  # pragma: no cover - compiled
    """Return ``(a[start:start + m], start + m)``."""
    return a[start:start + m], start + m


def pack_filter(ints: tuple[Any, ...], floats: tuple[Any, ...], scalars: tuple[int, ...]
                ) -> tuple[np.ndarray, np.ndarray]:
    """Pack the constant arguments of :func:`assemble_into` for :func:`filter_packed`.

    Args:
        ints: ``(offsets, pair_arms, kinds, prim0, prim_body, pair_prims)``.
        floats: ``(q_goal, r0, tau, k_p, mu_o, k_v, alpha1, alpha2, R, lengths, bases,
            place, axes, s_bases, prim_a, prim_b)``.
        scalars: ``(reading, curv_mode, identity, solver)``: ``solver`` the address of
            DAQP's ``daqp_quadprog`` (:attr:`DaqpDirect.address`).

    Returns:
        ``(pi, pf)``: ``[N, A, P, C, reading, curv_mode, identity, solver]`` and the integer
            arrays flattened in order (int64); the float arrays flattened in order.
    """
    offsets, pair_arms, _, _, prim_body, _ = ints
    head = [int(offsets[-1]), offsets.shape[0] - 1, pair_arms.shape[0], prim_body.shape[0],
            *scalars]
    pi = np.concatenate([np.asarray(head, dtype=np.int64)]
                        + [np.asarray(a, dtype=np.int64).ravel() for a in ints])
    pf = np.concatenate([np.atleast_1d(np.asarray(a, dtype=float)).ravel() for a in floats])
    return pi, pf


@njit(cache=True)
def filter_packed(q, qd, M, bias, grad, phi, phidot, curv_given, pi, pf, wf, wi
                  ):  # pragma: no cover - compiled
    """Run :func:`assemble_into` with packed constants and DAQP's arrays in two buffers.

    The constants as :func:`pack_filter` packs them, DAQP's arrays in the two buffers of
    :class:`DaqpDirect`: 12 arguments instead of 39 (numba's dispatch costs per argument).

    Args:
        q (ndarray): The State's ``q``, ``(N,)``; ``qd``, ``M``, ``grad``, ``phi`` and
            ``phidot`` likewise, with ``bias = h - d`` (see :func:`assemble_into`).
        qd (ndarray): ``(N,)``.
        M (ndarray): ``(N, N)``.
        bias (ndarray): ``(N,)``.
        grad (ndarray): ``(P, N)``.
        phi (ndarray): ``(P,)``.
        phidot (ndarray): ``(P,)``.
        curv_given (ndarray): Curvature terms of the rows (``CURV_GIVEN``) [m/s^2].
        pi (ndarray): Packed integers (:func:`pack_filter`).
        pf (ndarray): Packed floats (:func:`pack_filter`).
        wf (ndarray): :attr:`DaqpDirect.wf`, written.
        wi (ndarray): :attr:`DaqpDirect.wi`, written.

    Returns:
        summary (tuple): That of :func:`assemble_into`, then DAQP's exit flag and
            iterations (0, 0: not solved: slack, not finite, or the solver's address 0,
            which benchmarks use to time the assembly alone); with flag 1 the torque
            ``u = u_nom + delta`` and ``delta`` follow ``h`` in ``out`` and ``Vdot``
            includes ``qd^T delta``.
    """
    n, na, npr, nc = pi[_H_N], pi[_H_A], pi[_H_P], pi[_H_C]
    offsets, o = _take(pi, N_HEAD, na + 1)
    pair_arms, o = _take(pi, o, 2 * npr)
    kinds, o = _take(pi, o, na)
    prim0, o = _take(pi, o, na + 1)
    prim_body, o = _take(pi, o, nc)
    pair_prims, o = _take(pi, o, 2 * npr)
    q_goal, f = _take(pf, 0, n)
    r0, f = _take(pf, f, npr)
    tau, f = _take(pf, f, n)
    k_p, f = _take(pf, f, na)
    mu_o, f = _take(pf, f, na)
    k_v, f = _take(pf, f, n)
    alphas, f = _take(pf, f, 2)
    R, f = _take(pf, f, npr)
    lengths, f = _take(pf, f, n)
    bases, f = _take(pf, f, 3 * na)
    place, f = _take(pf, f, 16 * n)
    axes, f = _take(pf, f, 3 * n)
    s_bases, f = _take(pf, f, 16 * na)
    prim_a, f = _take(pf, f, 3 * nc)
    prim_b, f = _take(pf, f, 3 * nc)
    p1 = max(npr, 1)
    m = n + p1
    H, w = _take(wf, 0, n * n)
    A, w = _take(wf, w, p1 * n)
    bu, w = _take(wf, w, m)
    bl, w = _take(wf, w, m)
    out = wf[w + m + 2 * n:w + m + 2 * n + 4 * n + npr]  # after f, x, lam
    V, Vdot, n_rows, slack, finite, negative = assemble_into(
        q, qd, M, bias, grad, phi, phidot, R, q_goal, r0, tau, offsets, k_p, mu_o, k_v,
        pi[_H_READING], alphas[0], alphas[1], pi[_H_CURV], pi[_H_IDENTITY] != 0, lengths,
        bases.reshape((na, 3)), pair_arms.reshape((npr, 2)), kinds, prim0,
        place.reshape((n, 4, 4)), axes.reshape((n, 3)), s_bases.reshape((na, 4, 4)), prim_body,
        prim_a.reshape((nc, 3)), prim_b.reshape((nc, 3)), pair_prims.reshape((npr, 2)),
        curv_given, H.reshape((n, n)), A.reshape((p1, n)), bu, bl, wi[_SENSE0:],
        wi[:_RES0], out)
    flag = 0
    iters = 0
    if finite and not slack and pi[_H_SOLVER] != 0:  # DAQP's C entry, on the arrays
        _call_c3(pi[_H_SOLVER], wi[_RES0:].ctypes.data, wi.ctypes.data,  # type: ignore[call-arg]
                 wi[_SET0:].ctypes.data)
        flag = wi[_RES0 + _R_EXITFLAG]
        iters = wi[_RES0 + _R_ITER]
        if flag == 1:  # u = u_nom + delta, and delta's share of Vdot
            x = wf[w + n:w + 2 * n]  # after f
            for j in range(n):
                out[2 * n + npr + j] = out[n + j] + x[j]
                out[3 * n + npr + j] = x[j]
                Vdot += qd[j] * x[j]
    return V, Vdot, n_rows, slack, finite, negative, flag, iters


class DaqpDirect:
    """DAQP's C entry ``daqp_quadprog`` on preallocated arrays (see the module text).

    Args:
        n: Joints ``N``.
        n_pairs: Pairs ``P``.

    Attributes:
        ok: Whether the direct entry reproduced ``daqp.solve`` on construction.
    """

    def __init__(self, n: int, n_pairs: int) -> None:
        import daqp

        lib = ctypes.CDLL(daqp.__file__)
        self._quadprog = lib.daqp_quadprog
        self._quadprog.argtypes = [ctypes.c_void_p] * 3
        self._quadprog.restype = None
        p1 = max(n_pairs, 1)
        m = n + p1
        # one float buffer (H, rows, bounds, f, x, lam, then the kernel's outputs) and one
        # int32 buffer (the DAQPProblem struct, then sense): two arguments for the kernel
        sizes = (n * n, p1 * n, m, m, n, n, m, 4 * n + n_pairs)
        cuts = np.cumsum((0,) + sizes)
        self.wf = np.zeros(int(cuts[-1]))
        self.H, self.A, self.bu, self.bl, self.f, self.x, self.lam, self.out = (
            self.wf[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True))
        self.H = self.H.reshape(n, n)
        self.A = self.A.reshape(p1, n)
        self.wi = np.zeros(_SENSE0 + m, dtype=np.int32)
        self.prob32 = self.wi[:_RES0]
        self.sense = self.wi[_SENSE0:]
        self._prob = self.prob32.view(np.int64)
        self._res = self.wi[_RES0:_SET0].view(np.int64)
        self._settings = self.wi[_SET0:_SENSE0]
        lib.daqp_default_settings.argtypes = [ctypes.c_void_p]
        lib.daqp_default_settings.restype = None
        lib.daqp_default_settings(self._settings.ctypes.data)
        ptr = [a.ctypes.data for a in (self.H, self.f, self.A, self.bu, self.bl, self.sense)]
        self._prob[2:8] = ptr
        self._res[0], self._res[1] = self.x.ctypes.data, self.lam.ctypes.data
        self.prob32[_P_N] = n
        self._res32 = self.wi[_RES0:_SET0]
        self._args = tuple(ctypes.c_void_p(a.ctypes.data)
                           for a in (self._res, self._prob, self._settings))
        #: the address of ``daqp_quadprog``, for :func:`filter_packed`
        self.address = int(ctypes.cast(self._quadprog, ctypes.c_void_p).value or 0)
        known = importlib.metadata.version("daqp").startswith(KNOWN_VERSIONS)
        self.ok = known and self._check(daqp, n)

    def solve(self) -> tuple[int, int]:
        """Solve the problem in the arrays (``n``, ``m``, ``ms`` set in :attr:`prob32`).

        Returns:
            ``(exitflag, iterations)``; the solution is in :attr:`x`.
        """
        self._quadprog(*self._args)
        return int(self._res32[_R_EXITFLAG]), int(self._res32[_R_ITER])

    def _check(self, daqp: Any, n: int) -> bool:
        """Solve a problem with a box and an active row both ways; True if identical."""
        rng = np.random.default_rng(0)
        B = rng.normal(size=(n, n))
        H = B @ B.T + n * np.eye(n)
        a = rng.normal(size=n)
        a /= np.linalg.norm(a)
        lo, hi = -np.full(n, 50.0), np.full(n, 50.0)
        c = 1.0
        x_ref, _, flag_ref, info = daqp.solve(H, np.zeros(n), a[None, :],
                                              np.concatenate((hi, [np.inf])),
                                              np.concatenate((lo, [c])))
        self.H[:] = H
        self.A[0] = a
        self.bu[:n + 1] = np.concatenate((hi, [np.inf]))
        self.bl[:n + 1] = np.concatenate((lo, [c]))
        self.sense[:] = 0
        self.prob32[_P_M], self.prob32[_P_MS] = n + 1, n
        flag, iters = self.solve()
        return bool(flag == flag_ref == 1 and iters == int(info["iterations"])
                    and np.array_equal(self.x, np.asarray(x_ref)))
