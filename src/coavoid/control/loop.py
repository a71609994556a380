"""One control step for a user's own loop: ``controller.step(q, qd, dt=...)``.

The simulator owns the closed loop (it integrates ``x = [q, qd, z]``); a real robot's
loop does not.  :class:`StepLoop` gives every controller a ``step`` that does, per call,
what :func:`~coavoid.sim.simulate.simulate` does at one control instant with
``control_period = dt`` (a zero-order hold):

1. advance the controller's own states ``z`` (the deadlock detector's filtered joint
   speed and dwell timer; see ``n_internal``) over the elapsed ``dt`` with the rate
   ``zdot`` of the previous call, held: ``z += dt zdot`` (the simulator's held RK4 step
   does exactly this), and the controller's clock ``t += dt``;
2. compute the :class:`~coavoid.model.cell.State` at ``(q, qd)``; refuse a state inside
   a collision set (some ``phi_k <= r_k``: the closed-form law is undefined there) with
   :class:`~coavoid.errors.CollisionSetError`, from the distances the State holds;
3. evaluate the law, and run the detour supervisor (``supervise``, a no-op unless
   ``detour_step > 0``); if it switches a goal, evaluate the law again at the switched
   states, as the simulator does;
4. return the torque to send, ``tau = u + G(q)``: the law's ``u`` assumes exact gravity
   compensation (``u* = u + G``, see ``docs/math.md``, Plant), and the certificate
   with it.  A ``tau``, ``V`` or ``Vdot`` that is not finite is never returned:
   :class:`~coavoid.errors.NonFiniteTorqueError`.

The first call after construction or :meth:`StepLoop.reset` starts the clock at 0 and
``z`` at ``initial_internal(qd)``; its ``dt`` is checked but not integrated.  A call that
raises leaves the loop as it was (clock, ``z``, the rate of the last call).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from coavoid.control.base import supervisor_changed
from coavoid.errors import CollisionSetError, InputError, NonFiniteTorqueError

if TYPE_CHECKING:
    from coavoid.control.base import ControlOutput
    from coavoid.model.cell import State

VDOT_TOL = 1e-9
"""Tolerance of ``vdot_ok``: it holds when ``Vdot <= VDOT_TOL (1 + |V|)``.

The exact V-dot is a sum of non-positive terms, but the perturbation's ``qd^T u_eps`` is
zero only to round-off.
"""


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one :meth:`StepLoop.step` returns (stacked over arms / pairs).

    Joint vectors have the cell's stacked joint count N, pair vectors its pair count P.

    Attributes:
        t: The controller's clock since the last reset [s].
        tau: The joint torque to send, ``u + G`` [N m], ``(N,)``.
        u: The law's torque without gravity compensation [N m], ``(N,)``.
        G: The model's gravity torque at ``q`` [N m], ``(N,)``.
        V: The Lyapunov certificate (see ``docs/math.md``, Certificate).
        Vdot: Its time derivative, exact for the true plant under continuous control;
            a held torque adds an O(dt) error.
        vdot_ok: Whether ``Vdot <= 0`` held (to the tolerance :data:`VDOT_TOL`).
        phi_min: The smallest pair distance [m] (``inf`` without pairs).
        r: The collision radius of that pair [m] (``nan`` without pairs).
        safe: Whether every pair is outside its collision set (``phi > r``): always
            True, since a step inside raises
            :class:`~coavoid.errors.CollisionSetError` (kept for scripts that test it).
        pair: The name of the closest pair (``""`` without pairs).
        pair_index: Its index (``-1`` without pairs).
        phi: All pair distances [m], ``(P,)``.
        W: The avoidance weights, ``(P,)`` (cooperative: ``delta - phidot``
            approaching, 0 receding).
        u_a: The avoidance torque [N m], ``(N,)``.
        u_eps: The deadlock perturbation [N m], ``(N,)``.
        eps_amp: The perturbation amplitude per arm.
        events: The supervisor's labels at this step (goal switches).
        feasible: The solver report of optimisation-based controllers (``True`` for
            the closed form).
        info: The solver diagnostics of optimisation-based controllers.
        state: The full :class:`~coavoid.model.cell.State` of the evaluation.
        output: The full :class:`~coavoid.control.base.ControlOutput` of the
            evaluation.
    """

    t: float
    tau: np.ndarray
    u: np.ndarray
    G: np.ndarray
    V: float
    Vdot: float
    vdot_ok: bool
    phi_min: float
    r: float
    safe: bool
    pair: str
    pair_index: int
    phi: np.ndarray
    W: np.ndarray
    u_a: np.ndarray
    u_eps: np.ndarray
    eps_amp: np.ndarray
    events: tuple[str, ...]
    feasible: bool
    info: str
    state: State
    output: ControlOutput


