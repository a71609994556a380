"""The statuses a run ends with, and the tolerance its certificate is checked to.

A module of its own so that both the log (:mod:`coavoid.sim.result`) and the metrics
(:mod:`coavoid.sim.metrics`) read them without importing each other.
"""

from __future__ import annotations

STATUSES = ("ok", "collision", "diverged", "timeout", "infeasible", "uncertified",
            "joint_limit", "stalled")
"""The run statuses: only ``ok`` is a success.

``uncertified``: the run finished without collision, but its certificate ``V`` rose
beyond the integration tolerance between goal switches
(:func:`coavoid.sim.metrics.certificate_check`); every other failure takes precedence.

``stalled``: the run finished, but it ends away from its goals because the arms are
stuck: its goal error ``e(T)`` is above the controller's ``goal_tol`` and it made no 5 %
progress towards the goals over the last second or more
(:mod:`coavoid.sim.liveness`).  It replaces ``ok`` only: every other status wins.

``joint_limit``: a joint was outside its (finite) position range ``[lower, upper]`` by
more than :data:`coavoid.sim.limits.JOINT_LIMIT_TOL` at a logged sample.  It replaces
``ok``, ``stalled`` and ``uncertified`` always, and the status that ended the run
(``collision``, ``diverged``, ``timeout``, ``infeasible``) when the limit came strictly
before that event: a collision at or before it wins (it is the more severe), otherwise
the earlier event wins (:func:`coavoid.sim.limits.joint_limit_status`).  The run is not
cut short at the limit: its metrics cover the whole run."""

FINISHED = ("ok", "uncertified", "stalled")
"""The statuses of a run that reached its duration without collision or failure (a
``stalled`` run reached its duration too, short of its goals)."""

SOUND = ("ok", "stalled")
"""The statuses of a run that finished with its certificate held: its distances and
energies count (a campaign's distributions, the paper reproduction's safety verdicts),
whether it reached its goals (``ok``) or stopped short of them (``stalled``)."""

DEFAULT_RTOL = 1e-7
"""Default relative integration tolerance of a run (the adaptive integrator's error
control; the certificate check's tolerance for every integrator)."""
