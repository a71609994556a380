"""A scenario under torque limits, run by each of the controllers the limit studies compare.

The variants of ``coavoid robustness --bounded`` (:mod:`coavoid.studies.bounded`) and its
randomized swaps (:mod:`coavoid.campaign.limits`): every joint limited to one effort
limit ``τ̄`` (``[[arms]] torque_limit``), the MuJoCo plant with its actuators saturated at
it (``plant.torque_limit = "urdf"``), ``safety.allow_unguaranteed`` so that a run the
theorem does not cover still runs, and one of :data:`LIMIT_CONTROLLERS`:

* ``bounded``: ``controller.limits = "urdf"``, ``gains = "auto"`` (the gains reset to the
  defaults so that the rule chooses them);
* ``paper, saturated``: the scenario's own law and gains, the actuators clipping it;
* ``auto, saturated``: the paper's law with the auto gains, clipped likewise;
* ``cbf-qp``: the CBF-QP filter with ``|u_j| <= τ̄`` as constraints (on ``u``, the torque
  without the gravity compensation, as ``cbf-qp`` bounds it), clipped likewise.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from coavoid.control import options as o
from coavoid.scenarios.schema import Scenario
from coavoid.sim.status import FINISHED

__all__ = ["LIMIT_CONTROLLERS", "limit_row", "limited"]

LIMIT_CONTROLLERS = ("bounded", "paper, saturated", "auto, saturated", "cbf-qp")
"""The controllers compared."""

# the paper's gains, reset to their defaults so that gains = "auto" chooses them
_RESET = {"kp": o.K_P, "kv": o.K_V, "mu_o": o.MU_O, "rho": o.RHO, "mu_eps": o.MU_EPS,
          "k_eps": o.K_EPS}


def limited(base: Scenario, controller: str, limit: float, duration: float) -> Scenario:
    """Return ``base`` with every joint limited to ``limit`` under ``controller``.

    Args:
        base: The scenario.
        controller: One of :data:`LIMIT_CONTROLLERS`.
        limit: The effort limit of every joint [N m].
        duration: The simulated time [s].

    Returns:
        The variant (module docstring).
    """
    ctl: dict[str, Any] = {}
    if controller == "bounded":
        ctl = {**_RESET, "limits": "urdf", "gains": "auto"}
    elif controller == "auto, saturated":
        ctl = {**_RESET, "gains": "auto"}
    elif controller == "cbf-qp":
        ctl = {"kind": "cbf-qp"}
    s = base.replace(controller=ctl, duration=duration,
                     plant={"engine": "mujoco", "torque_limit": "urdf"})
    return dataclasses.replace(
        s, arms=tuple(dataclasses.replace(a, torque_limit=limit) for a in s.arms),
        safety=dataclasses.replace(s.safety, allow_unguaranteed=True))


def limit_row(controller: str, limit: float, setup: Any, m: dict[str, Any]
              ) -> dict[str, Any]:
    """Return one run's row: the theorem's prediction and what the run measured.

    Args:
        controller: One of :data:`LIMIT_CONTROLLERS`.
        limit: The effort limit [N m].
        setup: The run's :class:`~coavoid.scenarios.build.Setup`.
        m: The run's metrics (``metrics.json``, the plant's keys included).

    Returns:
        The row: safe (no MuJoCo contact, no ``φ <= r``, a finished status), converged,
            the limit ratios and ``limits_guaranteed``.
    """
    rep = setup.limits
    safe = (not m.get("plant_contacts") and not m["collided"] and m["status"] in FINISHED)
    return {
        "controller": controller, "torque_limit": limit,
        "predicted_guaranteed": None if rep is None else rep.met,
        "level": None if rep is None else rep.level,
        "safe": bool(safe), "converged": bool(m["converged"]), "status": m["status"],
        "min_distance": m["min_distance"], "plant_contacts": m.get("plant_contacts"),
        "final_error": m["final_error"], "convergence_time": m["convergence_time"],
        "max_torque_ratio": m.get("max_torque_ratio"),
        "plant_max_torque_ratio": m.get("plant_max_torque_ratio"),
        "max_velocity_ratio": m.get("max_velocity_ratio"),
        "limits_guaranteed": m.get("limits_guaranteed"), "wall_time_s": m["wall_time_s"],
    }