def _vector(name: str, x: Any, n: int) -> np.ndarray:
    try:
        arr = np.ascontiguousarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {n} numbers") from None
    if arr.shape != (n,):
        raise InputError(f"{name}: expected {n} stacked joint values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: values must be finite (got NaN or inf)")
    return arr


class StepLoop:
    """Mixin of the controllers: :meth:`step` and :meth:`reset` for a user's control loop.

    It needs the controller protocol (``cell``, ``n_internal``, ``initial_internal``,
    ``supervise``, ``__call__``) and keeps its loop state (``z``, the clock, the last
    ``zdot``) on the controller, apart from anything the simulator uses: simulating with
    the same controller neither reads nor changes it.
    """

    _loop: dict[str, Any] | None = None

    def reset(self) -> None:
        """Restart the loop.

        The next :meth:`step` starts the clock at 0 and the controller's states from
        ``initial_internal(qd)``.
        """
        self._loop = None

    @property
    def internal(self) -> np.ndarray | None:
        """The controller states ``z`` the loop holds (``None`` before the first step)."""
        return None if self._loop is None else self._loop["z"].copy()

    def step(self, q: Any, q_dot: Any, *, dt: float) -> StepResult:
        """Run one control step and return the torque to send and the certificate.

        The step follows the module docstring: advance the held states ``z += dt zdot``
        and the clock, evaluate the law at ``(q, q_dot)``, run the detour supervisor,
        and return ``tau = u + G(q)``.  On the first call after construction or
        :meth:`reset`, ``dt`` is checked but not integrated.  A call that raises
        changes nothing: the next call continues from the last successful one.

        Args:
            q: Joint angles [rad], stacked over the arms of the controller's cell,
                ``(N,)``.
            q_dot: Joint rates [rad/s], ``(N,)``.
            dt: Time since the previous step [s], finite and > 0.

        Returns:
            The :class:`StepResult` of this step.

        Raises:
            InputError: For wrong shapes, non-finite values or ``dt <= 0``.
            CollisionSetError: If ``q`` is inside a pair's collision set (``phi <= r``);
                the law is not evaluated.
            NonFiniteTorqueError: If the torque ``tau``, ``V`` or ``Vdot`` computed at
                this state is not finite (e.g. a finite but huge ``q``).
        """
        ctrl: Any = self
        cell = ctrl.cell
        n = cell.n_dof
        q = _vector("q", q, n)
        qd = _vector("q_dot", q_dot, n)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise InputError(f"dt: expected a number of seconds, got {dt!r}") from None
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"dt must be finite and > 0, got {dt!r}")
        # the loop's new values, committed only once the step has succeeded
        loop = self._loop
        if loop is None:
            z = np.asarray(ctrl.initial_internal(qd, q0=q), dtype=float)
            t, tc, names, zero = 0.0, 0.0, cell.pair_names(), np.zeros(n)
        else:
            z, t, tc, names, zero = loop["z"], loop["t"], loop["tc"], loop["names"], loop["0"]
            if loop["zdot"] is not None:
                z = z + dt * loop["zdot"]
                # compensated sum: after k equal steps the clock is k dt to round-off, as
                # the simulator's i * dt (its supervisor compares times against timeouts)
                y = dt - tc
                t_new = t + y
                tc = (t_new - t) - y
                t = t_new
        st = cell.state(q, qd)
        phi, r_all = st.phi, cell.r
        if cell.n_pairs:
            k = int(np.argmin(phi))
            if not np.all(phi > r_all):  # also NaN
                _refuse_state(ctrl.kind, phi, r_all, names)
            phi_min, r, pair = float(phi[k]), float(r_all[k]), names[k]
        else:
            k, phi_min, r, pair = -1, math.inf, math.nan, ""
        out = ctrl(st, z)
        events: tuple[str, ...] = ()
        if ctrl.detour_step > 0.0:
            z_new, labels = ctrl.supervise(t, st, out, z)
            if labels or supervisor_changed(z, z_new):
                z = np.asarray(z_new, dtype=float)
                out = ctrl(st, z)
                events = tuple(labels)
        V, Vdot = float(out.V), float(out.Vdot)
        tau = out.u + st.G
        # tau . 0 is 0 exactly when every tau_j is finite (inf * 0 and NaN * 0 are NaN, and
        # it cannot overflow): a third of the cost of isfinite(tau).all()
        if not (tau.dot(zero) == 0.0 and math.isfinite(V) and math.isfinite(Vdot)):
            _refuse_output(ctrl.kind, tau, V, Vdot, out.info)
        self._loop = {"z": z, "t": t, "tc": tc, "zdot": np.asarray(out.zdot, dtype=float),
                      "names": names, "0": zero}
        return StepResult(
            t=t, tau=tau, u=out.u, G=st.G, V=V, Vdot=Vdot,
            vdot_ok=bool(Vdot <= VDOT_TOL * (1.0 + abs(V))),
            phi_min=phi_min, r=r, safe=True, pair=pair,
            pair_index=k, phi=phi, W=out.W,
            u_a=out.u_a, u_eps=out.u_eps, eps_amp=out.eps_amp, events=events,
            feasible=bool(out.feasible), info=out.info, state=st, output=out,
        )


