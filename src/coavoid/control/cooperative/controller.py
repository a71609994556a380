"""The cooperative avoidance law as a controller: the law, its baselines, the certificate.

The law is the paper's eq. 11, generalised (see ``docs/math.md``, The law), and the
Lyapunov certificate that of the paper's proof of Theorem 1 (its function ``V`` and the
derivative that follows it; see ``docs/math.md``, Certificate).  For arm ``i`` with stacked pair
rows ``g_k`` (see :mod:`coavoid.model.cell`), in [N m]:

.. math::

    u_i = u_o,i + u_a,i − K_v,i q̇_i + u_d,i + u_ε,i        (K_v,i = k_v,i I or diagonal)
    u_a = −Σ_k k_a,k W_k V_a'(φ_k) g_kᵀ                      (all arms at once)
    W_k = δ_k − φ̇_k  if φ̇_k ≤ 0,  else 0                    (cooperative)

with the terms of :mod:`coavoid.control.cooperative.terms`: ``u_o`` (eq. 5),
``V_a'`` (eqs. 8-9), ``W`` (eq. 12), ``u_d`` (eq. 11) and ``u_eps`` (generalised).

The controller kinds change only the avoidance term:

* ``cooperative``   the paper's relative-velocity weight ``W`` above;
* ``distance-only`` the same barrier with ``W = delta`` always (the ablation that
  isolates the relative-velocity idea);
* ``apf``           Khatib's FIRAS potential ``U = eta/2 (1/(phi-r) - 1/(R-r))^2``,
  ``u_a = -sum_k U'(phi_k) g_k^T``;
* ``none``          no avoidance term (tracking and damping only).

The certificate, with gravity compensated exactly and disturbance ``d``, in [J] and [W]:

.. math::

    V    = Σ_i [P_i(q_i) + ½ q̇_iᵀ M_i q̇_i] + Σ_k B_k(φ_k)
    V̇    = −Σ_i q̇_iᵀ K_v,i q̇_i + Σ_i q̇_iᵀ (u_d,i + d_i) + Σ_i q̇_iᵀ u_ε,i
           + Σ_k k_a,k (δ_k − W_k) V_a'(φ_k) φ̇_k

with ``B_k = delta_k k_a,k V_a`` (cooperative, distance-only; the last sum is 0 for
distance-only), ``B_k = U_k`` and no last sum for apf, ``B_k = 0`` for none.
Every term is <= 0 (the robust term only without boundary layer).

Deadlock perturbation.  Detector ``stall`` (default): each arm carries a filtered
joint speed ``sigma`` and a dwell timer ``c`` as controller states:

.. math::

    σ̇       = (q̇_i − σ)/τ_f           (a vector: chatter averages out)
    ċ       = 1 (while stalled and c < 2 T_dwell),   −c/T_dwell otherwise
    stalled = some pair of arm i has φ < R, |σ| < v_stall, |e_i| > e_stall
    a_i     = clip((c − T_dwell)/T_dwell, 0, 1)

with ``a_i`` the amplitude (``u_eps,i = mu_eps a_i`` times the direction below, of norm
at most 1).  The direction is geometric and consistent across the pair: every pair of
arm i deflects its witness point to its own right of the separation direction
(``tangent`` rows), weighted by ``-V_a'(phi_k)``, normalised, then projected orthogonal
to ``u_a,i`` and ``qd_i`` (:func:`~coavoid.control.cooperative.terms.orthogonal_direction`),
so ``qd_i^T u_eps,i = 0``.
Inside a collision set (``phi_k <= r_k``, reachable only on a plant with real contacts
or a run continued past a collision) ``V_a' = -inf``; the direction is then its limit
as those ``phi_k -> r_k+``: equal weights on the pairs inside, none on the others (the
weighted sum would be inf/inf).  The avoidance term itself has no finite limit there:
the law is undefined inside the collision set, and its ``u_a`` is not finite.
Detector ``paper``: the paper's test ``u_a != 0``, ``|u_o + u_a| <= k_eps``,
``u_a^T qd = -|u_a||qd|`` with the direction ``Phi(pi/2) u_a/|u_a|`` (m = 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coavoid.control import options
from coavoid.control.base import ControlOutput, check_fits
from coavoid.control.cooperative.fast_step import FastStep
from coavoid.control.cooperative.fast_step import supports as fast_step_supports
from coavoid.control.cooperative.law import (
    ARM_GAINS,
    BRANCH_APPROACHING,
    BRANCH_GIVEN,
    BRANCH_NATURAL,
    BRANCH_RECEDING,
    KIND_COOPERATIVE_PAPER_RATE,
    LawParams,
    control_law,
    control_law_packed,
    pack_law,
    packed_sizes,
    z_base,
)
from coavoid.control.cooperative.supervisor import (
    supervise_deflect,
    supervise_escalate,
    supervise_yield,
)
from coavoid.control.cooperative.terms import READING_EQ11, READING_SECTION5
from coavoid.control.cooperative.trigger import (
    MODE_DEFLECT,
    MODE_ESCALATE,
    MODE_OFF,
    MODE_YIELD,
    TriggerParams,
)
from coavoid.control.gains import ArmGains, check_gains, checked_number, joint_damping
from coavoid.control.loop import StepLoop, StepResult
from coavoid.control.options import CLOSED_FORM_KINDS, DEADLOCK_DETECTORS, DETOUR_MODES
from coavoid.errors import InputError
from coavoid.model.cell import Cell, State

__all__ = ["BRANCH_APPROACHING", "BRANCH_GIVEN", "BRANCH_NATURAL", "BRANCH_RECEDING",
           "DETECTORS", "DETOUR_MODES", "KINDS", "READINGS", "ControlOutput",
           "CooperativeController", "control_law"]

KINDS = CLOSED_FORM_KINDS
_KIND_CODE = {k: i for i, k in enumerate(KINDS)}
DETECTORS = DEADLOCK_DETECTORS
READINGS = {"eq11": READING_EQ11, "section5": READING_SECTION5}


@dataclass(eq=False)
class CooperativeController(StepLoop):
    """A controller of kind ``kind`` (one of :data:`KINDS`) for ``cell``.

    Gains are keyword-only; ``gains`` gives one :class:`ArmGains` per arm.  ``eta``
    (APF gain per pair) defaults to ``2 k_a (R - r)^2``, the unit-weight FIRAS barrier.
    With ``eta = 2 k_a delta (R - r)^2`` the APF barrier equals the distance-only barrier
    ``k_a delta V_a`` exactly, for every ``phi`` (the paper's ``V_a`` is FIRAS on the
    clearance ``phi - r``).  Call it with a :class:`~coavoid.model.cell.State` and the controller
    states ``z`` (see :meth:`initial_internal`), or, inside a control loop, use
    :meth:`~coavoid.control.loop.StepLoop.step`, which carries ``z`` itself.

    Attributes:
        cell: The cell the controller drives (arms, pairs, radii ``r``, ``R`` [m], and the
            pair gains ``k_a``, ``delta`` [m/s]).
        kind: One of :data:`KINDS`: ``cooperative``, ``none``, ``distance-only``, ``apf``.
        q_goal: Stacked goal joint values ``q^d`` [rad], ``(n_dof,)``.
        gains: One :class:`~coavoid.control.gains.ArmGains` per arm.
        kp_reading: ``"eq11"`` (default: stiffness ``k_p^2``) or ``"section5"``
            (stiffness ``k_p``); see
            :func:`~coavoid.control.cooperative.terms.tracking_potential`.
        detector: Deadlock detector, ``"stall"`` (default) or ``"paper"``.
        eta: APF gain per pair [J m^2], ``(n_pairs,)``; ``None``: ``2 k_a (R - r)^2``.
        w_eps: Receding-side boundary layer of ``W`` [m/s], ``>= 0``, one value or one per
            pair (0: the paper's switch); see
            :func:`~coavoid.control.cooperative.terms.velocity_weight`.
        detour_step: Detour supervisor's goal step [rad], ``>= 0`` (0: off).
        detour_timeout: Longest detour [s], ``> 0``.
        detour_tol: Distance to the detour goal that ends a detour [rad], ``> 0``.
        detour_mode: ``"deflect"`` (default) or ``"yield"``; see
            :mod:`coavoid.control.cooperative.supervisor`.
        phidot_form: The rate ``W`` reads (kind ``cooperative``), one of
            :data:`~coavoid.control.options.PHIDOT_FORMS`: ``"true"`` (default) or
            ``"paper"``, the paper's own ``dphi/dq_i (qd_i - qd_j)`` (Correction 1
            undone, to measure it; arms of equal joint count, fixed-step RK4 only).
        fast_step: Run :meth:`step` on its compiled path
            (:mod:`coavoid.control.cooperative.fast_step`: one compiled call per step,
            its result a :class:`~coavoid.control.cooperative.fast_step.LiveStepResult`
            valid until the next step) where the cell allows it: every arm a compiled
            chain, capsule and end-effector pairs, no meshes.  ``False``, or another
            cell: the reference path of :class:`~coavoid.control.loop.StepLoop`.  Both
            agree to rounding.
        goal_tol: Goal tolerance of its runs [rad], finite and > 0 (``converged``,
            ``stalled``: :mod:`coavoid.sim.liveness`).

    Raises:
        InputError: On an unknown ``kind``, ``kp_reading``, ``detector`` or
            ``detour_mode``, not one ``ArmGains`` per arm, a pair value of the cell out of
            range (:func:`~coavoid.control.gains.check_gains`), a ``q_goal`` of the wrong
            length or not finite, an ``eta`` not ``(n_pairs,)`` finite values > 0, a
            negative or non-finite ``w_eps``, or ``detour_step < 0``,
            ``detour_timeout <= 0``, ``detour_tol <= 0`` or ``goal_tol <= 0`` (or not
            finite).
    """

    cell: Cell
    kind: str
    q_goal: np.ndarray
    gains: tuple[ArmGains, ...]
    kp_reading: str = options.KP_READING
    detector: str = options.DEADLOCK_DETECTOR
    eta: np.ndarray | None = None
    w_eps: np.ndarray | float = 0.0
    detour_step: float = options.DETOUR_STEP
    detour_timeout: float = options.DETOUR_TIMEOUT
    detour_tol: float = options.DETOUR_TOL
    detour_mode: str = options.DETOUR_MODE
    phidot_form: str = options.PHIDOT_FORM
    fast_step: bool = True
    goal_tol: float = options.GOAL_TOL
    _law: LawParams = field(init=False, repr=False)
    _fast: FastStep | None = field(init=False, repr=False, default=None)
    _loop_in_fast: bool = field(init=False, repr=False, default=False)

    def __post_init__(self) -> None:
        """Check the options and pack the compiled law's parameters once."""
        if self.kind not in _KIND_CODE:
            raise InputError(f"unknown controller kind {self.kind!r}; valid: {', '.join(KINDS)}")
        if self.kp_reading not in READINGS:
            raise InputError(f"unknown kp_reading {self.kp_reading!r}; valid: eq11, section5")
        if self.detector not in DETECTORS:
            raise InputError(f"unknown deadlock detector {self.detector!r}; valid: stall, paper")
        self.gains = check_gains(self.gains, self.cell)
        self.q_goal = np.ascontiguousarray(self.q_goal, dtype=float)
        if self.q_goal.shape != (self.cell.n_dof,) or not np.all(np.isfinite(self.q_goal)):
            raise InputError(f"q_goal: expected {self.cell.n_dof} finite values")
        c = self.cell
        if self.eta is None:
            self.eta = 2.0 * c.k_a * (c.R - c.r) ** 2
        self.eta = np.ascontiguousarray(self.eta, dtype=float)
        if self.eta.shape != (c.n_pairs,) or not np.all(np.isfinite(self.eta)) \
                or np.any(self.eta <= 0):
            raise InputError(f"eta must be {c.n_pairs} finite values > 0 (one per pair), got "
                             f"{self.eta!r}")
        self.w_eps = np.ascontiguousarray(np.broadcast_to(self.w_eps, (c.n_pairs,)), dtype=float)
        if np.any(self.w_eps < 0) or not np.all(np.isfinite(self.w_eps)):
            raise InputError("w_eps must be finite and >= 0")
        if self.detour_mode not in DETOUR_MODES:
            raise InputError(f"unknown detour_mode {self.detour_mode!r}; valid: "
                             f"{', '.join(DETOUR_MODES)}")
        self.detour_step = checked_number("detour_step", self.detour_step, options.NONNEGATIVE)
        self.detour_timeout = checked_number("detour_timeout", self.detour_timeout,
                                             options.POSITIVE)
        self.detour_tol = checked_number("detour_tol", self.detour_tol, options.POSITIVE)
        self.goal_tol = checked_number("goal_tol", self.goal_tol, options.POSITIVE)

        code = _KIND_CODE[self.kind]
        if self.phidot_form not in options.PHIDOT_FORMS:
            raise InputError(f"unknown phidot_form {self.phidot_form!r}; valid: "
                             f"{', '.join(options.PHIDOT_FORMS)}")
        if self.phidot_form == "paper" and self.kind == "cooperative":
            m = np.diff(c.offsets)
            if any(m[a] != m[b] for a, b in c.pair_arms):
                raise InputError("phidot_form 'paper' needs arms of equal joint count in "
                                 "every pair (it subtracts their joint velocities)")
            code = KIND_COOPERATIVE_PAPER_RATE
        # the compiled law's parameters, packed once (rows ARM_*, PAIR_* of law.py)
        self._law = LawParams(
            kind=code, reading=READINGS[self.kp_reading],
            detector=DETECTORS.index(self.detector), offsets=c.offsets, pair_arms=c.pair_arms,
            q_goal=self.q_goal, k_v=joint_damping(self.gains, c.arms),  # per joint
            arm=np.ascontiguousarray(
                [[float(getattr(g, name)) for g in self.gains] for name in ARM_GAINS],
                dtype=float).reshape(len(ARM_GAINS), c.n_arms),
            pair=np.ascontiguousarray(np.vstack([c.r, c.R, c.k_a, c.delta, self.eta,
                                                 self.w_eps]).reshape(6, c.n_pairs)))
        self._natural = np.full(c.n_pairs, BRANCH_NATURAL, dtype=np.int64)
        self._zero_d = np.zeros(c.n_dof)
        self._zero_w = np.zeros(c.n_pairs)
        # the same law, called with two packed arrays instead of two named tuples (whose
        # unboxing dominated the call), into one output array cut into views
        self._ints, self._floats = pack_law(self._law)
        starts = packed_sizes(c.n_dof, c.n_pairs, self.n_internal, c.n_arms)
        self._n_out = starts[-1]
        self._cuts = tuple(slice(a, b) for a, b in zip(starts[:-1], starts[1:], strict=True))
        self._shapes = ((c.n_dof,), (c.n_pairs,), (self.n_internal,))  # what check_fits checks
        self.fast_step = bool(self.fast_step)
        # the compiled step's buffers, allocated once (the loop's state lives in them
        # while the compiled path runs; see step)
        self._fast = FastStep(self) if self.fast_step and fast_step_supports(c) else None
        self._loop_in_fast = False

    def step(self, q: Any, q_dot: Any, *, dt: float) -> StepResult:
        """Run one control step: :meth:`StepLoop.step <coavoid.control.loop.StepLoop.step>`.

        On the compiled path (``fast_step``, a cell it serves, and ``__call__`` not
        overridden by a subclass) the result is a
        :class:`~coavoid.control.cooperative.fast_step.LiveStepResult`: the same fields,
        read from buffers that the next ``step`` overwrites (``res.copy()`` keeps one).
        Otherwise the reference path runs.  The two share the loop's state, so a loop
        may switch between them.

        Args:
            q: Joint angles [rad], stacked over the arms, ``(N,)``.
            q_dot: Joint rates [rad/s], ``(N,)``.
            dt: Time since the previous step [s], finite and > 0.

        Returns:
            The step's result.

        Raises:
            InputError: For wrong shapes, non-finite values or ``dt <= 0``.
            CollisionSetError: If ``q`` is inside a pair's collision set.
            NonFiniteTorqueError: If ``tau``, ``V`` or ``Vdot`` is not finite.
        """
        fast = self._fast
        if fast is not None and type(self).__call__ is _CALL:
            if not self._loop_in_fast:
                fast.load(self._loop)
                self._loop_in_fast = True
            return fast.step(q, q_dot, dt)
        if self._loop_in_fast:
            assert fast is not None
            self._loop = fast.export()
            self._loop_in_fast = False
        return StepLoop.step(self, q, q_dot, dt=dt)

    def reset(self) -> None:
        """Restart the loop (:meth:`StepLoop.reset <coavoid.control.loop.StepLoop.reset>`)."""
        self._loop = None
        self._loop_in_fast = False

    def __getstate__(self) -> dict[str, Any]:
        """Return the state to pickle or copy, without the compiled step's buffers.

        Their views would no longer share memory after a copy; the loop's state is kept.

        Returns:
            The instance dictionary to restore with :meth:`__setstate__`.
        """
        state = self.__dict__.copy()
        if self._loop_in_fast:
            assert self._fast is not None
            state["_loop"] = self._fast.export()
        state["_fast"], state["_loop_in_fast"] = None, False
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled or copied controller and build its compiled step's buffers.

        Args:
            state: What :meth:`__getstate__` returned.
        """
        self.__dict__.update(state)
        if self.fast_step and fast_step_supports(self.cell):
            self._fast = FastStep(self)

    @property
    def internal(self) -> np.ndarray | None:
        """The controller states ``z`` the loop holds (``None`` before the first step)."""
        if self._loop_in_fast:
            assert self._fast is not None
            return self._fast.internal()
        return StepLoop.internal.fget(self)  # type: ignore[attr-defined]

    @property
    def n_internal(self) -> int:
        """Number of controller states: ``2 n_dof + 6 n_arms``.

        Per arm with m joints, 2m + 6 values from index ``2 s + 6 a`` (s its first joint,
        a its index): the filtered joint velocity (m) [rad/s], the dwell timer [s], the
        detour goal offset (m, piecewise constant) [rad], the detour start time [s] (0: no
        detour); for ``detour_mode = "yield"`` and ``"escalate"``, the set of arms it
        yields to (a bit mask, 0: none) and whether it has reached its goal once (0 or 1);
        for ``"escalate"``, the stage its next stall gets (0 deflect, 1 yield, 2 waypoint)
        and its goal error when it last escalated [rad] (0: never).
        """
        return 2 * self.cell.n_dof + 6 * self.cell.n_arms

    def _zb(self, a: int) -> int:
        return int(z_base(int(self.cell.offsets[a]), a))

    def initial_internal(self, qd0: np.ndarray | None = None,
                         q0: np.ndarray | None = None) -> np.ndarray:
        """Return the controller states at the start.

        The filtered joint velocities start at ``qd0``, every timer, offset and flag at 0.

        Args:
            qd0: Initial stacked joint velocities [rad/s], ``(n_dof,)``; ``None``: zeros.
            q0: The start configuration (unused: these states do not depend on it).

        Returns:
            The states ``z``, ``(n_internal,)`` (layout: :attr:`n_internal`).
        """
        z = np.zeros(self.n_internal)
        if qd0 is not None:
            for a, s in enumerate(self.cell.slices):
                zb = self._zb(a)
                z[zb:zb + s.stop - s.start] = np.asarray(qd0, dtype=float)[s]
        return z

    def goal_offsets(self, z: np.ndarray) -> np.ndarray:
        """Return the detour offsets of the goals held in ``z``.

        Args:
            z: Controller states, ``(n_internal,)``.

        Returns:
            The offsets over the stacked joints [rad], ``(n_dof,)`` (0 without detours).
        """
        out = np.zeros(self.cell.n_dof)
        for a, s in enumerate(self.cell.slices):
            m = s.stop - s.start
            zb = self._zb(a)
            out[s] = z[zb + m + 1:zb + 2 * m + 1]
        return out

    def supervise(self, t: float, state: State, out: ControlOutput, z: np.ndarray
                  ) -> tuple[np.ndarray, list[str]]:
        """Run the detour supervisor, called by the integrator once per sample (discrete time).

        Off when ``detour_step = 0``, else
        :func:`~coavoid.control.cooperative.supervisor.supervise_deflect`,
        :func:`~coavoid.control.cooperative.supervisor.supervise_yield` or
        :func:`~coavoid.control.cooperative.supervisor.supervise_escalate` by
        ``detour_mode``.

        Args:
            t: Sample time [s].
            state: The cell's state at ``t``.
            out: The controller's output at ``t``.
            z: Controller states, ``(n_internal,)``.

        Returns:
            The new states ``z`` and the labels of the events at ``t``.
        """
        if self.detour_step <= 0.0:
            return z, []
        if self.detour_mode == "yield":
            return supervise_yield(self, t, state, z)
        if self.detour_mode == "escalate":
            return supervise_escalate(self, t, state, out, z)
        return supervise_deflect(self, t, state, out, z)

    def trigger_params(self) -> TriggerParams:
        """Return the constant arguments of the compiled supervisor trigger.

        :func:`~coavoid.control.cooperative.trigger.supervisor_may_act` with them is False
        only at samples where :meth:`supervise` returns no labels and leaves ``z`` as it is,
        so a compiled loop calls :meth:`supervise` only where it is True.

        Returns:
            The :class:`~coavoid.control.cooperative.trigger.TriggerParams`.
        """
        c = self.cell
        mode = MODE_OFF if self.detour_step <= 0.0 else {
            "yield": MODE_YIELD, "escalate": MODE_ESCALATE}.get(self.detour_mode, MODE_DEFLECT)
        return TriggerParams(
            mode=mode, offsets=np.ascontiguousarray(c.offsets, dtype=np.int64),
            pair_arms=np.ascontiguousarray(c.pair_arms, dtype=np.int64).reshape(c.n_pairs, 2),
            R=np.ascontiguousarray(c.R, dtype=float),
            q_goal=self.q_goal,
            stall_dwell=np.array([float(g.stall_dwell) for g in self.gains]),
            stall_error=np.array([float(g.stall_error) for g in self.gains]),
            detour_tol=float(self.detour_tol), detour_timeout=float(self.detour_timeout))

    def compiled_law(self) -> LawParams:
        """Return the compiled law's parameters, for fused kernels.

        :func:`~coavoid.control.cooperative.law.control_law` and
        :func:`~coavoid.control.cooperative.law.law_into` evaluate this controller with
        them, as ``__call__`` does.  Controllers without a compiled law return ``None``
        (:meth:`coavoid.control.base.Controller.compiled_law`).

        Returns:
            The :class:`~coavoid.control.cooperative.law.LawParams` (read-only).
        """
        return self._law

    def __call__(
        self, state: State, z: np.ndarray | None = None, *, branch: np.ndarray | None = None,
        d: np.ndarray | None = None, w_given: np.ndarray | None = None,
    ) -> ControlOutput:
        """Evaluate the law on ``state`` (reads nothing else of the robot).

        Args:
            state: The cell's state (``q``, ``qd``, ``M``, ``phi``, ``grad``, ``phidot``,
                ``tangent``).
            z: Controller states, ``(n_internal,)``; ``None``: zeros.
            branch: Per pair, for integrators that handle the switch of ``W``: ``-1``
                natural rule, ``0`` receding, ``1`` approaching, ``2`` use ``w_given``;
                ``None``: natural everywhere.
            d: Disturbance torque [N m], ``(n_dof,)``, read for ``Vdot`` only (its
                ``qd^T d`` term); ``None``: zeros.
            w_given: Weights ``W`` of the pairs whose ``branch`` is ``2`` [m/s],
                ``(n_pairs,)``; ``None``: zeros.

        Returns:
            The torques, the pair diagnostics, ``V`` [J], ``Vdot`` [W] and ``zdot``.

        Raises:
            InputError: If ``state`` or ``z`` do not fit this controller's cell.
        """
        if not (state.q.shape == self._shapes[0] and state.phi.shape == self._shapes[1]
                and (z is None or getattr(z, "shape", None) == self._shapes[2])):
            check_fits(self.cell, self.n_internal, state, z)  # raises, and says why
        # a contiguous z: one compiled specialization of the law for every caller
        z = np.zeros(self.n_internal) if z is None else np.ascontiguousarray(z, dtype=float)
        out = np.zeros(self._n_out)  # fresh per call: the outputs are views of it
        V, Vdot = control_law_packed(
            self._ints, self._floats, state.q, state.qd, state.M, state.phi, state.grad,
            state.phidot, state.tangent, z, self._zero_d if d is None else d,
            self._natural if branch is None else branch,
            self._zero_w if w_given is None else w_given, out)
        c = self._cuts
        return ControlOutput(out[c[0]], out[c[1]], out[c[2]], out[c[3]], out[c[4]], out[c[5]],
                             out[c[6]], out[c[7]], V, Vdot, out[c[8]], out[c[9]])


_CALL = CooperativeController.__call__
"""The law the compiled step evaluates (a subclass that overrides it gets the reference)."""
