"""The detour supervisor of the cooperative law: discrete-time goal switches between samples.

They are for the deadlocks a workless perturbation cannot leave (see ``docs/math.md``,
The law: what a workless perturbation can and cannot do).  The law itself (paper eq. 11)
is not changed: only its goal ``q^d`` moves, by a piecewise constant offset, so between
switches the certificate of ``docs/math.md`` (Certificate) holds as it is, and at a
switch ``V`` jumps by the finite change of the tracking potential:

.. math::

    ΔV = Σ_i [P_i(q_i − q^d_i,new) − P_i(q_i − q^d_i,old)]      (V̇ ≤ 0 in between)

The barrier term ``Σ_k δ_k k_a,k V_a(φ_k)`` does not jump, so safety is kept.

Both modes read the stall timers and goal offsets in the controller states ``z`` (layout:
``CooperativeController.n_internal``) and return new states and event labels;
:meth:`CooperativeController.supervise
<coavoid.control.cooperative.controller.CooperativeController.supervise>` picks the mode.
A caller writes the new states back whenever
:func:`~coavoid.control.base.supervisor_changed` says they differ,
with or without labels: besides its goal switches (labelled) the supervisor keeps
bookkeeping in ``z`` that is not an event -- a stall timer reset after a stall that found
no remedy, an arm's "reached its goal once" flag, an arm's stage and record.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from coavoid.control.base import ControlOutput
from coavoid.control.options import ESCALATION_PROGRESS
from coavoid.model.cell import Cell, State

if TYPE_CHECKING:
    from coavoid.control.cooperative.controller import CooperativeController


def supervise_deflect(ctrl: CooperativeController, t: float, state: State, out: ControlOutput,
                      z: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Run the detour supervisor (``detour_mode = "deflect"``), once per sample (discrete time).

    A true local minimum of the potential cannot be left by a workless perturbation
    (see ``docs/math.md``), so when an arm's stall timer has saturated (stalled for
    ``2 T_dwell``) its goal is moved, for at most ``detour_timeout`` seconds or until
    it is reached within ``detour_tol``, to

    .. math::

        q^d_new = clip(q + detour_step t_k/|t_k|, lower, upper)

    with ``t_k`` the arm's own tie-break row of its most engaged pair (largest
    ``-V_a'(phi_k)``; its witness point deflected to its own right), clipped to the joint
    limits.  An arm waits while an arm it is engaged with detours.  V jumps by a finite
    amount at each switch and never rises between switches; the barrier, and with it
    safety, is untouched.

    Args:
        ctrl: The controller (its cell, goals, gains and detour options).
        t: Sample time [s].
        state: The cell's state at ``t``.
        out: The controller's output at ``t`` (its ``dVa`` picks the most engaged pair).
        z: Controller states, ``(n_internal,)``; not modified.

    Returns:
        The new states ``z`` (``z`` itself when nothing changes) and the event labels
            ``detour-start:ARM`` and ``detour-end:ARM:reached`` or ``...:timeout``.
    """
    c = ctrl.cell
    events: list[str] = []
    z_new = z
    # arms detouring now; an arm waits while one it is engaged with detours (turns are
    # taken in index order, so the rule is the same from both sides of a pair)
    busy = {a for a, s in enumerate(c.slices)
            if z[ctrl._zb(a) + 2 * (s.stop - s.start) + 1] != 0.0}
    for a, s in enumerate(c.slices):
        m = s.stop - s.start
        zb = ctrl._zb(a)
        start = z[zb + 2 * m + 1]
        if start == 0.0:
            if z[zb + m] < 2.0 * ctrl.gains[a].stall_dwell - 1e-9:
                continue
            mine = _engaged_pairs(c, a, state)
            if not mine:
                continue
            if _partners(c, a, mine) & busy:
                continue
            target = _deflect_target(ctrl, a, state, out, mine)
            if target is None:
                continue
            z_new = z_new.copy() if z_new is z else z_new
            _start_detour(ctrl, a, t, target, z_new)
            busy.add(a)
            events.append(f"detour-start:{c.labels[a]}")
        else:
            why = _detour_over(ctrl, a, t, state, z)
            if why is not None:
                z_new = z_new.copy() if z_new is z else z_new
                _end_detour(ctrl, a, z_new)
                busy.discard(a)
                events.append(f"detour-end:{c.labels[a]}:{why}")
    return z_new, events