def _refuse_state(kind: str, phi: np.ndarray, r: np.ndarray, names: list[str]) -> None:
    """Raise for a state with some ``phi_k <= r_k`` (or a NaN distance)."""
    if not np.all(np.isfinite(phi)):
        k = int(np.nonzero(~np.isfinite(phi))[0][0])
        raise NonFiniteTorqueError(f"{kind}: the distance of pair {names[k]} is not finite "
                                   f"({float(phi[k])!r}) at this state", kind=kind, quantity="phi")
    k = int(np.argmin(phi - r))  # the deepest inside its collision set
    raise CollisionSetError(
        f"q: inside the collision set of pair {names[k]} (phi = {phi[k]:.6g} m <= r = "
        f"{r[k]:g} m), where the law is undefined", pair=names[k], pair_index=k,
        distance=float(phi[k]), r=float(r[k]))


def _refuse_output(kind: str, tau: np.ndarray, V: float, Vdot: float, info: str) -> None:
    """Raise for the first of ``tau``, ``V`` and ``Vdot`` that is not finite."""
    bad = np.nonzero(~np.isfinite(tau))[0]
    why = f" ({info})" if info else ""
    if bad.size:
        raise NonFiniteTorqueError(
            f"{kind}: the torque is not finite at this state (joints "
            f"{', '.join(map(str, bad.tolist()))}: {float(tau[bad[0]])!r}){why}", kind=kind,
            quantity="tau")
    for name, value in (("V", V), ("Vdot", Vdot)):
        if not math.isfinite(value):
            raise NonFiniteTorqueError(
                f"{kind}: {name} is not finite ({value!r}) at this state, so its torque is "
                f"not certified (a huge q?){why}", kind=kind, quantity=name)
