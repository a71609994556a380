"""Seeded randomized scenarios of a campaign (see ``docs/campaigns.md``, The generator).

Scenario ``i`` comes from the campaign seed and ``i`` alone (the stream
``SeedSequence(seed, spawn_key=(0, i))``), so that any subset can be regenerated without
the others.  A campaign on a URDF cell family draws its tasks with
:mod:`coavoid.campaign.generate3d`; the planar swaps are drawn here.

One planar scenario, drawn from :class:`~coavoid.campaign.spec.GeneratorSpec`:

1. The discrete choices, drawn once: the number of arms, the links of each arm, the swap
   kind, whether the goals lie inside the detection radius, the geometry (one choice in
   this version, "end-effector").
2. A draw of everything continuous, repeated until it is acceptable (at most
   ``max_tries`` times; every draw consumes the same stream, so redraws are
   deterministic):

   * link lengths, masses and inertias (centre of mass at mid-link); bases on the x axis
     with gaps in ``base_gap``, centred on x = 0, all facing up (yaw 0);
   * a meeting point C above the bases (``meet_height``, ``meet_offset``, fractions of the
     shortest arm's reach);
   * **head-on**: the hands start on one line through C (direction ``head_on_angle``),
     ordered like the bases, and the goals are the start points permuted: two arms swap,
     three arms shift cyclically by one place (in a drawn direction), so the hand paths run
     against each other along the line.  Consecutive points are ``travel`` + ``travel``
     apart, or ``goal_gap_inside`` apart when the goals lie inside R;
   * **crossing**: every hand path runs through C; the first arm's along
     ``head_on_angle``, each other arm's turned from the opposite direction by
     ``crossing_angle`` (alternating sides), so the hands exchange sides along paths that
     cross.  Starts lie ``travel`` before C, goals ``travel`` after it (or nearer, when the
     goals lie inside R);
   * **mirror**: a head-on swap of two identical arms that are mirror images of each
     other about x = 0 (the number of arms drawn is ignored): the hands meet head-on on
     the mirror plane, where a law without the deadlock perturbation can stall for good
     (the ``mirror-deadlock`` scenario is one such draw);
   * each hand point becomes a configuration by inverse kinematics, with one elbow branch
     per arm (drawn) for both start and goal; a 3-link arm's last link points outward
     within 45 degrees (drawn); the goal angles are taken within pi of the start angles.

   A draw is accepted when every arm's inertia matrix keeps its smallest eigenvalue above
   ``min_mass_eigenvalue`` in every configuration (the stiffest closed-loop mode
   ``kv / lambda_min(M)`` must stay integrable by fixed-step RK4 at ``dt``), every point is
   reachable (``reach_margin`` inside the
   workspace), the hands are at least ``min_gap`` apart at the start and at the goal, the
   closest pair of goals is closer than R (goals inside: within ``goal_gap_inside``) or
   every pair farther than R (goals outside); the hands are then farther apart than r, so
   the start and the goal are safe.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from coavoid.campaign.generate3d import cell_columns, draw_cell_task
from coavoid.campaign.spec import MAX_ARMS, MAX_LINKS, CampaignSpec, GeneratorSpec
from coavoid.errors import ScenarioError
from coavoid.scenarios.schema import ArmSpec, SafetySpec, Scenario

__all__ = ["Generated", "generate", "mass_eigenvalue_floor", "param_columns",
           "planar_mass_matrices", "scenario_rng"]


@dataclasses.dataclass(frozen=True)
class Generated:
    """Scenario ``index`` of a campaign and its parameters as flat columns.

    Attributes:
        index: The scenario's index in the campaign (``>= 0``).
        scenario: The generated scenario, named ``<campaign>-<index:06d>``.
        params: The drawn parameters, keyed by the names of :func:`param_columns`
            (``None`` for the arms and links a scenario does not have).
    """

    index: int
    scenario: Scenario
    params: dict[str, Any]


def scenario_rng(seed: int, index: int) -> np.random.Generator:
    """Return the random stream of scenario ``index`` of a campaign with ``seed``.

    Args:
        seed: The campaign seed.
        index: The scenario index, ``>= 0``.

    Returns:
        A generator on ``SeedSequence(seed, spawn_key=(0, index))``.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, index)))


