"""The compiled path of ``CooperativeController.step``: one numba call per control step.

:meth:`StepLoop.step <coavoid.control.loop.StepLoop.step>` (the reference) validates in
Python, builds a :class:`~coavoid.model.cell.State`, calls the law and builds a frozen
:class:`~coavoid.control.loop.StepResult`: about 200 us, nearly all of it interpreter
overhead.  :class:`FastStep` does the same step in one compiled call,
:func:`step_kernel`, on buffers allocated once per controller:

1. the lengths and finiteness of ``q``, ``q_dot`` and ``dt`` (a failure returns a code,
   and Python raises the reference's :class:`~coavoid.errors.InputError`);
2. ``z += dt zdot`` and the compensated clock (the first call after a reset starts
   them at ``initial_internal(q_dot)`` and 0);
3. the State, written into the buffers
   (:func:`~coavoid.model.planar_state_into.planar_state_into` for a ``fast``
   cell, :func:`~coavoid.model.cell_kernels.chain_state_into` for other compiled chains,
   both without allocation);
4. the collision-set check (some ``phi_k <= r_k``, or a NaN distance: a code, and the
   reference's :class:`~coavoid.errors.CollisionSetError`);
5. the law (:func:`~coavoid.control.cooperative.law.law_into` with the reference's BLAS
   dot products, so it gives the reference's numbers for the same State), ``tau = u + G`` and the
   finiteness of ``tau``, ``V`` and ``Vdot`` (a code, and
   :class:`~coavoid.errors.NonFiniteTorqueError`);
6. on success the loop's new values are committed; on any failure nothing is.

The detour supervisor stays the one Python implementation
(:mod:`coavoid.control.cooperative.supervisor`): the kernel evaluates the compiled
predicate :func:`~coavoid.control.cooperative.trigger.supervisor_may_act` (False only
where ``supervise`` would do nothing) and, where it is True, leaves the commit to
Python, which runs ``supervise`` on a State and output made of views of the buffers
and, when a goal switches, evaluates the law again (:func:`law_kernel`) before it
commits (:func:`commit_kernel`).

Every array argument costs numba about 0.2 us to unbox (a tuple of arrays about 0.7 us
per array), so everything (parameters, loop state, State, law workspace) lives in two
flat arrays, ``F`` (float64) and ``I`` (int64), whose segment table is at the head of
``I``; the kernels cut their views out of them.  The result of a step is a
:class:`LiveStepResult`: its fields read those buffers, so they are valid until the next
``step`` (see :class:`LiveStepResult`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from coavoid.control.base import ControlOutput, supervisor_changed
from coavoid.control.cooperative.law import (
    ARM_SDWELL,
    ARM_SERR,
    N_PAIR_ROWS,
    N_SCRATCH,
    PAIR_R,
    PAIR_RMAX,
    LawParams,
    LawState,
    LawWork,
    law_into,
    z_base,
)
from coavoid.control.cooperative.trigger import TriggerParams, supervisor_may_act
from coavoid.control.loop import VDOT_TOL, StepResult, _refuse_output, _refuse_state, _vector
from coavoid.errors import InputError
from coavoid.model.cell import State
from coavoid.model.cell_kernels import chain_state_into, chain_work
from coavoid.model.planar_state_into import (
    N_AP,
    N_JP,
    N_WJ,
    WA_EEX,
    WA_EEY,
    planar_pack,
    planar_state_into,
    planar_views,
    planar_work_size,
)

if TYPE_CHECKING:
    from coavoid.control.cooperative.controller import CooperativeController
    from coavoid.model.cell import Cell

__all__ = ["FastStep", "LiveStepResult", "commit_kernel", "law_kernel", "step_kernel",
           "supports"]

# --- status codes of the kernels ----------------------------------------------------------
OK = 0
"""The step succeeded (committed unless the supervisor runs)."""
BAD_INPUT = 1
"""``q`` or ``q_dot`` has the wrong length or a non-finite value."""
BAD_DT = 2
"""``dt`` is not finite and > 0."""
COLLISION_SET = 3
"""Some pair has ``phi <= r`` (or a NaN distance); the law was not evaluated."""
NON_FINITE = 4
"""``tau``, ``V`` or ``Vdot`` is not finite."""
SUPERVISE = 8
"""Added to :data:`OK` or :data:`NON_FINITE` when the detour supervisor may act
(:func:`~coavoid.control.cooperative.trigger.supervisor_may_act`): nothing is committed,
Python runs ``supervise`` first."""

# --- float segments of F ------------------------------------------------------------------
# (the first nine, up to F_EPSAMP, are the result block each step copies: see FastStep.step)
(F_OUT, F_TAU, F_U, F_G, F_PHI, F_W, F_UA, F_UEPS, F_EPSAMP, F_Q, F_QD, F_Z, F_ZDOT, F_ZW,
 F_CLOCK, F_M, F_H, F_GRAD, F_PHIDOT, F_TANGENT, F_WITNESS, F_UO, F_UD, F_VA, F_DVA,
 F_COEF, F_ZDOTW, F_TMP, F_SCRATCH, F_QGOAL, F_KV, F_ARM, F_PAIR, F_D, F_WGIVEN,
 F_LEN, F_MASS, F_COM, F_INER, F_PBASES, F_PGRAV, F_PLACE, F_AXES, F_SBASES, F_SMASS,
 F_LEVERS, F_SINER, F_SGRAV, F_ALOC, F_BLOC, F_RAD, F_CULL, F_TRIG, F_PWORK,
 F_CP0, F_CP1, F_CJ0, F_CJ1, F_FR, F_FO, F_FJV, F_FJW, F_WAX, F_SC, F_DW, F_TSPEED, F_NEED,
 F_VEL, F_GEO, F_HL) = range(70)
N_F = 70
N_RESULT = F_EPSAMP + 1
"""The segments of the result block (``F_OUT`` to ``F_EPSAMP``, contiguous)."""
# F_CLOCK: committed t, tc, started (0/1); F_OUT: this step's t, tc, V, Vdot, pair index
CLOCK_T, CLOCK_TC, CLOCK_STARTED = range(3)
OUT_T, OUT_TC, OUT_V, OUT_VDOT, OUT_K = range(5)

# --- int segments of I (after the float table), then the header ---------------------------
(I_OFFSETS, I_PAIRARMS, I_KINDS, I_PRIM0, I_BODY0, I_PRIMBODY, I_PAIRPRIMS, I_BRANCH,
 I_NARROW, I_COLS) = range(10)
N_I = 10
HEAD = 2 * (N_F + N_I)
"""Index of the header in ``I`` (after the table of ``(start, length)`` per segment)."""
(H_MODE, H_KIND, H_READING, H_DETECTOR, H_N, H_P, H_A, H_TRIGGER) = range(8)
N_H = 8
MODE_PLANAR, MODE_CHAIN = 0, 1


@njit(inline="always")
def _f(F, I, s):  # pragma: no cover - compiled
    """Return float segment ``s`` of ``F`` (a 1-D view)."""
    return F[I[2 * s]:I[2 * s] + I[2 * s + 1]]


@njit(inline="always")
def _i(I, s):  # pragma: no cover - compiled
    """Return int segment ``s`` of ``I`` (a 1-D view)."""
    b = 2 * (N_F + s)
    return I[I[b]:I[b] + I[b + 1]]


@njit(cache=True)
def law_kernel(F, I):  # pragma: no cover - compiled
    """Evaluate the law at the State in the buffers and ``z = F_ZW``; ``tau = u + G``.

    The law of :func:`step_kernel`, and the second evaluation after a goal switch
    (compiled once for both).

    Args:
        F (ndarray): The float buffers.
        I (ndarray): The int buffers.

    Returns:
        code (int): :data:`OK` or :data:`NON_FINITE`.
    """
    n = I[HEAD + H_N]
    n_pairs = I[HEAD + H_P]
    n_arms = I[HEAD + H_A]
    p = LawParams(I[HEAD + H_KIND], I[HEAD + H_READING], I[HEAD + H_DETECTOR],
                  _i(I, I_OFFSETS), _i(I, I_PAIRARMS).reshape((n_pairs, 2)), _f(F, I, F_QGOAL),
                  _f(F, I, F_KV), _f(F, I, F_ARM).reshape((10, n_arms)),
                  _f(F, I, F_PAIR).reshape((N_PAIR_ROWS, n_pairs)))
    s = LawState(_f(F, I, F_Q), _f(F, I, F_QD), _f(F, I, F_M).reshape((n, n)),
                 _f(F, I, F_PHI), _f(F, I, F_GRAD).reshape((n_pairs, n)), _f(F, I, F_PHIDOT),
                 _f(F, I, F_TANGENT).reshape((n_pairs, n)))
    scratch = _f(F, I, F_SCRATCH)
    w = LawWork(_f(F, I, F_U), _f(F, I, F_UO), _f(F, I, F_UA), _f(F, I, F_UD),
                _f(F, I, F_UEPS), _f(F, I, F_W), _f(F, I, F_VA), _f(F, I, F_DVA),
                _f(F, I, F_COEF), _f(F, I, F_EPSAMP), _f(F, I, F_ZDOTW), _f(F, I, F_TMP),
                scratch.reshape((N_SCRATCH, scratch.shape[0] // N_SCRATCH)))
    V, Vdot = law_into(p, s, _f(F, I, F_ZW), _f(F, I, F_D), _i(I, I_BRANCH),
                       _f(F, I, F_WGIVEN), True, w)
    out = _f(F, I, F_OUT)
    out[OUT_V] = V
    out[OUT_VDOT] = Vdot
    tau = _f(F, I, F_TAU)
    u = _f(F, I, F_U)
    G = _f(F, I, F_G)
    ok = np.isfinite(V) and np.isfinite(Vdot)
    for j in range(n):
        tau[j] = u[j] + G[j]
        if not np.isfinite(tau[j]):
            ok = False
    return OK if ok else NON_FINITE


@njit(inline="always")
def _commit(F, I):  # pragma: no cover - compiled
    """Make this step's ``z``, ``zdot`` and clock the loop's."""
    z = _f(F, I, F_Z)
    zw = _f(F, I, F_ZW)
    zdot = _f(F, I, F_ZDOT)
    zdotw = _f(F, I, F_ZDOTW)
    for i in range(z.shape[0]):
        z[i] = zw[i]
        zdot[i] = zdotw[i]
    clock = _f(F, I, F_CLOCK)
    out = _f(F, I, F_OUT)
    clock[CLOCK_T] = out[OUT_T]
    clock[CLOCK_TC] = out[OUT_TC]
    clock[CLOCK_STARTED] = 1.0


@njit(cache=True)
def _state_into(F, I):  # pragma: no cover - compiled
    """Compute the State at ``(F_Q, F_QD)`` into its buffers."""
    n = I[HEAD + H_N]
    n_pairs = I[HEAD + H_P]
    n_arms = I[HEAD + H_A]
    q = _f(F, I, F_Q)
    qd = _f(F, I, F_QD)
    pair_arms = _i(I, I_PAIRARMS).reshape((n_pairs, 2))
    if I[HEAD + H_MODE] == MODE_PLANAR:  # no allocation: straight into the buffers
        offsets = _i(I, I_OFFSETS)
        pw = _f(F, I, F_PWORK)  # the packed tables (jp, ap), then the workspace
        jp = pw[:N_JP * n].reshape((N_JP, n))
        ap = pw[N_JP * n:N_JP * n + N_AP * n_arms].reshape((N_AP, n_arms))
        wj, pts, wa, eeJ, sq, dM = planar_views(pw[N_JP * n + N_AP * n_arms:], offsets, N_WJ)
        planar_state_into(q, qd, offsets, pair_arms, jp, ap, _f(F, I, F_M).reshape((n, n)),
                          _f(F, I, F_H), _f(F, I, F_G), _f(F, I, F_PHI),
                          _f(F, I, F_GRAD).reshape((n_pairs, n)), _f(F, I, F_PHIDOT),
                          _f(F, I, F_TANGENT).reshape((n_pairs, n)), wj, pts, wa, eeJ, sq, dM)
        witness = _f(F, I, F_WITNESS)  # (P, 2, 3): the end effectors, z = 0
        for k in range(n_pairs):
            for side in range(2):
                a = pair_arms[k, side]
                witness[6 * k + 3 * side] = wa[WA_EEX, a]
                witness[6 * k + 3 * side + 1] = wa[WA_EEY, a]
                witness[6 * k + 3 * side + 2] = 0.0
    else:
        planar = (_f(F, I, F_LEN), _f(F, I, F_MASS), _f(F, I, F_COM), _f(F, I, F_INER),
                  _f(F, I, F_PBASES).reshape((n_arms, 3)),
                  _f(F, I, F_PGRAV).reshape((n_arms, 2)))
        serial = (_f(F, I, F_PLACE).reshape((n, 4, 4)), _f(F, I, F_AXES).reshape((n, 3)),
                  _f(F, I, F_SBASES).reshape((n_arms, 4, 4)), _f(F, I, F_SMASS),
                  _f(F, I, F_LEVERS).reshape((n, 3)), _f(F, I, F_SINER).reshape((n, 3, 3)),
                  _f(F, I, F_SGRAV).reshape((n_arms, 3)))
        c = _f(F, I, F_RAD).shape[0]
        n_bodies = _i(I, I_BODY0)[n_arms]
        fjv = _f(F, I, F_FJV)
        m_max = fjv.shape[0] // (3 * n_bodies) if n_bodies else 0
        dw = _f(F, I, F_DW)
        flags = _i(I, I_NARROW).view(np.bool_)  # narrow, rows, used (see FastStep)
        ws = ((_f(F, I, F_M).reshape((n, n)), _f(F, I, F_H), _f(F, I, F_G),
               _f(F, I, F_CP0).reshape((c, 3)), _f(F, I, F_CP1).reshape((c, 3)),
               _f(F, I, F_CJ0).reshape((c, 3, n)), _f(F, I, F_CJ1).reshape((c, 3, n))),
              (_f(F, I, F_FR).reshape((n_bodies, 3, 3)), _f(F, I, F_FO).reshape((n_bodies, 3)),
               fjv.reshape((n_bodies, 3, m_max)),
               _f(F, I, F_FJW).reshape((n_bodies, 3, m_max)), _f(F, I, F_WAX).reshape((n, 3)),
               _f(F, I, F_SC).reshape((4, 3, 3)), dw.reshape((dw.shape[0] // 3, 3)),
               _i(I, I_COLS).reshape((n_pairs, 4))),
              (_f(F, I, F_PHI), _f(F, I, F_GRAD).reshape((n_pairs, n)), _f(F, I, F_PHIDOT),
               _f(F, I, F_TANGENT).reshape((n_pairs, n)),
               _f(F, I, F_WITNESS).reshape((n_pairs, 2, 3)), flags[:n_pairs],
               flags[n_pairs:2 * n_pairs], _f(F, I, F_TSPEED), _f(F, I, F_NEED),
               _f(F, I, F_VEL).reshape((2, c, 3)), _f(F, I, F_GEO).reshape((n_pairs, 8)),
               _f(F, I, F_HL), flags[2 * n_pairs:2 * n_pairs + c]))
        chain_state_into(
            q, qd, _i(I, I_OFFSETS), _i(I, I_KINDS), _i(I, I_PRIM0), _i(I, I_BODY0), planar,
            serial, _i(I, I_PRIMBODY), _f(F, I, F_ALOC).reshape((c, 3)),
            _f(F, I, F_BLOC).reshape((c, 3)), _f(F, I, F_RAD),
            _i(I, I_PAIRPRIMS).reshape((n_pairs, 2)), _f(F, I, F_CULL), ws)


@njit(inline="always")
def _may_supervise(F, I):  # pragma: no cover - compiled
    """:func:`~coavoid.control.cooperative.trigger.supervisor_may_act` at this step."""
    n_pairs = I[HEAD + H_P]
    n_arms = I[HEAD + H_A]
    arm = _f(F, I, F_ARM).reshape((10, n_arms))
    trig = _f(F, I, F_TRIG)
    p = TriggerParams(I[HEAD + H_TRIGGER], _i(I, I_OFFSETS),
                      _i(I, I_PAIRARMS).reshape((n_pairs, 2)),
                      _f(F, I, F_PAIR)[PAIR_RMAX * n_pairs:(PAIR_RMAX + 1) * n_pairs],
                      _f(F, I, F_QGOAL), arm[ARM_SDWELL], arm[ARM_SERR], trig[0], trig[1])
    return supervisor_may_act(p, _f(F, I, F_OUT)[OUT_T], _f(F, I, F_Q), _f(F, I, F_PHI),
                              _f(F, I, F_ZW))


@njit(cache=True)
def step_kernel(q, qd, dt, F, I):  # pragma: no cover - compiled
    """Run one control step on the buffers (module docstring, steps 1-6).

    Args:
        q (ndarray): Joint angles [rad], ``(N,)`` float64.
        qd (ndarray): Joint rates [rad/s], ``(N,)`` float64.
        dt (float): Time since the previous step [s].
        F (ndarray): The float buffers (:class:`FastStep`).
        I (ndarray): The int buffers and the segment table.

    Returns:
        code (int): :data:`OK`, :data:`BAD_INPUT`, :data:`BAD_DT`, :data:`COLLISION_SET`
            or :data:`NON_FINITE`, plus :data:`SUPERVISE` when the detour supervisor may
            act (then nothing is committed: Python runs it, then :func:`commit_kernel`).
    """
    n = I[HEAD + H_N]
    if q.shape[0] != n or qd.shape[0] != n:
        return BAD_INPUT
    for j in range(n):
        if not (np.isfinite(q[j]) and np.isfinite(qd[j])):
            return BAD_INPUT
    if not (np.isfinite(dt) and dt > 0.0):
        return BAD_DT
    Q = _f(F, I, F_Q)
    QD = _f(F, I, F_QD)
    for j in range(n):
        Q[j] = q[j]
        QD[j] = qd[j]
    clock = _f(F, I, F_CLOCK)
    out = _f(F, I, F_OUT)
    zw = _f(F, I, F_ZW)
    if clock[CLOCK_STARTED] == 0.0:  # initial_internal(qd): filtered speeds = qd
        zw[:] = 0.0
        offsets = _i(I, I_OFFSETS)
        for a in range(offsets.shape[0] - 1):
            zb = z_base(offsets[a], a)
            for j in range(offsets[a + 1] - offsets[a]):
                zw[zb + j] = qd[offsets[a] + j]
        out[OUT_T] = 0.0
        out[OUT_TC] = 0.0
    else:
        z = _f(F, I, F_Z)
        zdot = _f(F, I, F_ZDOT)
        for i in range(zw.shape[0]):
            zw[i] = z[i] + dt * zdot[i]
        # the reference's compensated sum (the clock is k dt to round-off after k steps)
        t = clock[CLOCK_T]
        y = dt - clock[CLOCK_TC]
        t_new = t + y
        out[OUT_TC] = (t_new - t) - y
        out[OUT_T] = t_new
    _state_into(F, I)
    n_pairs = I[HEAD + H_P]
    k = -1
    if n_pairs:
        phi = _f(F, I, F_PHI)
        r = _f(F, I, F_PAIR)[PAIR_R * n_pairs:(PAIR_R + 1) * n_pairs]
        k = 0
        inside = False
        for kk in range(n_pairs):
            if not phi[kk] > r[kk]:  # also NaN
                inside = True
            if phi[kk] < phi[k]:
                k = kk
        if inside:
            return COLLISION_SET
    out[OUT_K] = k
    code = law_kernel(F, I)
    if I[HEAD + H_TRIGGER] != 0 and _may_supervise(F, I):
        return code + SUPERVISE
    if code == OK:
        _commit(F, I)
    return code


@njit(cache=True)
def commit_kernel(F, I):  # pragma: no cover - compiled
    """Commit this step's ``z``, ``zdot`` and clock (after the supervisor).

    Args:
        F (ndarray): The float buffers.
        I (ndarray): The int buffers.
    """
    _commit(F, I)


def supports(cell: Cell) -> bool:
    """Whether the compiled step serves ``cell``.

    Args:
        cell: The controller's cell.

    Returns:
        True for a ``fast`` planar cell and for a cell of compiled chains (planar arms,
        plain revolute URDF chains) with capsule and end-effector pairs; False with
        convex meshes or an arm without a compiled kernel.
    """
    return bool(cell.fast or (cell._chain is not None and not cell._mesh_k.size))


class _Layout:
    """Collects named segments into the two flat buffers."""

    def __init__(self) -> None:
        self.f: dict[int, np.ndarray] = {}
        self.i: dict[int, np.ndarray] = {}

    def build(self, header: list[int]) -> tuple[np.ndarray, np.ndarray]:
        table = np.zeros(HEAD + N_H, dtype=np.int64)
        start = 0
        for s in range(N_F):
            a = np.ravel(self.f.get(s, np.zeros(0)))
            table[2 * s], table[2 * s + 1] = start, a.size
            start += a.size
        F = np.zeros(start)
        for s, a in self.f.items():
            F[table[2 * s]:table[2 * s] + table[2 * s + 1]] = np.ravel(a)
        start = table.size
        for s in range(N_I):
            a = np.ravel(self.i.get(s, np.zeros(0, dtype=np.int64)))
            table[2 * (N_F + s)], table[2 * (N_F + s) + 1] = start, a.size
            start += a.size
        I = np.zeros(start, dtype=np.int64)
        I[:table.size] = table
        for s, a in self.i.items():
            b = 2 * (N_F + s)
            I[I[b]:I[b] + I[b + 1]] = np.ravel(a)
        I[HEAD:HEAD + N_H] = header
        return F, I


class FastStep:
    """The buffers and the Python side of the compiled step of one controller.

    Built once per controller (:class:`CooperativeController
    <coavoid.control.cooperative.controller.CooperativeController>` builds it when
    :func:`supports` holds and ``fast_step`` is on); it holds the loop's state (``z``,
    the clock, the rate of the last call) in its buffers.

    Args:
        ctrl: The controller.
    """

    def __init__(self, ctrl: CooperativeController) -> None:
        cell = ctrl.cell
        law = ctrl.compiled_law()
        n, P, A = cell.n_dof, cell.n_pairs, cell.n_arms
        n_int = ctrl.n_internal
        m_max = int(np.max(np.diff(cell.offsets)))
        lay = _Layout()
        f = lay.f
        for s, size in ((F_Q, n), (F_QD, n), (F_Z, n_int), (F_ZDOT, n_int), (F_ZW, n_int),
                        (F_CLOCK, 3), (F_OUT, 5), (F_M, n * n), (F_H, n), (F_G, n),
                        (F_PHI, P), (F_GRAD, P * n), (F_PHIDOT, P), (F_TANGENT, P * n),
                        (F_WITNESS, P * 6), (F_TAU, n), (F_U, n), (F_UO, n), (F_UA, n),
                        (F_UD, n), (F_UEPS, n), (F_W, P), (F_VA, P), (F_DVA, P), (F_COEF, P),
                        (F_EPSAMP, A), (F_ZDOTW, n_int), (F_TMP, n),
                        (F_SCRATCH, N_SCRATCH * m_max), (F_D, n), (F_WGIVEN, P)):
            f[s] = np.zeros(size)
        f[F_QGOAL], f[F_KV], f[F_ARM], f[F_PAIR] = law.q_goal, law.k_v, law.arm, law.pair
        ints = lay.i
        ints[I_OFFSETS] = cell.offsets
        ints[I_PAIRARMS] = cell.pair_arms
        ints[I_BRANCH] = np.full(P, -1, dtype=np.int64)  # BRANCH_NATURAL
        ints[I_NARROW] = np.zeros(P, dtype=np.int64)
        if cell.fast:
            mode = MODE_PLANAR
            jp, ap = planar_pack(cell.kernel_args())
            f[F_PWORK] = np.concatenate((jp.ravel(), ap.ravel(),
                                         np.zeros(planar_work_size(m_max, A, n, N_WJ))))
        else:
            mode = MODE_CHAIN
            assert cell._chain is not None
            (_, kinds, prim0, body0, planar, serial, bodies, a_loc, b_loc, rad,
             pair_prims) = cell._chain
            f[F_LEN], f[F_MASS], f[F_COM], f[F_INER], f[F_PBASES], f[F_PGRAV] = planar
            (f[F_PLACE], f[F_AXES], f[F_SBASES], f[F_SMASS], f[F_LEVERS], f[F_SINER],
             f[F_SGRAV]) = serial
            f[F_ALOC], f[F_BLOC], f[F_RAD] = a_loc, b_loc, rad
            f[F_CULL] = cell.R if cell.broad_phase else np.full(P, np.inf)
            ints[I_KINDS], ints[I_PRIM0], ints[I_BODY0] = kinds, prim0, body0
            ints[I_PRIMBODY], ints[I_PAIRPRIMS] = bodies, pair_prims
            # chain_state_into's workspace (chain_work's arrays: their shapes, the
            # column ranges and need = inf), cut from the buffers by _state_into; the
            # narrow, rows and used flags are bools viewed in I_NARROW
            (_, _, _, f[F_CP0], f[F_CP1], f[F_CJ0], f[F_CJ1]), fr, pr = chain_work(
                n, cell._chain[0], prim0, body0, pair_prims)
            (f[F_FR], f[F_FO], f[F_FJV], f[F_FJW], f[F_WAX], f[F_SC], f[F_DW],
             ints[I_COLS]) = fr
            f[F_TSPEED], f[F_NEED], f[F_VEL], f[F_GEO], f[F_HL] = pr[7:12]
            ints[I_NARROW] = np.zeros((2 * P + len(rad) + 7) // 8, dtype=np.int64)
        trigger = ctrl.trigger_params()
        f[F_TRIG] = np.array([trigger.detour_tol, trigger.detour_timeout])
        self.F, self.I = lay.build([mode, law.kind, law.reading, law.detector, n, P, A,
                                    trigger.mode])
        self.ctrl = ctrl
        self.n, self.n_pairs, self.chain = n, P, mode == MODE_CHAIN
        self.names = cell.pair_names()
        self.kind = ctrl.kind
        self.gen = 0
        """Incremented by every call that writes the buffers (results of older ones are
        stale)."""
        self.v = {s: self._view(s) for s in range(N_F)}
        v = self.v
        self.M = v[F_M].reshape(n, n)
        self.grad = v[F_GRAD].reshape(P, n)
        self.tangent = v[F_TANGENT].reshape(P, n)
        self.witness = v[F_WITNESS].reshape(P, 2, 3)
        b = 2 * (N_F + I_NARROW)
        narrow = self.I[self.I[b]:self.I[b] + self.I[b + 1]]
        self.clock, self.out = v[F_CLOCK], v[F_OUT]
        b0 = int(self.I[0])
        b1 = int(self.I[2 * F_EPSAMP] + self.I[2 * F_EPSAMP + 1])
        self.block = self.F[b0:b1]
        """The result block, copied into every result."""
        self.fields = {name: slice(int(self.I[2 * seg]) - b0,
                                   int(self.I[2 * seg] + self.I[2 * seg + 1]) - b0)
                       for name, seg in _RESULT_ARRAYS.items()}
        """The slice of each array field in the result block."""
        self.r = v[F_PAIR].reshape(N_PAIR_ROWS, P)[PAIR_R]
        self._narrow_bool = narrow.view(bool)[:P] if self.chain else None
        self._state = State(v[F_Q], v[F_QD], self.M, v[F_H], v[F_G], v[F_PHI], self.grad,
                            v[F_PHIDOT], self.tangent, self.witness, self._narrow_bool, None)
        self._output = ControlOutput(v[F_U], v[F_UO], v[F_UA], v[F_UD], v[F_UEPS], v[F_W],
                                     v[F_VA], v[F_DVA], 0.0, 0.0, v[F_ZDOTW], v[F_EPSAMP])

    def _view(self, s: int) -> np.ndarray:
        start, size = int(self.I[2 * s]), int(self.I[2 * s + 1])
        return self.F[start:start + size]

    # --- loop state ------------------------------------------------------------------------

    def clear(self) -> None:
        """Restart the loop (the next step starts the clock and ``z`` afresh)."""
        self.clock[:] = 0.0

    def export(self) -> dict[str, Any] | None:
        """Return the loop's state in the reference's form (``StepLoop._loop``).

        Returns:
            ``None`` before the first step, else the dict the reference path keeps.
        """
        if self.clock[CLOCK_STARTED] == 0.0:
            return None
        return {"z": self.v[F_Z].copy(), "t": float(self.clock[CLOCK_T]),
                "tc": float(self.clock[CLOCK_TC]), "zdot": self.v[F_ZDOT].copy(),
                "names": self.names, "0": np.zeros(self.n)}

    def load(self, loop: dict[str, Any] | None) -> None:
        """Take the loop's state from the reference's form (see :meth:`export`).

        Args:
            loop: ``StepLoop._loop`` (``None``: not started).
        """
        if loop is None:
            self.clear()
            return
        self.v[F_Z][:] = loop["z"]
        self.v[F_ZDOT][:] = loop["zdot"]
        self.clock[:] = (loop["t"], loop["tc"], 1.0)

    def internal(self) -> np.ndarray | None:
        """Return a copy of the loop's ``z`` (``None`` before the first step)."""
        return None if self.clock[CLOCK_STARTED] == 0.0 else self.v[F_Z].copy()

    # --- the step --------------------------------------------------------------------------

    def step(self, q: Any, q_dot: Any, dt: Any) -> LiveStepResult:
        """Run one compiled control step (the contract of ``StepLoop.step``).

        Args:
            q: Joint angles [rad], ``(N,)``.
            q_dot: Joint rates [rad/s], ``(N,)``.
            dt: Time since the previous step [s].

        Returns:
            The step's :class:`LiveStepResult` (valid until the next step).

        Raises:
            InputError: As the reference, with its messages.
            CollisionSetError: As the reference.
            NonFiniteTorqueError: As the reference.
        """
        self.gen += 1
        try:  # the kernel takes float64 vectors of unit stride and a float dt, nothing else
            code = _run(q, q_dot, dt, self.F, self.I)
        except TypeError:  # anything else is converted, or refused as the reference does
            q, q_dot, dt = self._canonical(q, q_dot, dt)
            code = step_kernel(q, q_dot, dt, self.F, self.I)
        events: tuple[str, ...] = ()
        if code:
            if code >= SUPERVISE:  # as the reference: the supervisor runs before the
                # torque's finiteness is judged
                code -= SUPERVISE
                changed, events = self._supervise()
                code = law_kernel(self.F, self.I) if changed else code
                if code == OK:
                    commit_kernel(self.F, self.I)
            if code != OK:
                self._refuse(code, q, q_dot, dt)
        return LiveStepResult(self, self.gen, events, self.block.copy())

    def _canonical(self, q: Any, q_dot: Any, dt: Any) -> tuple[np.ndarray, np.ndarray, float]:
        """Return the arguments as the kernel takes them, or raise the reference's error."""
        q = np.array(_vector("q", q, self.n))  # (a copy: also of a read-only array)
        q_dot = np.array(_vector("q_dot", q_dot, self.n))
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise InputError(f"dt: expected a number of seconds, got {dt!r}") from None
        return q, q_dot, dt

    def _supervise(self) -> tuple[bool, tuple[str, ...]]:
        """Run the Python supervisor on views of the buffers; write a changed ``z``.

        Returns whether ``z`` changed (a goal switch, or only the supervisor's own
        bookkeeping: a stall timer reset, an arm's "reached once" flag, its stage) and
        the event labels.
        """
        ctrl = self.ctrl
        zw = self.v[F_ZW]
        z_new, labels = ctrl.supervise(float(self.out[OUT_T]), self.state(), self.output(), zw)
        if not (labels or supervisor_changed(zw, z_new)):
            return False, ()
        zw[:] = z_new
        return True, tuple(labels)

    def _refuse(self, code: int, q: Any, q_dot: Any, dt: float) -> None:
        """Raise the reference's error for a kernel's failure ``code``."""
        if code == BAD_INPUT:
            _vector("q", q, self.n)
            _vector("q_dot", q_dot, self.n)
        if code == BAD_DT:
            raise InputError(f"dt must be finite and > 0, got {dt!r}")
        if code == COLLISION_SET:
            _refuse_state(self.kind, self.v[F_PHI], self.r, self.names)
        _refuse_output(self.kind, self.v[F_TAU], float(self.out[OUT_V]),
                       float(self.out[OUT_VDOT]), "")
        raise AssertionError(f"unknown step code {code}")  # pragma: no cover

    # --- views -----------------------------------------------------------------------------

    def state(self) -> State:
        """Return the State of the last evaluation (views of the buffers).

        One State object per controller, its arrays views of the buffers: it shows
        every later step's values too.
        """
        return self._state

    def output(self) -> ControlOutput:
        """Return the ControlOutput of the last evaluation (views of the buffers).

        One object per controller, as :meth:`state`; its ``V`` and ``Vdot`` are set
        from the buffers at each call.
        """
        out = self._output
        _set(out, "V", float(self.out[OUT_V]))
        _set(out, "Vdot", float(self.out[OUT_VDOT]))
        return out


