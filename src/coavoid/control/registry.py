"""Controller kinds and their builders: the one place that maps a kind to its class.

Every consumer (:func:`coavoid.scenarios.build.build`, :func:`coavoid.api.make_controller`,
``coavoid compare`` and the campaign's variants) looks a kind up here and calls
:meth:`ControllerKind.build` with the cell, the stacked goal, one
:class:`~coavoid.control.gains.ArmGains` per arm, the ``kp`` reading and the kind's own
options.  The classes are imported by the builder only, so that a kind with heavy
dependencies (``mpc`` and casadi) costs nothing until it is built.

Adding a controller: one new module with its class (a dataclass whose ``__init__`` takes
``cell``, ``q_goal``, ``gains``, ``kp_reading`` and its options; see
:class:`~coavoid.control.base.Controller`), its name in
:data:`~coavoid.control.options.CONTROLLER_KINDS`, and one :class:`ControllerKind` line in
:data:`KINDS`; scenario keys of its own also need their fields in
:class:`~coavoid.scenarios.schema.ControllerSpec`.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

from coavoid.control import options as o
from coavoid.errors import InputError

__all__ = ["COMMON_KEYS", "KINDS", "ControllerKind", "get", "has_certificate",
           "kinds_with_option"]

BASE_ARGUMENTS = ("cell", "q_goal", "gains", "kp_reading")
"""The arguments every builder takes (the kind's options come on top)."""


def _per_pair(cell: Any, options: dict[str, Any]) -> dict[str, Any]:
    """A scalar ``eta`` (the scenario's one value) becomes one value per pair."""
    eta = options.get("eta")
    if eta is not None and np.ndim(eta) == 0:
        options["eta"] = np.full(cell.n_pairs, float(eta))
    return options


def _frozen(mapping: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping or {}))


@dataclasses.dataclass(frozen=True, kw_only=True)
class ControllerKind:
    """One controller kind and how to build it.

    Attributes:
        name: The kind, as a scenario's ``controller.kind`` and
            :func:`coavoid.make_controller` spell it.
        module: The module of the controller's class (imported when the kind is built).
        cls: The name of the controller's class in ``module``.
        fixed: Arguments of the class that the kind fixes (the closed-form kinds share
            one class and pass their ``kind``).
        scenario_keys: ``[controller]`` key of a scenario -> option of the class.
        scenario_top_keys: Top-level scenario keys the class takes as options of the same
            name.
        required: Options :func:`coavoid.make_controller` refuses to go without -> what
            they are.
        per_joint_torque_limit: The kind applies the per-arm ``torque_limit`` overrides
            (as one bound per joint); the other kinds with a ``torque_limit`` option
            refuse them.
        deadlock_handling: The kind uses the deadlock perturbation and the detours; a
            comparison turns them off for a kind without.
        planar_end_effector_only: The kind handles planar arms with end-effector geometry
            only.
        adapt: Turns the options of a scenario into the class's (e.g. one value per
            pair); ``None``: the options go as they are.
        certificate: The kind's ``V`` is a Lyapunov certificate: it does not rise between
            goal switches (the closed-form kinds, Theorem 1), so a run whose ``V`` rises
            beyond the integration tolerance is ``uncertified``.  The optimisation-based
            kinds report the tracking task's ``V`` with no such guarantee (a safety filter
            may raise it), so their runs are not judged by it.
    """

    name: str
    module: str
    cls: str
    fixed: Mapping[str, Any] = dataclasses.field(default_factory=_frozen)
    scenario_keys: Mapping[str, str] = dataclasses.field(default_factory=_frozen)
    scenario_top_keys: tuple[str, ...] = ()
    required: Mapping[str, str] = dataclasses.field(default_factory=_frozen)
    per_joint_torque_limit: bool = False
    deadlock_handling: bool = True
    planar_end_effector_only: bool = False
    adapt: Callable[[Any, dict[str, Any]], dict[str, Any]] | None = None
    certificate: bool = True

    def controller_class(self) -> type:
        """Return the controller's class (imports its module).

        Returns:
            The class ``module.cls``.
        """
        cls: type = getattr(importlib.import_module(self.module), self.cls)
        return cls

    def option_names(self) -> frozenset[str]:
        """Return the options the class takes besides the builder's base arguments.

        Returns:
            The names of the class's ``__init__`` fields, without
                :data:`BASE_ARGUMENTS` and the kind's ``fixed`` arguments.
        """
        fields = dataclasses.fields(self.controller_class())
        return frozenset(f.name for f in fields if f.init) - set(BASE_ARGUMENTS) - set(
            self.fixed)

    def build(self, cell: Any, q_goal: np.ndarray, gains: Sequence[Any], kp_reading: str,
              **options: Any) -> Any:
        """Return the controller of this kind for ``cell``.

        Args:
            cell: The cell to control.
            q_goal: The stacked goal joint values, ``(n_dof,)`` [rad].
            gains: One :class:`~coavoid.control.gains.ArmGains` per arm (the class
                checks them, :func:`~coavoid.control.gains.check_gains`).
            kp_reading: The reading of ``k_p``, one of
                :data:`~coavoid.control.options.KP_READINGS`.
            **options: The kind's own options (after ``adapt``, if set), among
                :meth:`option_names`.

        Returns:
            An instance of :meth:`controller_class`.
        """
        if self.adapt is not None:
            options = self.adapt(cell, dict(options))
        return self.controller_class()(cell=cell, q_goal=q_goal, gains=gains,
                                       kp_reading=kp_reading, **self.fixed, **options)