def param_columns() -> list[tuple[str, str]]:
    """Return the names and types of the parameter columns of a campaign's run rows.

    The columns of the discrete and continuous draws, then per arm slot (up to
    ``MAX_ARMS``) its link count, base x [m] and elbow branch, and per link slot (up to
    ``MAX_LINKS``) its length [m], mass [kg] and inertia [kg m^2]; then the columns of the
    URDF tasks (:func:`coavoid.campaign.generate3d.cell_columns`).  A row has null in the
    columns its generator does not fill.

    Returns:
        ``(name, type)`` pairs, the type one of ``"int"``, ``"float"``, ``"bool"``,
            ``"str"``.
    """
    cols = [("n_arms", "int"), ("dof", "int"), ("swap_kind", "str"), ("goal_inside", "bool"),
            ("geometry", "str"), ("cyclic_shift", "int"), ("base_gap_min", "float"),
            ("base_gap_max", "float"), ("meet_x", "float"), ("meet_y", "float"),
            ("crossing_angle_min", "float"), ("start_gap_min", "float"),
            ("goal_gap_min", "float"), ("travel_max", "float"), ("lambda_min_M", "float"),
            ("generator_tries", "int")]
    for k in range(MAX_ARMS):
        cols += [(f"arm{k}_n_links", "int"), (f"arm{k}_base_x", "float"),
                 (f"arm{k}_elbow", "int")]
        for j in range(MAX_LINKS):
            cols += [(f"arm{k}_l{j}", "float"), (f"arm{k}_m{j}", "float"),
                     (f"arm{k}_I{j}", "float")]
    return cols + cell_columns()


