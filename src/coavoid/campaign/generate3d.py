"""Seeded randomized tasks for URDF cells (see ``docs/campaigns.md``, The 3-D generator).

A campaign whose ``[generator]`` names a family of :mod:`coavoid.campaign.families`
(``family = "two-pandas"``, ...) draws task ``i`` from the campaign seed and ``i`` alone,
on the stream of the planar swaps (``SeedSequence(seed, spawn_key=(0, i))``,
:func:`coavoid.campaign.generate.scenario_rng`), so any subset can be regenerated without
the others:

1. The bases, once per task: each base of the family shifted along x and along y by
   ``base_offset`` and turned about z by ``base_yaw`` (three draws per arm, in arm order,
   consumed even when the ranges are ``[0, 0]``).  The cell of the task (arms, capsules
   and pairs, :func:`coavoid.scenarios.build.scenario_cell`) is built from them.
2. A draw of every arm's start and goal configuration, repeated until it is accepted (at
   most ``max_tries`` times; every draw consumes the same stream, so redraws are
   deterministic): each joint uniformly in its family box cut to
   ``[lower + joint_margin, upper - joint_margin]`` of the URDF, the starts of all arms
   first, then their goals.
3. A draw is accepted when (:func:`check_task`, in this order):

   * every hand is at least ``min_hand_height`` above the bases' plane at the start and
     at the goal;
   * every pair the cell checks has ``phi > start_min_distance`` (default R) at the
     start (the pairs between arms: a campaign refuses ``safety.self_collision``, see
     :data:`coavoid.campaign.spec.NO_SELF_COLLISION`);
   * every pair has ``phi > goal_min_distance`` (default R, never less) at the goal;
   * the straight joint paths interpenetrate: with every arm at
     ``q(s) = q0 + s (q_goal - q0)``, the same ``s`` for all, some pair between two arms
     has ``phi <= r`` at one of ``path_samples`` equally spaced ``s`` in ``[0, 1]``.

   ``phi`` is the cell's own (:meth:`coavoid.model.cell.Cell.distances`), the distance a
   run of the scenario computes.  Since both ends are safe (``phi > r``), every task is a
   conflict that no arm can resolve by moving straight to its goal.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from typing import Any

import numpy as np

from coavoid.campaign.families import FAMILIES, FamilyArm
from coavoid.campaign.spec import MAX_ARMS, CampaignSpec, CellGeneratorSpec
from coavoid.errors import ScenarioError
from coavoid.model.cell import Cell
from coavoid.scenarios.build import scenario_cell
from coavoid.scenarios.schema import ArmSpec, SafetySpec, Scenario

__all__ = ["CELL_COLUMNS", "TaskCheck", "cell_columns", "check_task", "draw_cell_task",
           "joint_boxes"]

#: The parameter columns of the URDF tasks, ``(name, type)`` (per arm slot ``k`` below
#: :data:`~coavoid.campaign.spec.MAX_ARMS` too: ``arm{k}_model``, ``arm{k}_base_y`` [m],
#: ``arm{k}_base_yaw`` [rad]; ``arm{k}_base_x`` is shared with the planar swaps).
CELL_COLUMNS: list[tuple[str, str]] = [
    ("family", "str"), ("start_phi_min", "float"), ("goal_phi_min", "float"),
    ("path_phi_min", "float"), ("path_s_min", "float"), ("path_pair", "str"),
    ("joint_travel_max", "float"), ("hand_height_min", "float"),
]


def cell_columns() -> list[tuple[str, str]]:
    """Return the parameter columns the URDF tasks add to the planar swaps' ones.

    Returns:
        :data:`CELL_COLUMNS`, then per arm slot its model, base y [m] and base yaw [rad].
    """
    cols = list(CELL_COLUMNS)
    for k in range(MAX_ARMS):
        cols += [(f"arm{k}_model", "str"), (f"arm{k}_base_y", "float"),
                 (f"arm{k}_base_yaw", "float")]
    return cols


@dataclasses.dataclass(frozen=True)
class TaskCheck:
    """The verdict of :func:`check_task` on one start and goal.

    Attributes:
        accepted: Whether every rule holds.
        reason: The first rule that fails (``""`` when accepted): ``"hand height"``,
            ``"start"``, ``"goal"`` or ``"paths clear"``.
        hand_height_min: The lowest hand at the start and the goal [m].
        start_phi_min: The smallest ``phi`` at the start over every pair [m].
        goal_phi_min: The smallest ``phi`` at the goal over every pair [m].
        path_phi_min: The smallest ``phi`` of a pair between arms along the straight
            paths [m] (NaN when the check did not get that far).
        path_s_min: The path parameter where it was reached, in [0, 1].
        path_pair: The name of that pair.
    """

    accepted: bool
    reason: str
    hand_height_min: float
    start_phi_min: float = math.nan
    goal_phi_min: float = math.nan
    path_phi_min: float = math.nan
    path_s_min: float = math.nan
    path_pair: str = ""


def check_task(cell: Cell, q0: np.ndarray, q_goal: np.ndarray, *, start_distance: float,
               goal_distance: float, min_hand_height: float, samples: int) -> TaskCheck:
    """Apply the acceptance rules of the module docstring to one start and goal.

    The rules are checked in order and the first that fails is the verdict; the
    distances are the cell's own (:meth:`~coavoid.model.cell.Cell.distances`, a lower
    bound above R for the pairs its broad phase skips).

    Args:
        cell: The task's cell.
        q0: Stacked start configuration [rad], ``(N,)``.
        q_goal: Stacked goal configuration [rad], ``(N,)``.
        start_distance: Every pair's ``phi`` must exceed it at the start [m].
        goal_distance: Every pair's ``phi`` must exceed it at the goal [m].
        min_hand_height: The lowest a hand may be at the start and the goal [m], in the
            world frame (the bases stand on z = 0).
        samples: Points of the straight-path check, both ends included.

    Returns:
        The verdict and the measures taken.
    """
    hands = min(float(cell.end_effectors(q)[:, 2].min()) for q in (q0, q_goal))
    if not hands >= min_hand_height:
        return TaskCheck(False, "hand height", hands)
    phi0 = float(cell.distances(q0).min())
    if not phi0 > start_distance:
        return TaskCheck(False, "start", hands, phi0)
    phig = float(cell.distances(q_goal).min())
    if not phig > goal_distance:
        return TaskCheck(False, "goal", hands, phi0, phig)
    between = cell.pair_arms[:, 0] != cell.pair_arms[:, 1]
    best, best_s, best_k = math.inf, math.nan, -1
    hit = False
    for s in np.linspace(0.0, 1.0, samples):
        phi = cell.distances(q0 + s * (q_goal - q0))
        hit = hit or bool(np.any(between & (phi <= cell.r)))
        k = int(np.argmin(np.where(between, phi, np.inf)))
        if phi[k] < best:
            best, best_s, best_k = float(phi[k]), float(s), k
    name = cell.pair_names()[best_k] if best_k >= 0 else ""
    return TaskCheck(hit, "" if hit else "paths clear", hands, phi0, phig, best, best_s, name)


def joint_boxes(cell: Cell, arms: tuple[FamilyArm, ...], margin: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Return the stacked ranges that start and goal joints are drawn from.

    Each joint's family box cut to ``[lower + margin, upper - margin]`` of its URDF.

    Args:
        cell: The cell (its arms carry the URDF limits).
        arms: The family's arms, in the cell's order.
        margin: The distance kept from each limit [rad].

    Returns:
        ``(low, high)``, each ``(N,)`` [rad].

    Raises:
        ScenarioError: If the margin leaves a joint no range (field
            ``generator.joint_margin``).
    """
    lows, highs = [], []
    for fam, arm in zip(arms, cell.arms, strict=True):
        box = np.array(fam.box, dtype=float)
        lo = np.maximum(box[:, 0], arm.lower + margin)
        hi = np.minimum(box[:, 1], arm.upper - margin)
        bad = np.flatnonzero(~(lo <= hi))
        if bad.size:
            j = int(bad[0])
            raise ScenarioError(f"leaves joint {arm.joint_names[j]} of {fam.name} no range "
                                f"(box [{box[j, 0]:g}, {box[j, 1]:g}] rad, URDF limits "
                                f"[{arm.lower[j]:.4g}, {arm.upper[j]:.4g}] rad)",
                                field="generator.joint_margin")
        lows.append(lo)
        highs.append(hi)
    return np.concatenate(lows), np.concatenate(highs)