def supervise_yield(ctrl: CooperativeController, t: float, state: State, z: np.ndarray,
                    asking: set[int] | None = None) -> tuple[np.ndarray, list[str]]:
    """Run priority yielding (``detour_mode = "yield"``): arms listed first have priority.

    When an arm's stall timer saturates while it is engaged (some pair within R) with
    other arms, each engaged partner of lower priority, or already at its goal (a
    parked arm blocking the way), is made to *yield* to it: the yielding arm's goal is
    moved ``detour_step`` along the direction that increases its distance to the arms
    it yields to (the sum of its gradient rows of those pairs, weighted by ``R - phi``),
    and moved on again each time it is reached while any of those arms is still
    within R.  If all its engaged partners have priority and are not parked, the
    stalled arm yields itself.  A yield ends when every arm it yields to is within
    ``stall_error`` of its goal, or after ``detour_timeout``; the arm then tracks its
    own goal again.  Between switches V never rises; at each switch it jumps.  The
    direction of a yielding arm ``y``, over the pairs ``k`` with the arms it yields to:

    .. math::

        d_y = Σ_k (R_k − φ_k) ∂φ_k/∂q_y     (its pairs with those arms within R)
        q^d_y,new = clip(q_y + detour_step d_y/|d_y|, lower, upper)

    Args:
        ctrl: The controller (its cell, goals, gains and detour options).
        t: Sample time [s].
        state: The cell's state at ``t``.
        z: Controller states, ``(n_internal,)``; not modified (a copy is returned).
        asking: The arms whose stall may start yields (``None``: every stalled arm;
            :func:`supervise_escalate` passes the arms whose stage is yielding).

    Returns:
        The new states ``z`` and the event labels ``yield-start:ARM:to:...``,
            ``yield-step:ARM`` and ``yield-end:ARM:clear`` or ``...:timeout``.
    """
    c = ctrl.cell
    n_arms = c.n_arms
    events: list[str] = []
    z = z.copy()
    sl = c.slices
    m = [s.stop - s.start for s in sl]
    zb = [ctrl._zb(a) for a in range(n_arms)]
    parked = [_parked(ctrl, a, state) for a in range(n_arms)]
    for a in range(n_arms):
        if parked[a]:
            z[zb[a] + 2 * m[a] + 3] = 1.0
    # arms that have not reached their goals yet go first, then by their order
    rank = [(z[zb[a] + 2 * m[a] + 3], a) for a in range(n_arms)]
    mask = [int(z[zb[a] + 2 * m[a] + 2]) for a in range(n_arms)]
    engaged: list[set[int]] = [set() for _ in range(n_arms)]
    for k in range(c.n_pairs):
        i, j = int(c.pair_arms[k, 0]), int(c.pair_arms[k, 1])
        if i != j and state.phi[k] < c.R[k]:
            engaged[i].add(j)
            engaged[j].add(i)

    def members(bits: int) -> list[int]:
        return [b for b in range(n_arms) if bits >> b & 1]

    def retreat(y: int, bits: int) -> np.ndarray | None:
        return _retreat_target(ctrl, y, bits, state)

    def set_target(y: int, target: np.ndarray) -> None:
        z[zb[y] + m[y] + 1:zb[y] + 2 * m[y] + 1] = target - ctrl.q_goal[sl[y]]

    # 1. end the yields whose arms have arrived, or that took too long
    for y in range(n_arms):
        if not mask[y]:
            continue
        start = z[zb[y] + 2 * m[y] + 1]
        done = all(parked[h] for h in members(mask[y]))
        if done or t - start > ctrl.detour_timeout:
            z[zb[y] + m[y] + 1:zb[y] + 2 * m[y] + 3] = 0.0
            z[zb[y] + m[y]] = 0.0
            mask[y] = 0
            events.append(f"yield-end:{c.labels[y]}:{'clear' if done else 'timeout'}")
    # 2. stalled arms make their partners (or themselves) yield
    for a in range(n_arms):
        if asking is not None and a not in asking:
            continue
        if z[zb[a] + m[a]] < 2.0 * ctrl.gains[a].stall_dwell - 1e-9 or not engaged[a]:
            continue
        if mask[a]:
            continue  # already yielding: its retreat is refreshed below
        lower = [b for b in sorted(engaged[a]) if (rank[b] > rank[a] or parked[b])
                 and not mask[b] >> a & 1]
        if lower:
            yielders = [(b, 1 << a) for b in lower]
        else:
            higher = sum(1 << b for b in engaged[a] if rank[b] < rank[a] and not parked[b])
            yielders = [(a, higher)] if higher else []
        for y, bits in yielders:
            new = (mask[y] | bits) != mask[y]
            if not new:
                continue
            if not mask[y]:
                z[zb[y] + 2 * m[y] + 1] = max(t, 1e-12)
            mask[y] |= bits
            target = retreat(y, mask[y])
            set_target(y, state.q[sl[y]] if target is None else target)
            z[zb[y] + 2 * m[y] + 2] = float(mask[y])
            events.append(f"yield-start:{c.labels[y]}:to:"
                          + "+".join(c.labels[h] for h in members(bits)))
        z[zb[a] + m[a]] = 0.0  # wait a full dwell before asking again
    # 3. a yielding arm that reached its retreat moves on while still in the way
    for y in range(n_arms):
        if not mask[y]:
            continue
        offset = z[zb[y] + m[y] + 1:zb[y] + 2 * m[y] + 1]
        if np.linalg.norm(state.q[sl[y]] - ctrl.q_goal[sl[y]] - offset) < ctrl.detour_tol:
            target = retreat(y, mask[y])
            if target is not None:
                set_target(y, target)
                events.append(f"yield-step:{c.labels[y]}")
    return z, events