def _wrap(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _ik2(p: np.ndarray, l1: float, l2: float, elbow: float, margin: float
         ) -> tuple[float, float] | None:
    """Return the joint angles of a 2-link arm at the origin whose tip is at ``p``.

    ``None`` when ``p`` is not within the workspace shrunk by ``margin`` (a share of
    ``l1 + l2``).
    """
    d = float(np.hypot(p[0], p[1]))
    span = l1 + l2
    if not abs(l1 - l2) + margin * span <= d <= span * (1.0 - margin):
        return None
    c2 = (d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    q2 = elbow * math.acos(max(-1.0, min(1.0, c2)))
    q1 = math.atan2(p[1], p[0]) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return q1, q2


def _ik(p: np.ndarray, base: np.ndarray, links: tuple[float, ...], elbow: float,
        psi: float, margin: float) -> list[float] | None:
    """Return a configuration of a planar arm (2 or 3 links) whose hand is at ``p``.

    For 3 links the last link's absolute angle is the direction from the base to ``p``
    plus ``psi``.
    """
    rel = p - base
    if len(links) == 2:
        q = _ik2(rel, links[0], links[1], elbow, margin)
        return None if q is None else list(q)
    angle = math.atan2(rel[1], rel[0]) + psi
    wrist = rel - links[2] * np.array([math.cos(angle), math.sin(angle)])
    q = _ik2(wrist, links[0], links[1], elbow, margin)
    if q is None:
        return None
    return [q[0], q[1], _wrap(angle - q[0] - q[1])]


def planar_mass_matrices(q: np.ndarray, lengths: np.ndarray, masses: np.ndarray,
                         com: np.ndarray, inertias: np.ndarray) -> np.ndarray:
    """Return the inertia matrices ``M(q)`` of a planar arm at many configurations.

    .. math::

        M(q) = Σ_k [ m_k Jv_kᵀ Jv_k + I_k Jw_kᵀ Jw_k ]

    with ``Jv_k`` the Jacobian of link k's centre of mass and ``Jw_k`` its angular one
    (ones up to joint k); the joint angles are relative, the base faces up.

    Args:
        q: Joint angles [rad], ``(S, n)``.
        lengths: Link lengths [m], ``(n,)``.
        masses: Link masses [kg], ``(n,)``.
        com: Distance of each link's centre of mass from its joint [m], ``(n,)``.
        inertias: Link inertias about the centre of mass [kg m^2], ``(n,)``.

    Returns:
        ``M(q)`` [kg m^2], ``(S, n, n)``.
    """
    S, n = q.shape
    theta = np.cumsum(q, axis=1)
    perp = np.stack([-np.sin(theta), np.cos(theta)], axis=1)  # (S, 2, n)
    M = np.zeros((S, n, n))
    for k in range(n):
        # d p_k / d q_i = sum_{j=i}^{k-1} l_j perp_j + c_k perp_k, for i <= k
        terms = perp[:, :, :k] * lengths[:k]
        tail = np.cumsum(terms[:, :, ::-1], axis=2)[:, :, ::-1] if k else terms
        Jv = np.zeros((S, 2, n))
        Jv[:, :, :k] = tail
        Jv[:, :, : k + 1] += (com[k] * perp[:, :, k])[:, :, None]
        Jw = np.zeros(n)
        Jw[: k + 1] = 1.0
        M += masses[k] * np.einsum("sdi,sdj->sij", Jv, Jv) + inertias[k] * np.outer(Jw, Jw)
    return M


def mass_eigenvalue_floor(lengths: tuple[float, ...], masses: tuple[float, ...],
                          com: tuple[float, ...], inertias: tuple[float, ...],
                          samples: int = 36) -> float:
    """Return the smallest eigenvalue of a planar arm's inertia matrix over its joint angles.

    The minimum is taken over a grid of its relative joint angles (``M`` does not depend
    on the first joint).  With damping ``kv`` the stiffest mode of the closed loop is
    ``kv / lambda_min(M)``, and fixed-step RK4 at ``dt`` is stable only while

    .. math::

        dt · kv / λ_min(M) < 2.78

    Args:
        lengths: Link lengths [m].
        masses: Link masses [kg].
        com: Distance of each link's centre of mass from its joint [m].
        inertias: Link inertias about the centre of mass [kg m^2].
        samples: Grid points per relative joint over [-pi, pi).

    Returns:
        ``lambda_min`` [kg m^2].
    """
    n = len(lengths)
    grid = np.linspace(-math.pi, math.pi, samples, endpoint=False)
    rel = np.array(list(itertools.product(grid, repeat=n - 1))).reshape(-1, n - 1)
    q = np.column_stack([np.zeros(rel.shape[0]), rel])
    M = planar_mass_matrices(q, np.asarray(lengths), np.asarray(masses), np.asarray(com),
                             np.asarray(inertias))
    return float(np.linalg.eigvalsh(M)[:, 0].min())


def _min_gap(points: np.ndarray) -> float:
    return min(float(np.linalg.norm(a - b)) for a, b in itertools.combinations(points, 2))


def _pick(rng: np.random.Generator, values: tuple[Any, ...], weights: tuple[float, ...]
          ) -> Any:
    w = np.asarray(weights, dtype=float)
    return values[int(rng.choice(len(values), p=w / w.sum()))]


def _u(rng: np.random.Generator, lohi: tuple[float, float],
       size: int | tuple[int, ...] | None = None) -> Any:
    lo, hi = lohi
    return rng.uniform(lo, hi, size=size)


def generate(spec: CampaignSpec, index: int) -> Generated:
    """Return scenario ``index`` of campaign ``spec`` (see the module docstring).

    A planar swap, or with a URDF family a task of its cell
    (:func:`coavoid.campaign.generate3d.draw_cell_task`).

    Args:
        spec: The campaign; its ``generator``, ``safety``, ``seed``, run settings and
            controller are used.
        index: The scenario index, an integer ``>= 0``.

    Returns:
        The scenario and its parameters.

    Raises:
        ValueError: If ``index`` is not an integer ``>= 0``.
        ScenarioError: With field ``generator``, when no acceptable draw is found in
            ``max_tries`` tries.
    """
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or index < 0:
        raise ValueError(f"index must be an integer >= 0, got {index!r}")
    index = int(index)
    g, saf = spec.generator, spec.safety
    rng = scenario_rng(spec.seed, index)
    if not isinstance(g, GeneratorSpec):
        scenario, params = draw_cell_task(spec, index, rng)
        return Generated(index=index, scenario=scenario, params=params)
    n = int(_pick(rng, g.n_arms, g.n_arms_weights))
    n_links = [int(_pick(rng, g.links, g.links_weights)) for _ in range(n)]
    kind = str(_pick(rng, g.swap_kinds, g.swap_weights))
    if kind == "mirror":  # two identical arms, mirror images of each other
        n, n_links = 2, n_links[:1] * 2
    inside = bool(rng.random() < g.goal_inside_fraction)
    geometry = str(_pick(rng, g.geometry, g.geometry_weights))
    safety = SafetySpec(r=saf.r, R=saf.R, geometry=geometry, link_radius=saf.link_radius,
                        capsule_margin=saf.capsule_margin)
    for tries in range(1, g.max_tries + 1):
        drawn = _draw(rng, spec, n, n_links, kind, inside)
        if drawn is None:
            continue
        arms, params = drawn
        scenario = Scenario(
            name=f"{spec.name}-{index:06d}",
            description=(f"campaign {spec.name} (seed {spec.seed}) scenario {index}: {n} arms "
                         f"({'/'.join(map(str, n_links))} links), {kind} swap, goals "
                         f"{'inside' if inside else 'outside'} R"),
            **spec.run_settings(), controller=spec.controller, safety=safety,
            arms=tuple(arms), source="<generated>")
        params.update(n_arms=n, dof=sum(n_links), swap_kind=kind, goal_inside=inside,
                      geometry=geometry, generator_tries=tries)
        return Generated(index=index, scenario=scenario, params=params)
    raise ScenarioError(f"scenario {index}: no acceptable draw in {g.max_tries} tries; "
                        "widen the ranges (travel, link_length, goal_gap_inside) or raise "
                        "max_tries", field="generator")


def _draw(rng: np.random.Generator, spec: CampaignSpec, n: int, n_links: list[int],
          kind: str, inside: bool) -> tuple[list[ArmSpec], dict[str, Any]] | None:
    """One draw of the continuous parameters, or ``None`` when it is not acceptable."""
    g, R = spec.generator, spec.safety.R
    assert isinstance(g, GeneratorSpec)
    links = [tuple(float(x) for x in _u(rng, g.link_length, m)) for m in n_links]
    masses = [tuple(float(x) for x in _u(rng, g.mass, m)) for m in n_links]
    inertias = [tuple(float(x) for x in _u(rng, g.inertia, m)) for m in n_links]
    mirror = kind == "mirror"
    if mirror:
        links, masses, inertias = links[:1] * 2, masses[:1] * 2, inertias[:1] * 2
    coms = [tuple(0.5 * x for x in ls) for ls in links]
    lam = min(mass_eigenvalue_floor(*arm) for arm in zip(links, masses, coms, inertias,
                                                         strict=True))
    if lam < g.min_mass_eigenvalue:
        return None
    gaps = [float(x) for x in _u(rng, g.base_gap, n - 1)]
    xs = np.concatenate([[0.0], np.cumsum(gaps)])
    xs -= 0.5 * xs[-1]
    bases = [np.array([float(x), 0.0]) for x in xs]
    rho = min(sum(ls) for ls in links)
    meet = np.array([float(_u(rng, g.meet_offset)) * rho, float(_u(rng, g.meet_height)) * rho])
    theta0 = math.radians(float(_u(rng, g.head_on_angle)))
    if mirror:  # the hands meet head-on on the mirror plane x = 0
        meet[0], theta0 = 0.0, 0.0
    shift = 0
    crossing = 0.0
    if kind in ("head-on", "mirror"):
        u = np.array([math.cos(theta0), math.sin(theta0)])
        if inside:
            spacing = _u(rng, g.goal_gap_inside, n - 1)
        else:
            spacing = _u(rng, g.travel, n - 1) + _u(rng, g.travel, n - 1)
        t = np.concatenate([[0.0], np.cumsum(spacing)])
        t -= 0.5 * t[-1]
        starts = np.array([meet + tk * u for tk in t])
        if n == 2:
            order = [1, 0]
        else:
            shift = 1 if rng.random() < 0.5 else n - 1
            order = [(k + shift) % n for k in range(n)]
        goals = starts[order]
        travel_max = float(max(np.linalg.norm(goals - starts, axis=1)))
    else:
        dirs = [theta0]
        angles = _u(rng, g.crossing_angle, n - 1)
        for j in range(1, n):
            side = 1.0 if j % 2 else -1.0
            dirs.append(theta0 + math.pi + side * math.radians(float(angles[j - 1])))
        crossing = float(min(angles))
        before = _u(rng, g.travel, n)
        after = (_u(rng, (0.5 * g.goal_gap_inside[0], g.goal_gap_inside[1]), n) if inside
                 else _u(rng, g.travel, n))
        us = np.array([[math.cos(a), math.sin(a)] for a in dirs])
        starts = meet - before[:, None] * us
        goals = meet + after[:, None] * us
        travel_max = float(max(before.max(), after.max()))
    start_gap, goal_gap = _min_gap(starts), _min_gap(goals)
    if start_gap < g.min_gap or goal_gap < g.min_gap:
        return None
    if inside and not g.goal_gap_inside[0] <= goal_gap <= g.goal_gap_inside[1]:
        return None
    if not inside and not goal_gap > R:
        return None
    elbows = [1.0 if rng.random() < 0.5 else -1.0 for _ in range(n)]
    psis = _u(rng, (-math.pi / 4, math.pi / 4), (n, 2))
    if mirror:
        elbows[1] = -elbows[0]
        psis[1] = -psis[0]
    arms: list[ArmSpec] = []
    for k in range(n):
        q0 = _ik(starts[k], bases[k], links[k], elbows[k], float(psis[k, 0]), g.reach_margin)
        qg = _ik(goals[k], bases[k], links[k], elbows[k], float(psis[k, 1]), g.reach_margin)
        if q0 is None or qg is None:
            return None
        qg = [a + _wrap(b - a) for a, b in zip(q0, qg, strict=True)]
        if mirror and k == 1:  # the mirror image of arm 0 about x = 0, exactly
            q0 = [math.pi - arms[0].q0[0], *(-x for x in arms[0].q0[1:])]
            qg = [math.pi - arms[0].q_goal[0], *(-x for x in arms[0].q_goal[1:])]
        arms.append(ArmSpec(model="planar", name=f"arm{k}", links=links[k], masses=masses[k],
                            com=coms[k], inertias=inertias[k], base=(float(bases[k][0]), 0.0),
                            q0=tuple(q0), q_goal=tuple(qg)))
    params: dict[str, Any] = dict(
        cyclic_shift=shift, base_gap_min=min(gaps), base_gap_max=max(gaps),
        meet_x=float(meet[0]), meet_y=float(meet[1]), crossing_angle_min=crossing,
        start_gap_min=start_gap, goal_gap_min=goal_gap, travel_max=travel_max,
        lambda_min_M=lam)
    for k in range(MAX_ARMS):
        present = k < n
        params[f"arm{k}_n_links"] = n_links[k] if present else None
        params[f"arm{k}_base_x"] = float(bases[k][0]) if present else None
        params[f"arm{k}_elbow"] = int(elbows[k]) if present else None
        for j in range(MAX_LINKS):
            here = present and j < n_links[k]
            params[f"arm{k}_l{j}"] = links[k][j] if here else None
            params[f"arm{k}_m{j}"] = masses[k][j] if here else None
            params[f"arm{k}_I{j}"] = inertias[k][j] if here else None
    return arms, params