COMMON_KEYS: Mapping[str, str] = _frozen({"goal_tol": "goal_tol"})
"""The ``[controller]`` keys of a scenario every kind takes (each class has the option):
the goal tolerance of its runs' ``converged`` and ``stalled``."""

_COOPERATIVE = "coavoid.control.cooperative.controller"
_CLOSED_FORM_KEYS = _frozen({"deadlock_detector": "detector", "eta": "eta",
                             "detour_step": "detour_step", "detour_timeout": "detour_timeout",
                             "detour_tol": "detour_tol", "detour_mode": "detour_mode",
                             **COMMON_KEYS})

KINDS: Mapping[str, ControllerKind] = MappingProxyType({k.name: k for k in (
    *(ControllerKind(name=kind, module=_COOPERATIVE, cls="CooperativeController",
                     fixed=_frozen({"kind": kind}), scenario_keys=_CLOSED_FORM_KEYS,
                     adapt=_per_pair) for kind in o.CLOSED_FORM_KINDS),
    ControllerKind(name=o.CBF_QP_KIND, module="coavoid.control.cbf_qp.controller",
                   cls="CbfQpController",
                   scenario_keys=_frozen({"cbf_alpha1": "alpha1", "cbf_alpha2": "alpha2",
                                          "cbf_margin": "margin", "cbf_weight": "weight",
                                          "qp_solver": "qp_solver",
                                          "torque_limit": "torque_limit",
                                          **COMMON_KEYS}),
                   per_joint_torque_limit=True, deadlock_handling=False, certificate=False),
    ControllerKind(name=o.MPC_KIND, module="coavoid.control.mpc.controller",
                   cls="MpcController",
                   scenario_keys=_frozen({"mpc_horizon": "horizon",
                                          "mpc_torque_weight": "torque_weight",
                                          "mpc_margin": "margin",
                                          "torque_limit": "torque_limit",
                                          **COMMON_KEYS}),
                   scenario_top_keys=("control_period",),
                   required=_frozen({"control_period": "the period of its plan, s"}),
                   deadlock_handling=False, planar_end_effector_only=True,
                   certificate=False),
)})
"""Every controller kind, in the order of :data:`~coavoid.control.options.CONTROLLER_KINDS`."""


def get(kind: str) -> ControllerKind:
    """Return the registered kind ``kind``.

    Args:
        kind: A controller kind, one of :data:`~coavoid.control.options.CONTROLLER_KINDS`.

    Returns:
        Its entry of :data:`KINDS`.

    Raises:
        InputError: If ``kind`` is not registered.
    """
    try:
        return KINDS[kind]
    except (KeyError, TypeError):
        raise InputError(f"unknown controller kind {kind!r}; valid: "
                         f"{', '.join(o.CONTROLLER_KINDS)}") from None


def kinds_with_option(option: str) -> tuple[str, ...]:
    """Return the kinds whose scenario keys include ``option``.

    Args:
        option: A ``[controller]`` key of a scenario, e.g. ``"torque_limit"``.

    Returns:
        The names of those kinds, in the order of :data:`KINDS`.
    """
    return tuple(k.name for k in KINDS.values() if option in k.scenario_keys)


def has_certificate(controller: Any) -> bool:
    """Return whether a controller's ``V`` is a certificate its runs are judged by.

    Args:
        controller: A controller; its ``kind`` attribute names its registered kind.

    Returns:
        :attr:`ControllerKind.certificate` of its kind; True for a controller of no
            registered kind (its ``V`` is checked rather than trusted).
    """
    entry = KINDS.get(getattr(controller, "kind", None))  # type: ignore[arg-type]
    return True if entry is None else entry.certificate