def supervise_escalate(ctrl: CooperativeController, t: float, state: State,
                       out: ControlOutput, z: np.ndarray) -> tuple[np.ndarray, list[str]]:
    r"""Run the escalating supervisor (``detour_mode = "escalate"``), once per sample.

    Each arm keeps a stage ``σ`` (the remedy its next stall gets, if it made no progress)
    and the goal error ``ρ`` it had when it last escalated.  When its stall timer
    saturates while it is engaged with another arm and it is not detouring or yielding
    already:

    1. if it made progress since its last stall, ``e <= (1 - ESCALATION_PROGRESS) ρ``,
       the remedy of that stall helped and it takes the same again; at stage 0 with an
       engaged partner at its goal (within its ``stall_error``: a parked arm in the way)
       it takes stage 1 at once;
    2. stage 0, **deflect**: its goal moves ``detour_step`` along its tie-break row, as in
       :func:`supervise_deflect` (it waits while a partner detours);
       stage 1, **yield**: priority yielding for this stall, as in
       :func:`supervise_yield`;
       stage 2, **waypoint**: its goal moves to a planned joint waypoint
       (:func:`_waypoint_target`): clear of every other arm (all its pairs with them
       outside R at the waypoint, above ``r`` plus half the band on the straight way
       there) with the others where they are, the one nearest its goal of
       :data:`WAYPOINT_SAMPLES` drawn at ``detour_step`` to twice that.  Where a stage
       finds no move (no tie-break row, no clear waypoint) the stall is yielded instead;
    3. its stage becomes ``σ + 1`` (after the waypoint: 0 again) and ``ρ = e``.

    A deflection or waypoint ends when reached within ``detour_tol`` or after
    ``detour_timeout``; a yield as in :func:`supervise_yield`.  Every stage is a goal
    switch: V jumps there and never rises in between (the certificate of
    ``docs/math.md``); the barrier, and with it safety, is untouched.

    Args:
        ctrl: The controller (its cell, goals, gains and detour options).
        t: Sample time [s].
        state: The cell's state at ``t``.
        out: The controller's output at ``t``.
        z: Controller states, ``(n_internal,)``; not modified.

    Returns:
        The new states ``z`` and the event labels: those of :func:`supervise_deflect`
            and :func:`supervise_yield`, and ``waypoint-start:ARM`` and
            ``waypoint-end:ARM:reached`` or ``...:timeout``.
    """
    c = ctrl.cell
    events: list[str] = []
    z = z.copy()
    busy = {a for a, s in enumerate(c.slices)
            if z[ctrl._zb(a) + 2 * (s.stop - s.start) + 1] != 0.0}
    asking: set[int] = set()
    for a, s in enumerate(c.slices):
        m = s.stop - s.start
        zb = ctrl._zb(a)
        start, mask = z[zb + 2 * m + 1], int(z[zb + 2 * m + 2])
        if start != 0.0 and not mask:  # a deflection or a waypoint under way
            why = _detour_over(ctrl, a, t, state, z)
            if why is not None:
                kind = "waypoint" if int(z[zb + 2 * m + 4]) == 0 else "detour"
                _end_detour(ctrl, a, z)
                busy.discard(a)
                events.append(f"{kind}-end:{c.labels[a]}:{why}")
            continue
        if start != 0.0 or z[zb + m] < 2.0 * ctrl.gains[a].stall_dwell - 1e-9:
            continue
        mine = _engaged_pairs(c, a, state)
        if not mine:
            continue
        error = float(np.linalg.norm(state.q[s] - ctrl.q_goal[s]))
        record = z[zb + 2 * m + 5]
        stage = int(z[zb + 2 * m + 4])
        if record > 0.0 and error <= (1.0 - ESCALATION_PROGRESS) * record:
            stage = (stage - 1) % 3  # the last remedy helped: the same again
        if stage == 0 and any(_parked(ctrl, b, state) for b in _partners(c, a, mine)):
            stage = 1  # a parked arm in the way: deflecting around it rarely helps
        target = None
        if stage == 0:
            if _partners(c, a, mine) & busy:
                continue  # wait for the partner's detour, as deflect does
            target = _deflect_target(ctrl, a, state, out, mine)
            label = f"detour-start:{c.labels[a]}"
        elif stage == 2:
            target = _waypoint_target(ctrl, a, state, t)
            label = f"waypoint-start:{c.labels[a]}"
        if target is not None:
            _start_detour(ctrl, a, t, target, z)
            busy.add(a)
            events.append(label)
        else:
            asking.add(a)  # yielding: below, with the others' yields
        used = stage if target is not None else 1
        z[zb + 2 * m + 4] = float((used + 1) % 3)
        z[zb + 2 * m + 5] = max(error, 1e-300)  # 0 means "never escalated"
    z, more = supervise_yield(ctrl, t, state, z, asking=asking)
    return z, events + more


