"""What the simulator, the metrics and the reports need of a controller.

The closed-form law
(:class:`~coavoid.control.cooperative.controller.CooperativeController`) and the CBF-QP
filter (:class:`~coavoid.control.cbf_qp.controller.CbfQpController`) both provide it.  A controller
reads a :class:`~coavoid.model.cell.State` and its own states ``z`` and returns a
:class:`~coavoid.control.cooperative.controller.ControlOutput`; ``u`` excludes the gravity
compensation, which the plant adds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from coavoid.control.gains import ArmGains
from coavoid.errors import InputError
from coavoid.model.cell import Cell, State


def check_fits(cell: Cell, n_internal: int, state: State, z: Any) -> None:
    """Check that ``state`` and ``z`` fit a controller of ``cell`` with ``n_internal`` states.

    Every controller's ``__call__`` starts with it.

    Args:
        cell: The controller's cell.
        n_internal: The number of its own states.
        state: The State given.
        z: The controller states given, an array (``None``: the initial ones, always
            fits).

    Raises:
        InputError: If the State is not of a cell with the same joint and pair counts, or
            ``z`` is not ``(n_internal,)``.
    """
    z_shape = (n_internal,) if z is None else getattr(z, "shape", None)
    if z_shape != (n_internal,) or state.q.shape != (cell.n_dof,) \
            or state.phi.shape != (cell.n_pairs,):
        raise InputError(f"state/z do not fit this controller's cell ({cell.n_dof} joints, "
                         f"{cell.n_pairs} pairs, {n_internal} controller states; got "
                         f"{state.q.shape[0]} joints, {state.phi.shape[0]} pairs, z of shape "
                         f"{np.shape(z)})")


def supervisor_changed(z: np.ndarray, z_new: np.ndarray) -> bool:
    """Return whether a detour supervisor's new controller states differ from ``z``.

    The callers of ``supervise`` write ``z_new`` back (and evaluate the law again) when
    this is True; only a labelled change is a goal switch (V rebased).  Besides its goal
    switches the supervisor keeps bookkeeping in ``z`` that is not an event (a stall
    timer reset, an arm's "reached its goal once" flag, its stage and record).

    Args:
        z: The controller states passed to the supervisor.
        z_new: The states it returned.

    Returns:
        True when some entry differs.
    """
    return z_new is not z and not np.array_equal(z, z_new)


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Torques and diagnostics of one evaluation (stacked over arms / pairs).

    ``u`` is the commanded torque without gravity compensation (the plant receives
    ``u + G``).  ``V`` and ``Vdot`` are the certificate of ``docs/math.md``
    (Certificate), ``zdot`` the rate of the controller's own states, ``eps_amp`` the
    perturbation amplitude per arm.  For the closed-form law (see ``docs/math.md``,
    The law):

    .. math::

        u = u_o + u_a − k_v q̇ + u_d + u_ε

    Attributes:
        u: Commanded torque without gravity compensation [N m], ``(n_dof,)``.
        u_o: Tracking torque (paper eq. 5) [N m], ``(n_dof,)``.
        u_a: Avoidance torque (paper eqs. 8-9, 12) [N m], ``(n_dof,)``.
        u_d: Robust term [N m], ``(n_dof,)``.
        u_eps: Deadlock perturbation [N m], ``(n_dof,)``.
        W: Velocity weight of every pair [m/s], ``(n_pairs,)``.
        Va: Barrier ``V_a(phi)`` of every pair, ``(n_pairs,)``.
        dVa: Its derivative ``V_a'(phi)`` [1/m], ``(n_pairs,)``.
        V: The certificate ``V`` [J].
        Vdot: Its rate ``dV/dt`` [W].
        zdot: Rate of the controller's own states, ``(n_internal,)``.
        eps_amp: Perturbation amplitude per arm [N m], ``(n_arms,)``.
        feasible: False when an optimisation-based controller found no admissible torque.
        info: Solver diagnostics of optimisation-based controllers ("" for the closed
            form).
    """

    u: np.ndarray
    u_o: np.ndarray
    u_a: np.ndarray
    u_d: np.ndarray
    u_eps: np.ndarray
    W: np.ndarray
    Va: np.ndarray
    dVa: np.ndarray
    V: float
    Vdot: float
    zdot: np.ndarray
    eps_amp: np.ndarray
    feasible: bool = True
    """False when an optimisation-based controller found no admissible torque."""
    info: str = ""
    """Solver diagnostics of optimisation-based controllers ("" for the closed form)."""


class Controller(Protocol):
    """The controller interface of :func:`~coavoid.sim.simulate.simulate`.

    Attributes:
        cell: The cell the controller drives.
        kind: The controller kind, one of
            :data:`~coavoid.control.options.CONTROLLER_KINDS`.
        q_goal: The stacked goal joint values [rad], ``(n_dof,)``.
        gains: One :class:`~coavoid.control.gains.ArmGains` per arm.
        detour_step: Detour supervisor step [rad] (0: off).
        goal_tol: Goal tolerance [rad], finite and > 0: the runs' ``converged`` and
            ``stalled`` read it (:mod:`coavoid.sim.liveness`).
    """

    cell: Cell
    kind: str
    q_goal: np.ndarray
    gains: tuple[ArmGains, ...]
    detour_step: float
    goal_tol: float

    @property
    def n_internal(self) -> int:
        """Return the number of the controller's own states (0: none)."""
        ...

    def initial_internal(self, qd0: np.ndarray | None = None,
                         q0: np.ndarray | None = None) -> np.ndarray:
        """Return the controller states at the start.

        Args:
            qd0: The initial stacked joint velocities [rad/s], ``(n_dof,)``, if known.
            q0: The start configuration [rad], ``(n_dof,)``, if known (a controller whose
                states start from it, such as the bounded law's reference, reads it).

        Returns:
            The states ``z``, ``(n_internal,)``.
        """
        ...

    def goal_offsets(self, z: np.ndarray) -> np.ndarray:
        """Return the offsets of the goals held in ``z``.

        Args:
            z: The controller states, ``(n_internal,)``.

        Returns:
            The goal offsets over the stacked joints [rad], ``(n_dof,)``.
        """
        ...

    def supervise(self, t: float, state: State, out: ControlOutput, z: np.ndarray
                  ) -> tuple[np.ndarray, list[str]]:
        """Supervise in discrete time, once per sample.

        Args:
            t: The sample time [s].
            state: The cell's state at ``t``.
            out: The controller's output at ``t``.
            z: The controller states, ``(n_internal,)``.

        Returns:
            The new states ``z`` and the labels of the events at ``t``.
        """
        ...

    def __call__(self, state: State, z: np.ndarray | None = None, *,
                 branch: np.ndarray | None = None, d: np.ndarray | None = None,
                 w_given: np.ndarray | None = None) -> ControlOutput:
        """Evaluate the controller at ``state``.

        Args:
            state: The cell's state.
            z: The controller states, ``(n_internal,)``; ``None``: zeros.
            branch: Per pair, for integrators that handle the switch of ``W``: ``-1``
                natural rule, ``0`` receding, ``1`` approaching, ``2`` use ``w_given``.
            d: A disturbance torque the law may read [N m], ``(n_dof,)``.
            w_given: The weights ``W`` of the pairs whose ``branch`` is ``2`` [m/s],
                ``(n_pairs,)``.

        Returns:
            The torques and diagnostics.
        """
        ...

    def compiled_law(self) -> Any:
        """Return the parameters of this controller's compiled law, or ``None``.

        With them a fused compiled kernel evaluates the controller exactly as ``__call__``
        does (the closed-form law's :class:`~coavoid.control.cooperative.law.LawParams`);
        with ``None`` the simulators call the controller.
        """
        ...


class NoInternalStates:
    """The protocol's state methods for a controller without states of its own.

    No ``z``, no goal switches, nothing to supervise: the CBF-QP filter and the MPC.
    """

    @property
    def n_internal(self) -> int:
        """Return 0: no controller states."""
        return 0

    def initial_internal(self, qd0: np.ndarray | None = None,
                         q0: np.ndarray | None = None) -> np.ndarray:
        """Return an empty vector: no states.

        Args:
            qd0: Ignored.
            q0: Ignored.

        Returns:
            ``(0,)`` zeros.
        """
        return np.zeros(0)

    def goal_offsets(self, z: np.ndarray) -> np.ndarray:
        """Return zero offsets: the goals never move.

        Args:
            z: Ignored.

        Returns:
            Zeros [rad], ``(n_dof,)``.
        """
        ctrl: Any = self
        return np.zeros(ctrl.cell.n_dof)

    def supervise(self, t: float, state: State, out: ControlOutput, z: np.ndarray
                  ) -> tuple[np.ndarray, list[str]]:
        """Return ``z`` unchanged and no events: nothing to supervise.

        Args:
            t: Ignored.
            state: Ignored.
            out: Ignored.
            z: The (empty) controller states.

        Returns:
            ``(z, [])``.
        """
        return z, []

    def compiled_law(self) -> None:
        """No compiled law: the simulators call the controller."""
        return None
