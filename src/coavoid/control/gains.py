"""The per-arm gains of the closed-form law, the damping matrix they give, and the checks.

The gains are those of the paper's eq. 11 and section 5 (see ``docs/math.md``, The law);
their valid ranges are :data:`~coavoid.control.options.ARM_GAIN_BOUNDS` (per arm) and
:data:`~coavoid.control.options.PAIR_GAIN_BOUNDS` (per pair, held by the cell).  An
:class:`ArmGains` checks its own values; every controller checks, when it is built, that
it has one per arm and that the cell's pair values are valid (:func:`check_gains`).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coavoid.control import options as o
from coavoid.errors import InputError


@dataclass(frozen=True, kw_only=True)
class ArmGains:
    """Per-arm gains of the law.

    The defaults are those of :mod:`coavoid.control.options` (the paper's section 5.1
    values), the valid ranges those of
    :data:`~coavoid.control.options.ARM_GAIN_BOUNDS`; the values are stored as floats
    (``k_v_joints`` as a tuple of floats).

    Attributes:
        k_p: Tracking gain (its meaning depends on the reading, see
            :func:`~coavoid.control.cooperative.terms.tracking_potential`).
        mu_o: Tracking saturation (``inf``: none).
        k_v: Damping [N m s/rad].
        k_v_joints: Damping per joint [N m s/rad], one value > 0 per joint, replacing
            ``k_v`` (a diagonal K_v keeps -qd^T K_v qd <= 0, and suits arms whose inertia
            matrix is badly conditioned); ``None``: ``k_v`` on every joint.
        rho: Robust-term bound [N m].
        rho_eps: Boundary layer of the robust term [rad/s] (0: pure switching).
        mu_eps: Perturbation amplitude [N m].
        k_eps: The paper detector's threshold.
        stall_speed: ``stall`` detector: filtered joint-speed threshold [rad/s].
        stall_error: ``stall`` detector: joint-error threshold [rad].
        stall_dwell: ``stall`` detector: dwell time [s].
        stall_filter: ``stall`` detector: time constant of the joint-speed filter [s].

    Raises:
        InputError: If a value is not a number in its range (NaN, a negative damping, a
            zero dwell time, ...); the message names the field.
    """

    k_p: float = o.K_P
    mu_o: float = o.MU_O
    k_v: float = o.K_V
    k_v_joints: tuple[float, ...] | None = None
    rho: float = o.RHO
    rho_eps: float = o.RHO_EPS
    mu_eps: float = o.MU_EPS
    k_eps: float = o.K_EPS
    stall_speed: float = o.STALL_SPEED
    stall_error: float = o.STALL_ERROR
    stall_dwell: float = o.STALL_DWELL
    stall_filter: float = o.STALL_FILTER

    def __post_init__(self) -> None:
        """Check every value against its range and store it as a float."""
        for name, bound in o.ARM_GAIN_BOUNDS.items():
            value = getattr(self, name)
            if name == "k_v_joints":
                if value is None:
                    continue
                if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
                    raise InputError(f"k_v_joints: expected one number per joint, got {value!r}")
                value = tuple(checked_number(f"k_v_joints[{j}]", v, bound)
                              for j, v in enumerate(value))
            else:
                value = checked_number(name, value, bound)
            object.__setattr__(self, name, value)


def checked_number(name: str, value: Any, bound: o.Bound) -> float:
    """Return ``value`` as a float after checking it is a real number within ``bound``.

    Args:
        name: The name of the value, for the message.
        value: The value given.
        bound: Its valid range.

    Returns:
        ``float(value)``.

    Raises:
        InputError: If ``value`` is not a real number (a bool is not) or not in ``bound``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name}: expected a number, got {value!r}")
    x = float(value)
    if not bound.admits(x):
        raise InputError(f"{name} must be {bound}, got {x!r}")
    return x


def check_gains(gains: Any, cell: Any) -> tuple[ArmGains, ...]:
    """Return ``gains`` as a tuple after checking them and the cell's pair values.

    Every controller calls it when it is built: one :class:`ArmGains` per arm (each
    checked its own values), and the pair values of the cell, which the controllers read
    (:func:`check_pair_values`).

    Args:
        gains: The gains given, one :class:`ArmGains` per arm.
        cell: The cell (its arms and pairs).

    Returns:
        The gains, as a tuple.

    Raises:
        InputError: If ``gains`` is not one ArmGains per arm, or a pair value is out of
            range (the message names the pair and the value).
    """
    try:
        gains = tuple(gains)
    except TypeError:
        raise InputError(f"gains: expected one ArmGains per arm, got {gains!r}") from None
    if len(gains) != cell.n_arms or not all(isinstance(g, ArmGains) for g in gains):
        raise InputError(f"gains: need one ArmGains per arm ({cell.n_arms}), got "
                         f"{[type(g).__name__ for g in gains]}")
    check_pair_values(cell)
    return gains


def check_pair_values(cell: Any) -> None:
    """Check every pair's ``r``, ``R``, ``k_a`` and ``delta`` (the cell's arrays).

    The ranges are :data:`~coavoid.control.options.PAIR_GAIN_BOUNDS`, with ``r < R``.

    Args:
        cell: The cell.

    Raises:
        InputError: If a value is out of range; the message names the pair and the value.
    """
    values = {name: np.asarray(getattr(cell, name), dtype=float) for name in o.PAIR_GAIN_BOUNDS}
    for k, label in enumerate(cell.pair_names()):
        for name, bound in o.PAIR_GAIN_BOUNDS.items():
            checked_number(f"pair {label}: {name}", values[name][k], bound)
        r, R = float(values["r"][k]), float(values["R"][k])
        if not r < R:
            raise InputError(f"pair {label}: need r < R, got r = {r!r}, R = {R!r}")


def joint_damping(gains: tuple[ArmGains, ...], arms: tuple[Any, ...]) -> np.ndarray:
    """Return the diagonal of K_v over the stacked joints.

    Args:
        gains: One :class:`ArmGains` per arm.
        arms: The arms, in the cell's order.

    Returns:
        ``k_v`` on every joint of an arm, or its ``k_v_joints`` [N m s/rad],
            ``(n_dof,)``.

    Raises:
        InputError: If an arm's ``k_v_joints`` has not one value per joint (its values
            are checked by :class:`ArmGains`).
    """
    k_v: list[float] = []
    for g, arm in zip(gains, arms, strict=True):
        if g.k_v_joints is None:
            k_v += [g.k_v] * arm.n_dof
        else:
            if len(g.k_v_joints) != arm.n_dof:
                raise InputError(f"k_v_joints of arm {arm.name}: need {arm.n_dof} values > 0, "
                                 f"got {len(g.k_v_joints)}")
            k_v += [float(v) for v in g.k_v_joints]
    return np.array(k_v, dtype=float)
