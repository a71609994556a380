r"""The default deadlock handling of a cell of two or more arms (``controller.deadlock``).

See ``docs/math.md``, Escalation and The default deadlock handling.  With
``deadlock = "auto"`` (the default) a closed-form kind with avoidance (not ``none``) on
a cell of two or more arms gets, for every deadlock key the scenario does not give:

* the stall detector (``deadlock_detector = "stall"``, already the default) and the
  workless perturbation, of amplitude per arm

  .. math::

      μ_ε,i = min(c_ε |u_o,i(1 rad)|,  c_r min_j (τ̄_j − Ḡ_j))

  (``|u_o(1 rad)|`` the arm's tracking torque at a 1 rad error, ``k_p min(k_p, μ_o)``
  under eq. 11; the second term where the arm has finite effort limits, ``Ḡ_j`` its
  gravity bound where known), with ``c_ε = 0.1`` and ``c_r = 0.1``;
* the escalating supervisor (``detour_mode = "escalate"``) with detours of
  ``detour_step = 0.5`` rad and at most ``detour_timeout = 2`` s (8 s under the bounded
  law, which moves the arms about ten times more slowly).

``deadlock = "given"`` (the paper's scenarios) keeps the keys as written, whose defaults
are off.  A key counts as given when it differs from its default (an arm's own ``mu_eps``
always does), as for the gains (:mod:`coavoid.control.cooperative.tuning`).
"""

from __future__ import annotations

import math

import numpy as np

from coavoid.control.cooperative import terms
from coavoid.control.gains import ArmGains

__all__ = ["C_EPS", "C_ROOM", "DETOUR_MODE", "DETOUR_STEP", "DETOUR_TIMEOUT",
           "DETOUR_TIMEOUT_BOUNDED", "perturbation_amplitude"]

C_EPS = 0.1
"""Share of the tracking torque at a 1 rad error that the perturbation takes."""
C_ROOM = 0.1
"""Largest share of the tightest joint's room above gravity that the perturbation takes."""
DETOUR_STEP = 0.5
"""Detour step [rad] of the default handling."""
DETOUR_TIMEOUT = 2.0
"""Longest detour [s] of the default handling, under the unbounded law."""
DETOUR_TIMEOUT_BOUNDED = 8.0
"""Longest detour [s] of the default handling, under the bounded law."""
DETOUR_MODE = "escalate"
"""Detour mode of the default handling."""


def perturbation_amplitude(gains: ArmGains, kp_reading: str, room: float) -> float:
    """Return the default perturbation amplitude ``μ_ε`` [N m] of one arm (module docstring).

    Args:
        gains: The arm's gains.
        kp_reading: ``"eq11"`` or ``"section5"`` (how ``k_p`` enters the tracking torque).
        room: The arm's tightest room above gravity ``min_j (τ̄_j − Ḡ_j)`` [N m] (``inf``
            without finite effort limits).

    Returns:
        The amplitude, >= 0.
    """
    reading = terms.READING_EQ11 if kp_reading == "eq11" else terms.READING_SECTION5
    unit = np.ones(1)
    track = float(np.abs(terms.tracking_torque(unit, gains.k_p, gains.mu_o, reading))[0])
    amp = C_EPS * track
    if math.isfinite(room):
        amp = min(amp, C_ROOM * max(room, 0.0))
    return amp