def _first_run(q: Any, q_dot: Any, dt: Any, F: np.ndarray, I: np.ndarray) -> int:
    """The first kernel call of the process: with arguments of the kernel's own types.

    Then compilation is switched off (:meth:`numba.core.dispatcher.Dispatcher.disable_compile`),
    so that an argument of another type (a list, an int array, a strided view) raises
    ``TypeError`` (which :meth:`FastStep.step` turns into a conversion) instead of
    compiling the kernel again for it, and the kernel itself is called from then on.
    """
    global _run
    try:
        args = (np.array(q, dtype=float), np.array(q_dot, dtype=float), float(dt))
    except (TypeError, ValueError):
        raise TypeError("not numbers") from None
    if not all(a.ndim == 1 for a in args[:2]):
        raise TypeError("not vectors")
    code = int(step_kernel(*args, F, I))
    step_kernel.disable_compile()
    _run = step_kernel
    return code


_run: Any = _first_run
_set = object.__setattr__
_RESULT_ARRAYS = {"tau": F_TAU, "u": F_U, "G": F_G, "phi": F_PHI, "W": F_W, "u_a": F_UA,
                  "u_eps": F_UEPS, "eps_amp": F_EPSAMP}


class LiveStepResult(StepResult):
    """The :class:`~coavoid.control.loop.StepResult` of the compiled step.

    The same fields with the same meaning.  Every field but ``state`` and ``output`` is
    read from the result's own copy of the step's values (one array copied per step, the
    arrays views of it), so it stays valid.  ``state`` and ``output`` are the full State
    and ControlOutput, built on access from the controller's buffers: they are valid
    **until the next** ``step`` call of the same controller, which overwrites the
    buffers; reading them from an older result raises
    :class:`~coavoid.errors.InputError`.  :meth:`copy` gives a frozen
    :class:`~coavoid.control.loop.StepResult` that owns all of it, ``state`` and
    ``output`` included.
    """

    __slots__ = ("_block", "_events", "_gen", "_src")
    __setattr__ = object.__setattr__  # (its fields are read-only properties)
    _src: FastStep
    _gen: int
    _block: np.ndarray
    _events: tuple[str, ...]

    def __init__(self, src: FastStep, gen: int, events: tuple[str, ...], block: np.ndarray
                 ) -> None:
        """Wrap step ``gen`` of ``src``: its ``events`` and its copy of the result block."""
        self._src = src
        self._gen = gen
        self._events = events
        self._block = block

    def _live(self) -> FastStep:
        src = self._src
        if src.gen != self._gen:
            raise InputError("StepResult.state and .output were overwritten by a later step "
                             "of their controller; copy() the result right after its step "
                             "to keep them")
        return src

    def copy(self) -> StepResult:
        """Return a frozen :class:`~coavoid.control.loop.StepResult` that owns its values.

        Returns:
            The StepResult, with copies of the arrays, the State and the output.

        Raises:
            InputError: If a later step has overwritten the State and the output.
        """
        src = self._live()
        st, out = src.state(), src.output()
        own: dict[str, Any] = {f.name: np.array(getattr(st, f.name))
                               for f in dataclasses.fields(st) if getattr(st, f.name) is not None}
        st = dataclasses.replace(st, **own)
        own = {name: np.array(getattr(out, name)) for name in (
            "u", "u_o", "u_a", "u_d", "u_eps", "W", "Va", "dVa", "zdot", "eps_amp")}
        out = dataclasses.replace(out, **own)
        return StepResult(
            t=self.t, tau=self.tau.copy(), u=out.u, G=st.G, V=self.V, Vdot=self.Vdot,
            vdot_ok=self.vdot_ok, phi_min=self.phi_min, r=self.r, safe=True, pair=self.pair,
            pair_index=self.pair_index, phi=st.phi, W=out.W, u_a=out.u_a, u_eps=out.u_eps,
            eps_amp=out.eps_amp, events=self.events, feasible=True, info="", state=st,
            output=out)

    def __repr__(self) -> str:
        """Return a summary: the scalar fields."""
        return (f"LiveStepResult(t={self.t!r}, V={self.V!r}, Vdot={self.Vdot!r}, "
                f"phi_min={self.phi_min!r}, pair={self.pair!r}, events={self.events!r})")


