"""A scenario under another controller kind, as ``coavoid compare`` and the campaigns run it.

The kinds without deadlock handling get the perturbation and the
detours off, a kind that plans in control periods gets
:data:`~coavoid.control.options.MPC_CONTROL_PERIOD` when the scenario sets none, and a kind
limited to planar end-effector cells does not apply to the others (see
``docs/baselines.md``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from coavoid.control import registry
from coavoid.control.options import MPC_CONTROL_PERIOD
from coavoid.scenarios.schema import Scenario

__all__ = ["NOT_APPLICABLE", "controller_variant"]

NOT_APPLICABLE = "not applicable"
"""The status of a run whose controller does not apply to its scenario."""


def controller_variant(s: Scenario, kind: str) -> Scenario | str:
    """Return scenario ``s`` under controller ``kind``, or the reason it does not apply.

    The registry entry of ``kind`` decides: a kind without deadlock handling runs with
    ``mu_eps = 0`` and ``detour_step = 0``; a kind that needs ``control_period`` gets
    :data:`~coavoid.control.options.MPC_CONTROL_PERIOD` when the scenario sets none; a kind
    limited to planar end-effector cells does not apply to the others.

    Args:
        s: The scenario as written.
        kind: A controller kind (an unknown one is left to the schema to refuse).

    Returns:
        The variant scenario, or a string starting with ``"not applicable"``.
    """
    entry = registry.KINDS.get(kind)
    if entry is None:  # the schema refuses it with its own message
        return s.replace(controller=dict(kind=kind))
    if entry.planar_end_effector_only:
        planar = all(a.model == "planar" for a in s.arms)
        if not planar or s.safety.geometry != "end-effector":
            return f"{NOT_APPLICABLE}: {kind} supports planar end-effector cells"
    if "control_period" in entry.required:
        s = dataclasses.replace(s, control_period=s.control_period or MPC_CONTROL_PERIOD)
    changes: dict[str, Any] = {"kind": kind}
    if not entry.deadlock_handling:
        changes.update(mu_eps=0.0, detour_step=0.0, deadlock="given")
    return s.replace(controller=changes)
