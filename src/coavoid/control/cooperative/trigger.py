"""When the detour supervisor can act: a compiled predicate for compiled loops.

The detour supervisor (:mod:`coavoid.control.cooperative.supervisor`) is one Python
implementation, run once per sample.  Most samples it does nothing.  A compiled loop
calls :func:`supervisor_may_act` at every sample and returns to Python (to build the
State, evaluate the controller and call
:meth:`~coavoid.control.cooperative.controller.CooperativeController.supervise`) only when
it is True.  The predicate is conservative: when it is False, ``supervise`` returns no
labels and leaves ``z`` unchanged (values equal); when it is True it may still do
nothing.  Per arm ``a`` (m joints, states at ``zb``; see
``CooperativeController.n_internal``), with ``engaged`` meaning some pair of ``a`` and
another arm has ``phi < R``:

* ``deflect``: no detour (start time 0) and the stall timer ``>= 2 T_dwell - 1e-9`` and
  engaged; or a detour that is reached (``|q - q^d - offset| < detour_tol``) or older
  than ``detour_timeout``.
* ``escalate``: where ``deflect`` or ``yield`` is True (its stages are theirs).
* ``yield``: the arm at its goal (``|q - q^d| < stall_error``) and its flag "reached once"
  not yet set; a yield (mask != 0) whose arms are all at their goals, or older than
  ``detour_timeout``, or whose retreat is reached; the stall timer saturated, engaged and
  not yielding.

The norms are compared with a margin of ``1e-9`` relative (numpy's norm and the plain sum
here may differ in the last bits), which only makes the predicate more often True.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coavoid.control.cooperative.law import z_base

MODE_OFF = 0
"""The supervisor is off (``detour_step = 0``)."""
MODE_DEFLECT = 1
"""``detour_mode = "deflect"``."""
MODE_YIELD = 2
"""``detour_mode = "yield"``."""
MODE_ESCALATE = 3
"""``detour_mode = "escalate"``: True where either of the two others is."""

_MARGIN = 1.0 + 1e-9


class TriggerParams(NamedTuple):
    """The predicate's constant arguments (one controller).

    N joints, A arms, P pairs.

    Attributes:
        mode: ``MODE_OFF``, ``MODE_DEFLECT``, ``MODE_YIELD`` or ``MODE_ESCALATE``.
        offsets: The first joint of each arm and N last, ``(A + 1,)`` (int64).
        pair_arms: The arms of each pair, ``(P, 2)`` (int64).
        R: Detection radii [m], ``(P,)``.
        q_goal: The goals ``q^d`` [rad], ``(N,)``.
        stall_dwell: Per arm dwell time ``T_dwell`` [s], ``(A,)``.
        stall_error: Per arm goal error threshold [rad], ``(A,)``.
        detour_tol: Distance to the detour goal that ends a detour [rad].
        detour_timeout: Longest detour [s].
    """

    mode: int
    offsets: np.ndarray
    pair_arms: np.ndarray
    R: np.ndarray
    q_goal: np.ndarray
    stall_dwell: np.ndarray
    stall_error: np.ndarray
    detour_tol: float
    detour_timeout: float


@njit(inline="always")
def _engaged(p, phi, a):  # pragma: no cover - compiled
    """True when some pair of arm ``a`` and another arm has ``phi < R``."""
    for k in range(phi.shape[0]):
        i, j = p.pair_arms[k, 0], p.pair_arms[k, 1]
        if (i == a) != (j == a) and phi[k] < p.R[k]:
            return True
    return False


@njit(inline="always")
def _goal_error(p, q, z, st, m, zb, with_offset):  # pragma: no cover - compiled
    """``|q_a - q^d_a - offset_a|`` (``offset`` 0 unless ``with_offset``)."""
    acc = 0.0
    for j in range(m):
        e = q[st + j] - p.q_goal[st + j]
        if with_offset:
            e -= z[zb + m + 1 + j]
        acc += e * e
    return np.sqrt(acc)


@njit(cache=True, nogil=True)
def supervisor_may_act(p, t, q, phi, z):  # pragma: no cover - compiled
    """Return True when the detour supervisor may change ``z`` or return labels at ``t``.

    False guarantees that ``supervise(t, state, out, z)`` returns no labels and a ``z`` of
    equal values (see the module docstring for the conditions).

    Args:
        p (TriggerParams): The controller's constants
            (:meth:`~coavoid.control.cooperative.controller.CooperativeController.trigger_params`).
        t (float): Sample time [s].
        q (ndarray): Stacked joint angles [rad], ``(N,)``.
        phi (ndarray): Pair distances [m], ``(P,)``.
        z (ndarray): Controller states, ``(n_internal,)``.

    Returns:
        may_act (bool): Whether the supervisor must be called.
    """
    if p.mode == MODE_OFF:
        return False
    n_arms = p.offsets.shape[0] - 1
    for a in range(n_arms):
        st = p.offsets[a]
        m = p.offsets[a + 1] - st
        zb = z_base(st, a)
        saturated = z[zb + m] >= 2.0 * p.stall_dwell[a] - 1e-9
        start = z[zb + 2 * m + 1]
        if p.mode == MODE_DEFLECT or p.mode == MODE_ESCALATE:
            if start == 0.0:
                if saturated and _engaged(p, phi, a):
                    return True
            else:
                if t - start > p.detour_timeout:
                    return True
                if _goal_error(p, q, z, st, m, zb, True) < p.detour_tol * _MARGIN:
                    return True
            if p.mode == MODE_DEFLECT:
                continue
        # MODE_YIELD (and MODE_ESCALATE's yields)
        parked = _goal_error(p, q, z, st, m, zb, False) < p.stall_error[a] * _MARGIN
        if parked and z[zb + 2 * m + 3] != 1.0:
            return True
        mask = int(z[zb + 2 * m + 2])
        if mask:
            if t - start > p.detour_timeout:
                return True
            if _goal_error(p, q, z, st, m, zb, True) < p.detour_tol * _MARGIN:
                return True
            done = True
            for h in range(n_arms):
                if mask >> h & 1:
                    sh = p.offsets[h]
                    mh = p.offsets[h + 1] - sh
                    if not _goal_error(p, q, z, sh, mh, z_base(sh, h), False) \
                            < p.stall_error[h] * _MARGIN:
                        done = False
            if done:
                return True
        elif saturated and _engaged(p, phi, a):
            return True
    return False