def _safety(spec: CampaignSpec, g: CellGeneratorSpec) -> SafetySpec:
    saf = spec.safety
    return SafetySpec(r=saf.r, R=saf.R, geometry=g.geometry, link_radius=saf.link_radius,
                      capsule_margin=saf.capsule_margin)


def _arm_specs(fam: tuple[FamilyArm, ...], bases: list[tuple[float, ...]],
               q0: list[tuple[float, ...]], qg: list[tuple[float, ...]]) -> tuple[ArmSpec, ...]:
    return tuple(ArmSpec(model=a.model, name=a.name, base=b, q0=s, q_goal=e, kp=a.kp,
                         kv_joints=a.kv_joints)
                 for a, b, s, e in zip(fam, bases, q0, qg, strict=True))


#: Cells already built in this process, by everything they depend on (a campaign without
#: base jitter builds one cell per worker).
_CELLS: dict[tuple[Any, ...], tuple[Cell, np.ndarray, np.ndarray]] = {}
_MAX_CELLS = 8


def _task_cell(spec: CampaignSpec, g: CellGeneratorSpec, bases: list[tuple[float, ...]]
               ) -> tuple[Cell, np.ndarray, np.ndarray]:
    """The cell of a task with these bases, and its joint boxes (cached)."""
    saf = _safety(spec, g)
    key = (g.family, tuple(bases), saf, spec.controller.ka, spec.controller.delta,
           g.joint_margin)
    hit = _CELLS.get(key)
    if hit is not None:
        return hit
    fam = FAMILIES[g.family]
    mid = [tuple(0.5 * (lo + hi) for lo, hi in a.box) for a in fam]
    template = Scenario(name="template", **spec.run_settings(), controller=spec.controller,
                        safety=saf, arms=_arm_specs(fam, bases, mid, mid),
                        source="<generated>")
    cell = scenario_cell(template)
    lo, hi = joint_boxes(cell, fam, g.joint_margin)
    if len(_CELLS) >= _MAX_CELLS:
        _CELLS.pop(next(iter(_CELLS)))
    _CELLS[key] = (cell, lo, hi)
    return cell, lo, hi