def _install() -> None:
    """Define the fields of :class:`LiveStepResult` (read-only properties)."""
    def arr(name: str) -> property:
        return property(lambda self: self._block[self._src.fields[name]],
                        doc=f"The step's ``{name}`` (see StepResult).")

    def num(i: int) -> property:
        return property(lambda self: float(self._block[i]))

    def pair_value(fn: Any, empty: Any) -> property:
        return property(lambda self: fn(self) if self._src.n_pairs else empty)

    props: dict[str, property] = {name: arr(name) for name in _RESULT_ARRAYS}
    props.update({
        "t": num(OUT_T), "V": num(OUT_V), "Vdot": num(OUT_VDOT),
        "vdot_ok": property(lambda self: bool(self.Vdot <= VDOT_TOL * (1.0 + abs(self.V)))),
        "pair_index": property(lambda self: int(self._block[OUT_K])),
        "phi_min": pair_value(lambda self: float(self.phi[self.pair_index]), math.inf),
        "r": pair_value(lambda self: float(self._src.r[self.pair_index]), math.nan),
        "pair": pair_value(lambda self: self._src.names[self.pair_index], ""),
        "safe": property(lambda self: True),
        "events": property(lambda self: self._events),
        "feasible": property(lambda self: True),
        "info": property(lambda self: ""),
        "state": property(lambda self: self._live().state()),
        "output": property(lambda self: self._live().output()),
    })
    for name, prop in props.items():
        setattr(LiveStepResult, name, prop)


_install()