WAYPOINT_SAMPLES = 32
"""Joint waypoints the escalation's third stage draws."""
WAYPOINT_CHECKS = (0.25, 0.5, 0.75, 1.0)
"""Where along the straight way to a drawn waypoint its clearance is checked."""


def _parked(ctrl: CooperativeController, b: int, state: State) -> bool:
    """Whether arm ``b`` is at its goal (within its ``stall_error``)."""
    s = ctrl.cell.slices[b]
    return bool(np.linalg.norm(state.q[s] - ctrl.q_goal[s]) < ctrl.gains[b].stall_error)


def _arm_pairs(c: Cell, a: int) -> list[int]:
    """The pairs of arm ``a`` with another arm."""
    return [k for k in range(c.n_pairs) if (c.pair_arms[k, 0] == a) != (c.pair_arms[k, 1] == a)]


def _engaged_pairs(c: Cell, a: int, state: State) -> list[int]:
    """The pairs of arm ``a`` with another arm that are within ``R``."""
    return [k for k in _arm_pairs(c, a) if state.phi[k] < c.R[k]]


def _start_detour(ctrl: CooperativeController, a: int, t: float, target: np.ndarray,
                  z: np.ndarray) -> None:
    """Set arm ``a``'s goal to ``target`` from ``t`` in ``z`` (in place); its timer to 0."""
    s = ctrl.cell.slices[a]
    m = s.stop - s.start
    zb = ctrl._zb(a)
    z[zb + m + 1:zb + 2 * m + 1] = target - ctrl.q_goal[s]
    z[zb + 2 * m + 1] = max(t, 1e-12)
    z[zb + m] = 0.0


def _detour_over(ctrl: CooperativeController, a: int, t: float, state: State,
                 z: np.ndarray) -> str | None:
    """Why arm ``a``'s detour in ``z`` ends at ``t`` (``None``: it goes on).

    ``"reached"`` within ``detour_tol`` of its goal, else ``"timeout"`` when older than
    ``detour_timeout``.
    """
    s = ctrl.cell.slices[a]
    m = s.stop - s.start
    zb = ctrl._zb(a)
    offset = z[zb + m + 1:zb + 2 * m + 1]
    if np.linalg.norm(state.q[s] - ctrl.q_goal[s] - offset) < ctrl.detour_tol:
        return "reached"
    return "timeout" if t - z[zb + 2 * m + 1] > ctrl.detour_timeout else None


