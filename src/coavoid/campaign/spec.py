"""The campaign file format: TOML parsed into frozen dataclasses, validated like scenarios.

A campaign is a seeded family of randomized scenarios, each run under every listed
controller (and, with a ``[sweep]``, under every gain point).  Layout::

    [campaign]    name, description, seed, n_scenarios, controllers, duration, dt,
                  integrator, wall_time_limit
    [generator]   ranges and choices of the random scenarios: planar swaps (GeneratorSpec)
                  or, with ``family = "two-pandas"`` etc., tasks for a URDF cell
                  (CellGeneratorSpec)
    [safety]      r, R (m), link_radius, capsule_margin, as in a scenario's [safety]
    [controller]  base gains, as in a scenario's [controller] (no ``kind``: the kinds
                  are [campaign].controllers)
    [sweep]       optional: a grid or a random search over ka, delta, kv, mu_eps

Every refusal is a :class:`~coavoid.errors.ScenarioError` whose ``field`` is the dotted
path of the offending key (``generator.link_length``, ``sweep.ka``) and whose text is one
line; the command line turns it into exit status 2.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coavoid.campaign.families import URDF_FAMILIES
from coavoid.control.options import CONTROLLER_KINDS, GOAL_TOL, INTEGRATORS
from coavoid.errors import ScenarioError
from coavoid.scenarios.catalog import builtin_files
from coavoid.scenarios.schema import ControllerSpec, SafetySpec
from coavoid.scenarios.tomlfile import read_toml, toml_data
from coavoid.scenarios.validate import (
    check_keys,
    choice,
    describe,
    is_list,
    keys_of,
    nonnegative,
    positive,
    real,
    string,
    table,
    within,
)

CAMPAIGN_DEADLOCK = "given"
"""A campaign's ``[controller] deadlock`` unless it says otherwise: it measures the keys
it writes (the key came after campaigns were written, which meant "given")."""

__all__ = [
    "CAMPAIGN_CONTROLLERS",
    "MAX_ARMS",
    "MAX_LINKS",
    "SWAP_KINDS",
    "SWEEP_PARAMS",
    "CampaignSpec",
    "CellGeneratorSpec",
    "GeneratorSpec",
    "SweepSpec",
    "builtin_campaigns",
    "load_campaign",
    "loads_campaign",
    "parse_campaign",
]

#: The controller names a campaign may list: every scenario kind, plus
#: ``cooperative-noperturb``, the cooperative law with the deadlock perturbation and the
#: detours off (``mu_eps = 0``, ``detour_step = 0``), so that deadlock rates can be
#: compared with and without the perturbation on the same scenarios, and
#: ``cooperative-nodetour``, the cooperative law with its perturbation but without the
#: detour supervisor (``detour_step = 0``), which measures what the detours add.
CAMPAIGN_CONTROLLERS: tuple[str, ...] = (*CONTROLLER_KINDS, "cooperative-noperturb",
                                         "cooperative-nodetour")
#: The generator families: ``"planar"`` (randomized planar swaps, the default) and the
#: URDF cells of :mod:`coavoid.campaign.families`.
FAMILY_NAMES: tuple[str, ...] = ("planar", *URDF_FAMILIES)
#: Collision geometries of the URDF families (the capsules fitted to each URDF, or their
#: convex hulls with the capsules as the broad phase).
CELL_GEOMETRIES: tuple[str, ...] = ("capsules", "meshes")
#: Swap kinds of the generator (see :mod:`coavoid.campaign.generate`).
SWAP_KINDS: tuple[str, ...] = ("head-on", "crossing", "mirror")
#: Weights of the swap kinds when ``swap_weights`` is not given.
DEFAULT_SWAP_WEIGHTS: dict[str, float] = {"head-on": 0.45, "crossing": 0.45, "mirror": 0.1}
#: Collision geometries the generator can give its planar arms.  Not "capsules": two planar
#: chains whose hands exchange sides cross each other in their common plane, so a swap has
#: no capsule-safe start and goal (the first attempt found none in 1000 draws).
GENERATOR_GEOMETRIES: tuple[str, ...] = ("end-effector",)
#: Gains a sweep may vary, with whether 0 is allowed.
SWEEP_PARAMS: dict[str, bool] = {"ka": False, "delta": False, "kv": False, "mu_eps": True}
SWEEP_MODES: tuple[str, ...] = ("grid", "random")
#: Upper limits of the generator (the Parquet rows have one column per arm and link).
MAX_ARMS = 3
MAX_LINKS = 3


# --------------------------------------------------------------------------- helpers


def _int(value: object, key: str, *, low: int | None = None, high: int | None = None,
         element: int | None = None) -> int:
    where = "" if element is None else f"element {element} "
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ScenarioError(f"{where}must be an integer, got {describe(value)}", field=key)
    v = int(value)
    if low is not None and v < low:
        raise ScenarioError(f"{where}must be >= {low}, got {v}", field=key)
    if high is not None and v > high:
        raise ScenarioError(f"{where}must be <= {high}, got {v}", field=key)
    return v


def _range(value: object, key: str, *, positive: bool = False, low: float | None = None,
           high: float | None = None, unit: str = "") -> tuple[float, float]:
    """A ``[low, high]`` pair of finite numbers with ``low <= high`` (equal: fixed)."""
    if not is_list(value) or len(value) != 2:  # type: ignore[arg-type]
        raise ScenarioError(f"must be a range [low, high]{unit}, got {describe(value)}",
                            field=key)
    assert isinstance(value, Sequence)
    lo, hi = (real(v, key, element=i) for i, v in enumerate(value))
    if lo > hi:
        raise ScenarioError(f"low ({lo!r}) must not exceed high ({hi!r})", field=key)
    if positive and not lo > 0.0:
        raise ScenarioError(f"must be > 0, got low = {lo!r}", field=key)
    if low is not None and lo < low:
        raise ScenarioError(f"must lie within [{low:g}, {high:g}], got low = {lo!r}", field=key)
    if high is not None and hi > high:
        raise ScenarioError(f"must lie within [{low:g}, {high:g}], got high = {hi!r}",
                            field=key)
    return lo, hi


def _weights(value: object, key: str, n: int, what: str) -> tuple[float, ...]:
    if not is_list(value):
        raise ScenarioError(f"must be a list of {n} weights (one per {what}), got "
                            f"{describe(value)}", field=key)
    assert isinstance(value, Sequence)
    if len(value) != n:
        raise ScenarioError(f"must have {n} weights (one per {what}), got {len(value)}",
                            field=key)
    ws = tuple(nonnegative(v, key) for v in value)
    if not sum(ws) > 0.0:
        raise ScenarioError("at least one weight must be > 0", field=key)
    return ws


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if getattr(value, f.name) is not None}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


# --------------------------------------------------------------------------- specs


@dataclasses.dataclass(frozen=True, kw_only=True)
class GeneratorSpec:
    """Ranges and choices of the randomized scenarios (:mod:`coavoid.campaign.generate`).

    The ``[generator]`` table of a campaign file (see ``docs/campaigns.md``, The spec
    file).  Choices are lists drawn with the optional ``*_weights`` (default: equal);
    ranges are ``[low, high]``, drawn uniformly; the rest are scalars.

    Attributes:
        n_arms: Choice of the number of arms per scenario, 2 to 3.
        n_arms_weights: Weights of ``n_arms``.
        links: Choice of the number of links per arm, 2 to 3.
        links_weights: Weights of ``links``.
        link_length: Range of each link's length [m].
        mass: Range of each link's mass [kg].
        inertia: Range of each link's inertia about its centre of mass [kg m^2].
        base_gap: Range of the gap between neighbouring bases on the x axis [m].
        swap_kinds: Choice among ``"head-on"``, ``"crossing"``, ``"mirror"`` (two
            mirror-image arms, whatever ``n_arms`` says).
        swap_weights: Weights of ``swap_kinds`` (default 0.45, 0.45, 0.1).
        goal_inside_fraction: The probability that the goals lie inside each other's
            detection radius (Remark 1; otherwise every pair of goals is farther apart
            than R), in [0, 1].
        goal_gap_inside: Range of the spacing of the hands when the goals lie inside R
            [m]; must lie within ``[min_gap, R)``.
        travel: Range of the distance of a hand's start and goal from the meeting point
            [m].
        crossing_angle: Range of the angle by which a crossing hand's path is turned
            away from head-on [degrees], within [1, 179]: 90 crosses at a right angle.
        head_on_angle: Range of the angle of the first arm's path from the x axis
            [degrees], within [-90, 90].
        meet_height: Range of the meeting point's height above the bases, as a fraction
            of the shortest arm's reach, within [0, 1].
        meet_offset: Range of the meeting point's x offset from the bases' centre, as a
            fraction of the shortest arm's reach, within [-1, 1].
        geometry: Choice of the collision geometry: ``"end-effector"`` only (planar
            chains whose hands exchange sides must cross, so capsules are refused).
        geometry_weights: Weights of ``geometry``.
        min_gap: The smallest distance between two hands at the start and at the goal
            [m], > r.
        min_mass_eigenvalue: The smallest eigenvalue an arm's inertia matrix may reach in
            any configuration [kg m^2], >= 0.  RK4 at ``dt`` is stable while
            ``dt kv / lambda_min(M) < 2.78``: 0.36 kg m^2 for the paper's kv = 1000 and
            dt = 1 ms.
        reach_margin: The share of an arm's reach kept free at the boundary of its
            workspace, in [0, 0.5).
        max_tries: The number of draws before a scenario is given up, >= 1.
    """

    n_arms: tuple[int, ...] = (2, 3)
    n_arms_weights: tuple[float, ...] = ()
    links: tuple[int, ...] = (2, 3)
    links_weights: tuple[float, ...] = ()
    link_length: tuple[float, float] = (0.7, 1.2)
    mass: tuple[float, float] = (0.5, 1.5)
    inertia: tuple[float, float] = (1.0, 2.0)
    base_gap: tuple[float, float] = (0.2, 0.6)
    swap_kinds: tuple[str, ...] = SWAP_KINDS
    swap_weights: tuple[float, ...] = ()
    goal_inside_fraction: float = 0.25
    goal_gap_inside: tuple[float, float] = (0.25, 0.55)
    travel: tuple[float, float] = (0.35, 0.8)
    crossing_angle: tuple[float, float] = (30.0, 90.0)
    head_on_angle: tuple[float, float] = (-30.0, 30.0)
    meet_height: tuple[float, float] = (0.45, 0.75)
    meet_offset: tuple[float, float] = (-0.15, 0.15)
    geometry: tuple[str, ...] = ("end-effector",)
    geometry_weights: tuple[float, ...] = ()
    min_gap: float = 0.2
    min_mass_eigenvalue: float = 0.4
    reach_margin: float = 0.05
    max_tries: int = 1000

    def __post_init__(self) -> None:
        """Validate and normalize the fields (lists become tuples, default weights).

        Raises:
            ScenarioError: With the offending key as ``field``.
        """
        set_ = object.__setattr__
        for key, high in (("n_arms", MAX_ARMS), ("links", MAX_LINKS)):
            value = getattr(self, key)
            if not is_list(value) or not value:
                raise ScenarioError(f"must be a non-empty list of integers (choices), got "
                                    f"{describe(value)}", field=key)
            vs = tuple(_int(v, key, low=2, high=high, element=i) for i, v in enumerate(value))
            if len(set(vs)) != len(vs):
                raise ScenarioError("must not repeat a value (use the weights)", field=key)
            set_(self, key, vs)
        for key in ("swap_kinds", "geometry"):
            value = getattr(self, key)
            valid = SWAP_KINDS if key == "swap_kinds" else GENERATOR_GEOMETRIES
            if not is_list(value) or not value:
                raise ScenarioError(f"must be a non-empty list, choices among {valid}", field=key)
            if key == "geometry" and "capsules" in value:
                raise ScenarioError("'capsules' is not available for swaps: planar arms whose "
                                    "hands exchange sides cross each other's links in their "
                                    "plane; valid: 'end-effector'", field=key)
            names = tuple(choice(v, key, valid, what=key.rstrip("s").replace("_", " "))
                          for v in value)
            if len(set(names)) != len(names):
                raise ScenarioError("must not repeat a value (use the weights)", field=key)
            set_(self, key, names)
        for key, of, what in (("n_arms_weights", "n_arms", "arm count"),
                              ("links_weights", "links", "link count"),
                              ("swap_weights", "swap_kinds", "swap kind"),
                              ("geometry_weights", "geometry", "geometry")):
            n = len(getattr(self, of))
            value = getattr(self, key)
            if isinstance(value, tuple) and not value:
                set_(self, key, tuple(DEFAULT_SWAP_WEIGHTS[k] for k in self.swap_kinds)
                     if key == "swap_weights" else (1.0,) * n)
            else:
                set_(self, key, _weights(value, key, n, what))
        for key in ("link_length", "mass", "inertia", "travel", "goal_gap_inside"):
            set_(self, key, _range(getattr(self, key), key, positive=True))
        set_(self, "base_gap", _range(self.base_gap, "base_gap", low=0.0, high=math.inf,
                                      unit=" (m)"))
        set_(self, "crossing_angle", _range(self.crossing_angle, "crossing_angle", low=1.0,
                                            high=179.0, unit=" (degrees)"))
        set_(self, "head_on_angle", _range(self.head_on_angle, "head_on_angle", low=-90.0,
                                           high=90.0, unit=" (degrees)"))
        set_(self, "meet_height", _range(self.meet_height, "meet_height", low=0.0, high=1.0))
        set_(self, "meet_offset", _range(self.meet_offset, "meet_offset", low=-1.0, high=1.0))
        f = real(self.goal_inside_fraction, "goal_inside_fraction")
        if not 0.0 <= f <= 1.0:
            raise ScenarioError(f"must lie within [0, 1], got {f!r}", field="goal_inside_fraction")
        set_(self, "goal_inside_fraction", f)
        set_(self, "min_gap", positive(self.min_gap, "min_gap"))
        set_(self, "min_mass_eigenvalue", nonnegative(self.min_mass_eigenvalue,
                                                       "min_mass_eigenvalue"))
        m = real(self.reach_margin, "reach_margin")
        if not 0.0 <= m < 0.5:
            raise ScenarioError(f"must lie within [0, 0.5), got {m!r}", field="reach_margin")
        set_(self, "reach_margin", m)
        set_(self, "max_tries", _int(self.max_tries, "max_tries", low=1))


@dataclasses.dataclass(frozen=True, kw_only=True)
class CellGeneratorSpec:
    """Randomized tasks for a URDF cell (:mod:`coavoid.campaign.generate3d`).

    The ``[generator]`` table of a campaign file whose ``family`` names a URDF cell
    (:data:`~coavoid.campaign.families.FAMILIES`; see ``docs/campaigns.md``, The 3-D
    generator).  Each task draws a start and a goal configuration of every arm until the
    acceptance rules hold: within the joint limits, safe at the start and at the goal,
    and straight joint paths that would interpenetrate.

    Attributes:
        family: The cell, one of :data:`~coavoid.campaign.families.URDF_FAMILIES`.
        base_offset: Range of the shift of each base along x and along y [m], drawn
            independently per base and axis (``[0, 0]``: the family's bases).
        base_yaw: Range of the turn of each base about z [degrees], within [-45, 45].
        joint_margin: The distance kept from every URDF joint limit [rad], >= 0.
        start_min_distance: Every pair's ``phi`` at the start must exceed this [m], > r;
            ``None`` (the default): the detection radius R, so that every controller
            starts unengaged and the bounded law starts with ``V = 0``.
        goal_min_distance: Every pair's ``phi`` at the goal must exceed this [m], >= R
            (Theorem 1 assumes the goals outside R); ``None`` (the default): R.
        min_hand_height: Every hand's height above the bases' plane at the start and at
            the goal [m] (there is no table in the cell; this keeps the tasks above it).
        path_samples: Points of the straight-line check, including both ends, >= 2.
        geometry: ``"capsules"`` or ``"meshes"``, the cell's collision geometry.
        max_tries: The number of draws before a task is given up, >= 1.
    """

    family: str
    base_offset: tuple[float, float] = (0.0, 0.0)
    base_yaw: tuple[float, float] = (0.0, 0.0)
    joint_margin: float = 0.05
    start_min_distance: float | None = None
    goal_min_distance: float | None = None
    min_hand_height: float = 0.05
    path_samples: int = 100
    geometry: str = "capsules"
    max_tries: int = 1000

    def __post_init__(self) -> None:
        """Validate and normalize the fields.

        Raises:
            ScenarioError: With the offending key as ``field``.
        """
        set_ = object.__setattr__
        set_(self, "family", choice(self.family, "family", URDF_FAMILIES, what="family"))
        set_(self, "base_offset", _range(self.base_offset, "base_offset", low=-0.5, high=0.5,
                                         unit=" (m)"))
        set_(self, "base_yaw", _range(self.base_yaw, "base_yaw", low=-45.0, high=45.0,
                                      unit=" (degrees)"))
        set_(self, "joint_margin", nonnegative(self.joint_margin, "joint_margin"))
        for key in ("start_min_distance", "goal_min_distance"):
            value = getattr(self, key)
            if value is not None:
                set_(self, key, positive(value, key))
        set_(self, "min_hand_height", real(self.min_hand_height, "min_hand_height"))
        set_(self, "path_samples", _int(self.path_samples, "path_samples", low=2))
        set_(self, "geometry", choice(self.geometry, "geometry", CELL_GEOMETRIES,
                                      what="geometry"))
        set_(self, "max_tries", _int(self.max_tries, "max_tries", low=1))

    def start_distance(self, safety: SafetySpec) -> float:
        """Return the distance every pair must exceed at the start [m] (default R)."""
        return safety.R if self.start_min_distance is None else self.start_min_distance

    def goal_distance(self, safety: SafetySpec) -> float:
        """Return the distance every pair must exceed at the goal [m] (default R)."""
        return safety.R if self.goal_min_distance is None else self.goal_min_distance


@dataclasses.dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A gain sweep, the ``[sweep]`` table of a campaign file.

    ``mode = "grid"`` runs the Cartesian product of the listed values;
    ``mode = "random"`` draws ``n_points`` points uniformly in the ranges ``[low, high]``
    (log-uniformly for the names in ``log``), from the campaign seed.  Gains not listed
    keep the campaign's ``[controller]`` values.

    Attributes:
        mode: ``"grid"`` or ``"random"``.
        params: Maps ``ka``, ``delta``, ``kv``, ``mu_eps`` (see :data:`SWEEP_PARAMS`) to
            their values (grid) or ``(low, high)`` ranges (random); only ``mu_eps`` may
            be 0.
        n_points: The number of points of a random sweep (>= 1; 0 for a grid).
        log: The gains drawn log-uniformly (random sweeps only; their ranges need
            ``low > 0``).
    """

    mode: str = "grid"
    params: Mapping[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)
    n_points: int = 0
    log: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Validate and normalize the fields.

        Raises:
            ScenarioError: With the offending gain or key as ``field``.
        """
        set_ = object.__setattr__
        set_(self, "mode", choice(self.mode, "mode", SWEEP_MODES, what="sweep mode"))
        if not self.params:
            raise ScenarioError(f"a sweep needs at least one of {', '.join(SWEEP_PARAMS)}",
                                field=None)
        params: dict[str, tuple[float, ...]] = {}
        for name, value in self.params.items():
            zero_ok = SWEEP_PARAMS[name]
            if self.mode == "grid":
                if not is_list(value) or not value:
                    raise ScenarioError(f"must be a non-empty list of values, got "
                                        f"{describe(value)}", field=name)
                vals = tuple(nonnegative(v, name) if zero_ok else positive(v, name)
                             for v in value)
            else:
                lo, hi = _range(value, name, positive=not zero_ok, low=0.0, high=math.inf)
                if name in self.log and not lo > 0.0:
                    raise ScenarioError("a log-uniform range needs low > 0", field=name)
                vals = (lo, hi)
            params[name] = vals
        set_(self, "params", params)
        if not is_list(self.log):
            raise ScenarioError(f"must be a list of gain names, got {describe(self.log)}",
                                field="log")
        for name in self.log:
            if name not in params:
                raise ScenarioError(f"{name!r} is not a swept gain; swept: "
                                    f"{', '.join(params)}", field="log")
        set_(self, "log", tuple(self.log))
        if self.mode == "random":
            set_(self, "n_points", _int(self.n_points, "n_points", low=1))
        elif self.n_points not in (0, None):
            raise ScenarioError("is for mode = 'random' only (a grid has one point per "
                                "combination)", field="n_points")
        elif self.log:
            raise ScenarioError("is for mode = 'random' only", field="log")

    def points(self, seed: int) -> list[dict[str, float]]:
        """Return the sweep points, in order.

        Point ``p`` of a random sweep comes from the stream
        ``SeedSequence(seed, spawn_key=(1, p))`` alone.

        Args:
            seed: The campaign seed.

        Returns:
            One ``{gain: value}`` dict per point.
        """
        names = list(self.params)
        if self.mode == "grid":
            return [dict(zip(names, combo, strict=True))
                    for combo in itertools.product(*(self.params[n] for n in names))]
        out = []
        for p in range(self.n_points):
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1, p)))
            point = {}
            for name in names:
                lo, hi = self.params[name]
                if name in self.log:
                    point[name] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
                else:
                    point[name] = float(rng.uniform(lo, hi))
            out.append(point)
        return out


@dataclasses.dataclass(frozen=True, kw_only=True)
class CampaignSpec:
    """A whole campaign (see the module docstring and ``docs/campaigns.md``).

    ``seed`` and the scenario index alone determine each scenario.  Every controller
    runs on the first ``n_scenarios`` scenarios, or on the first
    ``max_scenarios[controller]`` of them.  ``n_scenarios``, ``controllers`` and
    ``max_scenarios`` may change between runs into the same directory, the rest may not
    (:meth:`identity`).

    Attributes:
        name: The campaign's name (non-empty); generated scenarios are named after it.
        description: Free text.
        seed: The campaign seed, an integer >= 0.
        n_scenarios: The number of scenarios, >= 1.
        controllers: The controllers to run, among :data:`CAMPAIGN_CONTROLLERS`, each
            once.
        max_scenarios: Per controller, a smaller number of scenarios (a table, e.g.
            ``{mpc = 1000}`` for a slow kind).
        duration: The duration of each run [s].
        dt: The step and log interval [s], at most ``duration``.
        integrator: ``"rk4"`` or ``"adaptive"``.
        wall_time_limit: The wall-time limit of each run [s].
        generator: The randomized scenarios: planar swaps (:class:`GeneratorSpec`) or
            tasks for a URDF cell (:class:`CellGeneratorSpec`).
        safety: The collision radii ``r`` and detection radii ``R`` [m] and geometry
            options, as in a scenario's ``[safety]``.
        controller: The base gains, as in a scenario's ``[controller]``.
        sweep: The gain sweep, or ``None``.
        source: Where the spec came from (a path, ``"<dict>"``); not part of equality.
    """

    name: str
    description: str = ""
    seed: int
    n_scenarios: int
    controllers: tuple[str, ...]
    max_scenarios: Mapping[str, int] = dataclasses.field(default_factory=dict)
    duration: float = 5.0
    dt: float = 0.001
    integrator: str = "rk4"
    wall_time_limit: float = 300.0
    generator: GeneratorSpec | CellGeneratorSpec = dataclasses.field(
        default_factory=GeneratorSpec)
    safety: SafetySpec = dataclasses.field(
        default_factory=lambda: SafetySpec(r=0.1, R=0.6))
    controller: ControllerSpec = dataclasses.field(
        default_factory=lambda: ControllerSpec(deadlock=CAMPAIGN_DEADLOCK))
    sweep: SweepSpec | None = None
    source: str = dataclasses.field(default="", compare=False)

    def __post_init__(self) -> None:
        """Validate and normalize the fields and their consistency (every sweep point too).

        Raises:
            ScenarioError: With the offending dotted key as ``field``.
        """
        set_ = object.__setattr__
        set_(self, "name", string(self.name, "campaign.name", nonempty=True))
        set_(self, "description", string(self.description, "campaign.description"))
        set_(self, "seed", _int(self.seed, "campaign.seed", low=0))
        set_(self, "n_scenarios", _int(self.n_scenarios, "campaign.n_scenarios", low=1))
        kinds = self.controllers
        if not is_list(kinds) or not kinds:
            raise ScenarioError(f"must be a non-empty list of controller names, among "
                                f"{', '.join(CAMPAIGN_CONTROLLERS)}",
                                field="campaign.controllers")
        ks = tuple(choice(k, "campaign.controllers", CAMPAIGN_CONTROLLERS,
                           what="controller") for k in kinds)
        if len(set(ks)) != len(ks):
            raise ScenarioError("must not list a controller twice", field="campaign.controllers")
        set_(self, "controllers", ks)
        if not isinstance(self.max_scenarios, Mapping):
            raise ScenarioError(f"must be a table {{controller = count}}, got "
                                f"{describe(self.max_scenarios)}", field="campaign.max_scenarios")
        limits = {}
        for name, count in self.max_scenarios.items():
            key = f"campaign.max_scenarios.{name}"
            if name not in ks:
                raise ScenarioError(f"{name!r} is not one of the campaign's controllers "
                                    f"({', '.join(ks)})", field=key)
            limits[name] = _int(count, key, low=1)
        set_(self, "max_scenarios", limits)
        set_(self, "duration", positive(self.duration, "campaign.duration"))
        set_(self, "dt", positive(self.dt, "campaign.dt"))
        if self.dt > self.duration:
            raise ScenarioError(f"must not exceed duration ({self.duration!r}), got "
                                f"{self.dt!r}", field="campaign.dt")
        set_(self, "integrator", choice(self.integrator, "campaign.integrator", INTEGRATORS,
                                         what="integrator"))
        set_(self, "wall_time_limit", positive(self.wall_time_limit,
                                                "campaign.wall_time_limit"))
        g, saf = self.generator, self.safety
        if saf.self_collision:
            raise ScenarioError(NO_SELF_COLLISION, field="safety.self_collision")
        if isinstance(g, CellGeneratorSpec):
            self._check_cell(g, saf)
        elif not g.min_gap > saf.r:
            raise ScenarioError(f"must be larger than safety.r ({saf.r!r}), got {g.min_gap!r}",
                                field="generator.min_gap")
        elif g.goal_inside_fraction > 0 and not (g.goal_gap_inside[0] >= g.min_gap
                                                 and g.goal_gap_inside[1] < saf.R):
            lo, hi = g.goal_gap_inside
            raise ScenarioError(f"must lie within [min_gap, R) = [{g.min_gap:g}, {saf.R:g}) "
                                f"m, got [{lo:g}, {hi:g}]", field="generator.goal_gap_inside")
        for p, point in enumerate(self.sweep_points()):
            try:
                dataclasses.replace(self.controller, **point)  # type: ignore[arg-type]
            except ScenarioError as exc:
                raise ScenarioError(f"point {p} ({_point_text(point)}): {exc.reason}",
                                    field=f"sweep.{exc.field}" if exc.field else "sweep"
                                    ) from None

    @staticmethod
    def _check_cell(g: CellGeneratorSpec, saf: SafetySpec) -> None:
        """Check a URDF family's distances against ``[safety]`` (Theorem 1: goals outside R)."""
        if not g.start_distance(saf) > saf.r:
            raise ScenarioError(f"must be larger than safety.r ({saf.r!r}), got "
                                f"{g.start_distance(saf)!r}",
                                field="generator.start_min_distance")
        if not g.goal_distance(saf) >= saf.R:
            raise ScenarioError(f"must be at least safety.R ({saf.R!r}): Theorem 1 assumes "
                                f"the goals outside R, got {g.goal_distance(saf)!r}",
                                field="generator.goal_min_distance")

    def scenarios_for(self, controller: str) -> int:
        """Return how many scenarios (the first ones) run under ``controller``.

        Args:
            controller: One of the campaign's controllers.

        Returns:
            ``min(n_scenarios, max_scenarios[controller])`` (``n_scenarios`` without a
                limit).
        """
        return min(self.n_scenarios, self.max_scenarios.get(controller, self.n_scenarios))

    def run_settings(self) -> dict[str, Any]:
        """Return the settings every generated scenario takes from ``[campaign]``.

        Returns:
            ``duration`` [s], ``dt`` [s], ``integrator`` and ``wall_time_limit`` [s], as
                keyword arguments of a :class:`~coavoid.scenarios.schema.Scenario`.
        """
        return dict(duration=self.duration, dt=self.dt, integrator=self.integrator,
                    wall_time_limit=self.wall_time_limit)

    def sweep_points(self) -> list[dict[str, float]]:
        """Return the gain points of the sweep; a campaign without a sweep has one empty point."""
        return [{}] if self.sweep is None else self.sweep.points(self.seed)

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data with the TOML layout of a campaign file."""
        d = _plain(self)
        d.pop("source", None)
        top = {k: d.pop(k) for k in list(d) if k not in ("generator", "safety", "controller",
                                                         "sweep")}
        out: dict[str, Any] = {"campaign": top, **d}
        ctl = out["controller"]
        ctl.pop("kind", None)
        out["safety"] = {k: v for k, v in out["safety"].items() if k in _SAFETY_KEYS}
        for key in ("gains", "limits"):
            ctl.pop(key, None)
        if self.sweep is not None:
            sw = dict(out["sweep"])
            params = sw.pop("params")
            if self.sweep.mode == "grid":
                sw.pop("n_points", None)
                sw.pop("log", None)
            out["sweep"] = {**sw, **params}
        return out

    def identity(self) -> str:
        """Return a hash of everything that determines a run's result.

        That is all of :meth:`to_dict` but ``n_scenarios``, ``controllers``,
        ``max_scenarios`` and ``description`` (the growable keys), and but
        the ``[controller]`` keys of :data:`LATER_KEYS` at their values there (the keys
        came after campaigns were written: a campaign without them keeps its identity).

        Returns:
            The first 16 hex digits of the SHA-256 of the sorted JSON.
        """
        d = self.to_dict()
        for key in GROWABLE:
            d["campaign"].pop(key, None)
        for key, value in LATER_KEYS.items():  # at their old meaning: not in the identity
            if d["controller"].get(key) == value:
                d["controller"].pop(key)
        text = json.dumps(d, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


LATER_KEYS: dict[str, Any] = {"goal_tol": GOAL_TOL, "gravity_observer": 0.0,
                               "deadlock": CAMPAIGN_DEADLOCK}
"""``[controller]`` keys added after campaigns were written, and the value each has in a
campaign written without it (then it is left out of :meth:`CampaignSpec.identity`)."""


#: Why a campaign refuses ``safety.self_collision``: measured over 300 draws of each
#: family's boxes, 14 of the Panda pair's 42 self pairs (8 of 30 for two UR5s) are always
#: within R = 0.2 m, and some overlap (phi down to -0.063 m): no goal has every pair
#: outside R, and the planar swaps have end-effector pairs only.
NO_SELF_COLLISION = ("is not offered by campaigns: the capsules fitted to links two bodies "
                     "apart always lie within R of each other (some overlap), so no goal "
                     "would have every pair outside R")

#: The [campaign] keys that may change between runs into one directory.
GROWABLE = ("n_scenarios", "controllers", "max_scenarios", "description")


def _point_text(point: Mapping[str, float]) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in point.items())


# --------------------------------------------------------------------------- parsing

_TOP_TABLES = ("campaign", "generator", "safety", "controller", "sweep")
_CAMPAIGN_KEYS = ("name", "description", "seed", "n_scenarios", "controllers",
                  "max_scenarios", "duration", "dt", "integrator", "wall_time_limit")
_GENERATOR_KEYS = keys_of(GeneratorSpec)
_CELL_GENERATOR_KEYS = keys_of(CellGeneratorSpec)
_SAFETY_KEYS = ("r", "R", "link_radius", "capsule_margin")
# the campaign cores run the paper's law with the gains given: the bounded law and the
# auto gains are not in them yet
_CONTROLLER_KEYS = keys_of(ControllerSpec, exclude=("kind", "gains", "limits"))
_SWEEP_KEYS = ("mode", "n_points", "log", *SWEEP_PARAMS)


def parse_campaign(data: Mapping[str, Any], *, source: str = "<dict>") -> CampaignSpec:
    """Validate a mapping with the structure of a campaign TOML file."""
    top = table(data, "", "a campaign")
    check_keys(top, _TOP_TABLES, ("campaign",), "", "the top level")
    camp = table(top["campaign"], "campaign", "[campaign]")
    check_keys(camp, _CAMPAIGN_KEYS, ("name", "seed", "n_scenarios", "controllers"),
                "campaign", "[campaign]")
    gen = dict(table(top.get("generator", {}), "generator", "[generator]"))
    family = choice(gen.pop("family", "planar"), "generator.family", FAMILY_NAMES,
                    what="generator family")
    planar = family == "planar"
    _check_generator_keys(gen, family)
    with within("generator"):
        gen_kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                      for k, v in gen.items()}
        generator: GeneratorSpec | CellGeneratorSpec = (
            GeneratorSpec(**gen_kwargs) if planar
            else CellGeneratorSpec(family=family, **gen_kwargs))
    saf = table(top.get("safety", {"r": 0.1, "R": 0.6}), "safety", "[safety]")
    if "self_collision" in saf:
        raise ScenarioError(NO_SELF_COLLISION, field="safety.self_collision")
    check_keys(saf, _SAFETY_KEYS, ("r", "R"), "safety", "[safety]")
    with within("safety"):
        safety = SafetySpec(**saf)
    ctl = table(top.get("controller", {}), "controller", "[controller]")
    if "kind" in ctl:
        raise ScenarioError("a campaign lists its kinds in [campaign].controllers; drop "
                            "[controller].kind", field="controller.kind")
    check_keys(ctl, _CONTROLLER_KEYS, (), "controller", "[controller]")
    with within("controller"):  # CAMPAIGN_DEADLOCK unless it asks for the default handling
        controller = ControllerSpec(**{"deadlock": CAMPAIGN_DEADLOCK, **ctl})
    sweep = None
    if "sweep" in top:
        sw = table(top["sweep"], "sweep", "[sweep]")
        check_keys(sw, _SWEEP_KEYS, (), "sweep", "[sweep]")
        params = {k: sw[k] for k in SWEEP_PARAMS if k in sw}
        with within("sweep"):
            sweep = SweepSpec(mode=sw.get("mode", "grid"), params=params,
                              n_points=sw.get("n_points", 0), log=tuple(sw.get("log", ())))
    kwargs = dict(camp)
    if isinstance(kwargs.get("controllers"), list):
        kwargs["controllers"] = tuple(kwargs["controllers"])
    return CampaignSpec(**kwargs, generator=generator, safety=safety, controller=controller,
                        sweep=sweep, source=source)


def _check_generator_keys(gen: Mapping[str, Any], family: str) -> None:
    """Refuse the keys of the other generator (planar keys for a URDF family and back)."""
    own, other = ((_GENERATOR_KEYS, _CELL_GENERATOR_KEYS) if family == "planar"
                  else (_CELL_GENERATOR_KEYS, _GENERATOR_KEYS))
    for key in gen:
        if key in other and key not in own:
            who = ("the URDF families" if family == "planar" else "the planar generator "
                   "(family = 'planar')")
            raise ScenarioError(f"is a key of {who}, not of family {family!r}; its keys: "
                                f"{', '.join(k for k in own if k != 'family')}",
                                field=f"generator.{key}")
    check_keys(gen, tuple(k for k in own if k != "family"), (), "generator", "[generator]")


def loads_campaign(text: str, *, source: str = "<string>") -> CampaignSpec:
    """Parse and validate campaign TOML text."""
    return parse_campaign(toml_data(text, source), source=source)


def builtin_campaigns() -> dict[str, Path]:
    """The built-in campaign files, ``{name: path}`` sorted by name."""
    return builtin_files(Path(__file__).resolve().parent / "builtin")


def load_campaign(name_or_path: str | os.PathLike[str]) -> CampaignSpec:
    """Load a campaign from a TOML file, or a built-in campaign by name (no extension)."""
    text = os.fspath(name_or_path)
    path = Path(text)
    if not path.is_file():
        builtins = builtin_campaigns()
        if text not in builtins:
            raise ScenarioError(f"no campaign file {text} and no built-in campaign of that "
                                f"name (built-in: {', '.join(builtins) or 'none'})")
        path = builtins[text]
    return parse_campaign(read_toml(path), source=str(path))