def draw_cell_task(spec: CampaignSpec, index: int, rng: np.random.Generator
                   ) -> tuple[Scenario, dict[str, Any]]:
    """Draw task ``index`` of a campaign on a URDF family (see the module docstring).

    Args:
        spec: The campaign; its generator is a :class:`CellGeneratorSpec`.
        index: The task's index (names the scenario).
        rng: The task's stream, :func:`coavoid.campaign.generate.scenario_rng`.

    Returns:
        The scenario (the campaign's ``[controller]`` with ``gains = "given"`` and
            ``limits = "none"``, the family's per-arm gains) and its parameters by
            column name.

    Raises:
        ScenarioError: With field ``generator`` when no draw is accepted in
            ``max_tries`` tries; with field ``generator.joint_margin`` when the margin
            leaves a joint no range.
    """
    g = spec.generator
    assert isinstance(g, CellGeneratorSpec)
    fam = FAMILIES[g.family]
    bases: list[tuple[float, ...]] = []
    for a in fam:
        dx, dy = (float(v) for v in rng.uniform(*g.base_offset, size=2))
        dyaw = math.radians(float(rng.uniform(*g.base_yaw)))
        x, y, z, roll, pitch, yaw = a.base
        bases.append((x + dx, y + dy, z, roll, pitch, yaw + dyaw))
    cell, lo, hi = _task_cell(spec, g, bases)
    saf = spec.safety
    start, goal = g.start_distance(saf), g.goal_distance(saf)
    rejected: Counter[str] = Counter()
    for tries in range(1, g.max_tries + 1):
        q0 = rng.uniform(lo, hi)
        qg = rng.uniform(lo, hi)
        verdict = check_task(cell, q0, qg, start_distance=start, goal_distance=goal,
                             min_hand_height=g.min_hand_height, samples=g.path_samples)
        if verdict.accepted:
            return _scenario(spec, g, index, cell, bases, q0, qg, verdict, tries)
        rejected[verdict.reason] += 1
    why = ", ".join(f"{n} {reason}" for reason, n in rejected.most_common())
    raise ScenarioError(f"task {index} ({g.family}): no acceptable draw in {g.max_tries} "
                        f"tries (rejected: {why}); raise max_tries or relax "
                        "min_hand_height, start_min_distance or goal_min_distance",
                        field="generator")


def _scenario(spec: CampaignSpec, g: CellGeneratorSpec, index: int, cell: Cell,
              bases: list[tuple[float, ...]], q0: np.ndarray, qg: np.ndarray,
              verdict: TaskCheck, tries: int) -> tuple[Scenario, dict[str, Any]]:
    fam = FAMILIES[g.family]
    starts = [tuple(float(v) for v in q0[sl]) for sl in cell.slices]
    goals = [tuple(float(v) for v in qg[sl]) for sl in cell.slices]
    scenario = Scenario(
        name=f"{spec.name}-{index:06d}",
        description=(f"campaign {spec.name} (seed {spec.seed}) task {index}: {g.family} "
                     f"cell; the straight joint paths meet (pair {verdict.path_pair}, "
                     f"phi = {verdict.path_phi_min:.3g} m at s = {verdict.path_s_min:.2f})"),
        # the family's hand-tuned gains under the paper's unbounded law
        **spec.run_settings(), controller=dataclasses.replace(spec.controller, gains="given",
                                                              limits="none"),
        safety=_safety(spec, g), arms=_arm_specs(fam, bases, starts, goals),
        source="<generated>")
    params: dict[str, Any] = dict(
        n_arms=len(fam), dof=cell.n_dof, goal_inside=False, geometry=g.geometry,
        generator_tries=tries, family=g.family, start_phi_min=verdict.start_phi_min,
        goal_phi_min=verdict.goal_phi_min, path_phi_min=verdict.path_phi_min,
        path_s_min=verdict.path_s_min, path_pair=verdict.path_pair,
        joint_travel_max=float(np.abs(qg - q0).max()),
        hand_height_min=verdict.hand_height_min)
    for k in range(MAX_ARMS):
        here = k < len(fam)
        params[f"arm{k}_model"] = fam[k].model if here else None
        params[f"arm{k}_base_x"] = bases[k][0] if here else None
        params[f"arm{k}_base_y"] = bases[k][1] if here else None
        params[f"arm{k}_base_yaw"] = bases[k][5] if here else None
    return scenario, params