def _end_detour(ctrl: CooperativeController, a: int, z: np.ndarray) -> None:
    """Give arm ``a`` its own goal back in ``z`` (in place): offset, start, timer 0."""
    s = ctrl.cell.slices[a]
    m = s.stop - s.start
    zb = ctrl._zb(a)
    z[zb + m:zb + 2 * m + 2] = 0.0


def _partners(c: Cell, a: int, pairs: list[int]) -> set[int]:
    """The arms other than ``a`` in ``pairs``."""
    return {int(c.pair_arms[k, 1] if c.pair_arms[k, 0] == a else c.pair_arms[k, 0])
            for k in pairs}


def _within_limits(ctrl: CooperativeController, a: int, target: np.ndarray) -> np.ndarray:
    """``target`` clipped to arm ``a``'s joint range (when it has one)."""
    arm = ctrl.cell.arms[a]
    lo, hi = getattr(arm, "lower", None), getattr(arm, "upper", None)
    if lo is not None and hi is not None:
        target = np.clip(target, lo, hi)
    return target


def _step_along(ctrl: CooperativeController, a: int, q: np.ndarray, d: np.ndarray
                ) -> np.ndarray | None:
    """``q + detour_step d/|d|`` within arm ``a``'s joint range (``None``: ``d`` vanishes)."""
    nd = float(np.linalg.norm(d))
    if nd < 1e-12:
        return None
    return _within_limits(ctrl, a, q + ctrl.detour_step * d / nd)


def _deflect_target(ctrl: CooperativeController, a: int, state: State, out: ControlOutput,
                    mine: list[int]) -> np.ndarray | None:
    """The deflection's goal (``None`` when the tie-break row vanishes).

    ``detour_step`` along the tie-break row of the most engaged pair (largest ``-V_a'``),
    within the joint range.
    """
    s = ctrl.cell.slices[a]
    k = max(mine, key=lambda k: -out.dVa[k])
    return _step_along(ctrl, a, state.q[s], state.tangent[k, s])


def _retreat_target(ctrl: CooperativeController, y: int, bits: int, state: State
                    ) -> np.ndarray | None:
    """A yield's goal (``None`` when ``d_y`` vanishes).

    ``detour_step`` along ``d_y`` (see :func:`supervise_yield`), away from the arms in the
    bit mask ``bits``, within the joint range.
    """
    c = ctrl.cell
    sl = c.slices[y]
    d = np.zeros(sl.stop - sl.start)
    for k in range(c.n_pairs):
        i, j = int(c.pair_arms[k, 0]), int(c.pair_arms[k, 1])
        other = j if i == y else i if j == y else -1
        if other < 0 or other == y or not bits >> other & 1:
            continue
        if state.phi[k] < c.R[k]:
            d += (c.R[k] - state.phi[k]) * state.grad[k, sl]
    return _step_along(ctrl, y, state.q[sl], d)


def _waypoint_target(ctrl: CooperativeController, a: int, state: State, t: float
                     ) -> np.ndarray | None:
    """The escalation's planned waypoint for arm ``a`` (see :func:`supervise_escalate`).

    Drawn from a generator seeded by the arm and the sample time (a run is reproducible).
    ``None`` when no draw is clear.
    """
    c = ctrl.cell
    s = c.slices[a]
    m = s.stop - s.start
    theirs = np.array(_arm_pairs(c, a), dtype=int)
    if theirs.size == 0:
        return None
    r, R = np.asarray(c.r, float)[theirs], np.asarray(c.R, float)[theirs]
    rng = np.random.default_rng([a, int(round(t * 1e6))])
    goal = ctrl.q_goal[s]
    best, best_cost = None, np.inf
    q = np.array(state.q, dtype=float)
    for _ in range(WAYPOINT_SAMPLES):
        d = rng.normal(size=m)
        d /= max(float(np.linalg.norm(d)), 1e-12)
        target = _within_limits(ctrl, a, q[s] + ctrl.detour_step * rng.uniform(1.0, 2.0) * d)
        cost = float(np.linalg.norm(goal - target))
        if cost >= best_cost:
            continue
        clear = True
        for lam in WAYPOINT_CHECKS:
            trial = q.copy()
            trial[s] = q[s] + lam * (target - q[s])
            phi = c.distances(trial)[theirs]
            floor = R if lam == 1.0 else r + 0.5 * (R - r)
            if np.any(phi < floor):
                clear = False
                break
        if clear:
            best, best_cost = target, cost
    return best
