"""Turn a validated :class:`~coavoid.scenarios.schema.Scenario` into a cell, a
controller and an initial state, with the geometric checks that need kinematics:
a start or goal configuration inside a collision set is refused.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..arms.planar import PlanarArm
from ..cell import Cell, Pair
from ..control.cooperative import ArmGains, Controller
from ..errors import UnsafeStateError
from ..sim.simulate import SimulationResult, simulate
from .schema import Scenario


@dataclass(frozen=True, kw_only=True)
class Setup:
    """Everything a run needs: the cell, the controller and the initial state."""

    scenario: Scenario
    cell: Cell
    controller: Controller
    q0: np.ndarray
    qd0: np.ndarray
    q_goal: np.ndarray

    def simulate(self, **overrides: object) -> SimulationResult:
        """Run the scenario; keyword ``overrides`` replace arguments of
        :func:`~coavoid.sim.simulate.simulate` (e.g. ``dt``, ``integrator``)."""
        s = self.scenario
        kwargs: dict[str, object] = dict(duration=s.duration, dt=s.dt, integrator=s.integrator,
                                         rtol=s.rtol, atol=s.atol,
                                         wall_time_limit=s.wall_time_limit)
        kwargs.update(overrides)
        return simulate(self.cell, self.controller, self.q0, self.qd0, **kwargs)  # type: ignore[arg-type]


def _pick(override: float | None, default: float) -> float:
    return default if override is None else float(override)


def build(scenario: Scenario) -> Setup:
    """Build the :class:`Setup` of ``scenario`` (raises ``UnsafeStateError``)."""
    ctl = scenario.controller
    arms = [
        PlanarArm(lengths=a.links, masses=a.masses, com=a.com, inertias=a.inertias,
                  base=a.base, gravity=scenario.gravity, name=a.name)
        for a in scenario.arms
    ]
    saf = scenario.safety
    overrides = {tuple(sorted(p.arms)): p for p in saf.pairs}
    pairs = []
    for i, j in itertools.combinations(range(len(arms)), 2):
        o = overrides.get((i, j))
        pairs.append(Pair(
            arm_i=i, arm_j=j,
            r=_pick(o.r if o else None, saf.r), R=_pick(o.R if o else None, saf.R),
            k_a=_pick(o.ka if o else None, ctl.ka), delta=_pick(o.delta if o else None, ctl.delta),
            name=f"{arms[i].name}-{arms[j].name}",
        ))
    cell = Cell(arms, pairs)
    gains = tuple(
        ArmGains(
            k_p=_pick(a.kp, ctl.kp), mu_o=_pick(a.mu_o, ctl.mu_o), k_v=_pick(a.kv, ctl.kv),
            rho=_pick(a.rho, ctl.rho), rho_eps=ctl.rho_eps, mu_eps=_pick(a.mu_eps, ctl.mu_eps),
            k_eps=ctl.k_eps, stall_speed=ctl.stall_speed, stall_error=ctl.stall_error,
            stall_dwell=ctl.stall_dwell, stall_filter=ctl.stall_filter,
        )
        for a in scenario.arms
    )
    q0 = np.concatenate([np.asarray(a.q0, dtype=float) for a in scenario.arms])
    qd0 = np.concatenate([np.asarray(a.qd0, dtype=float) for a in scenario.arms])
    q_goal = np.concatenate([np.asarray(a.q_goal, dtype=float) for a in scenario.arms])
    names = cell.pair_names()
    for label, q, key in (("start", q0, "q0"), ("goal", q_goal, "q_goal")):
        phi = cell.distances(q)
        for k, pair in enumerate(cell.pairs):
            if phi[k] <= pair.r:
                raise UnsafeStateError(
                    f"the {label} configuration lies inside the collision set of pair "
                    f"{names[k]}: phi = {phi[k]:.4g} m <= r = {pair.r:g} m",
                    field=f"arms[{pair.arm_i}].{key}", pair=names[k], distance=float(phi[k]),
                )
    # None: the Controller's default, the unit-weight FIRAS gain 2 k_a (R - r)^2 (with a
    # factor delta it would coincide exactly with the distance-only barrier, docs/math.md)
    eta = None if ctl.eta is None else np.full(cell.n_pairs, float(ctl.eta))
    controller = Controller(cell=cell, kind=ctl.kind, q_goal=q_goal, gains=gains,
                            kp_reading=ctl.kp_reading, detector=ctl.deadlock_detector, eta=eta)
    return Setup(scenario=scenario, cell=cell, controller=controller, q0=q0, qd0=qd0,
                 q_goal=q_goal)
