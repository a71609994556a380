"""Animations of runs: the arms moving beside their pair distances.

The output is an animated GIF, an MP4 video, or one PNG frame.

Left panel: the cell at the frame's instant, drawn with the cell's own forward kinematics
(``arm.joint_positions``, ``arm.end_effector``, ``Cell.primitives`` for the capsules,
``Cell.state`` for the closest pair's witness points).  Planar cells are drawn in 2-D:
links, joints, end effectors, and, for ``geometry = "end-effector"``, a circle of radius r
(solid) and one of radius R (dashed) around each end effector: the other arm's end
effector inside the r circle is a collision, inside the R circle the avoidance is active.
With capsules the capsules are drawn instead (outlines at their radius).  Cells with a
URDF arm are drawn in 3-D (mplot3d): skeletons, capsules as wireframe tubes, spheres of
radius r and R around the end effectors for end-effector geometry, and the end-effector
paths trailing.  Right panel: for each pair of arms the smallest distance over its pairs
against time, r and R, and a cursor at the frame's time.

Frame count: ``round(duration / speed * fps)`` frames (at least 1), evenly spaced from the
first to the last logged sample, at most ``max_frames`` (then the animation plays faster
than ``speed``); each frame shows the logged sample nearest its time.  GIFs are written by
Pillow, MP4s (H.264) by matplotlib's FFMpegWriter with the ffmpeg binary of
``imageio-ffmpeg``.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon

from coavoid.errors import InputError, ScenarioError
from coavoid.model.cell import Cell
from coavoid.output.series import thin
from coavoid.sim.simulate import SimulationResult

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
          "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
PAIR_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
               "tab:olive", "tab:cyan", "black")
"""Colours of the distance curves (no red and no gray: those are the r and R lines)."""
FORMATS = (".gif", ".mp4", ".png")
"""Output extensions: an animated GIF, an MP4 video, or one frame as a PNG image."""
RUN_FILES = ("scenario.json", "trajectory.csv")
"""The files of a run directory that an animation needs (``metrics.json`` is optional)."""
DEFAULT_FPS = 25
DEFAULT_MAX_FRAMES = 600
DEFAULT_DPI = 80


@dataclass(frozen=True)
class AnimationInfo:
    """What was written by :func:`render`.

    Attributes:
        path: The file written.
        frames: Its frame count, as stored in the file.
        fps: Its frame rate [1/s].
        seconds: Its playing time [s], as stored in the file (a GIF stores its frame
            delays in 1/100 s); 0 for a PNG.
    """

    path: Path
    frames: int
    fps: float
    seconds: float


@dataclass(frozen=True)
class Track:
    """What an animation draws from a run.

    Attributes:
        t: Sample times [s], shape ``(T,)``.
        q: Stacked joint angles [rad], shape ``(T, N)``.
        phi: Pair distances [m], shape ``(T, P)``.
        q_goal: The goal [rad], shape ``(N,)``, or ``None``.
        status: The run's final status (see ``docs/formats.md``, exit status).
        message: The run's final message.
        title: Title of the animation.
    """

    t: np.ndarray
    q: np.ndarray
    phi: np.ndarray
    q_goal: np.ndarray | None
    status: str
    message: str
    title: str


# --- inputs ---------------------------------------------------------------------------

def _integer(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _check_options(fps: int, speed: float, max_frames: int, dpi: int) -> None:
    if not (_integer(fps) and fps >= 1):
        raise InputError(f"fps must be an integer >= 1, got {fps!r}")
    if not (isinstance(speed, numbers.Real) and not isinstance(speed, bool)
            and math.isfinite(speed) and speed > 0):
        raise InputError(f"speed must be a positive number (1 = real time), got {speed!r}")
    if not (_integer(max_frames) and max_frames >= 1):
        raise InputError(f"max_frames must be an integer >= 1, got {max_frames!r}")
    if not (_integer(dpi) and dpi >= 10):
        raise InputError(f"dpi must be an integer >= 10, got {dpi!r}")


def _out_path(out: str | os.PathLike[str]) -> Path:
    path = Path(out)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise InputError(f"{path}: unknown output extension {path.suffix or '(none)'!r}; "
                         f"valid: {', '.join(FORMATS)}")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file name ending in "
                         f"{', '.join(FORMATS)}")
    return path


def frame_times(t: np.ndarray, *, fps: int = DEFAULT_FPS, speed: float = 1.0,
                max_frames: int = DEFAULT_MAX_FRAMES) -> np.ndarray:
    """Return the times of the frames of a run logged at times ``t``.

    ``round((t[-1] - t[0]) / speed * fps)`` frames (at least 1, at most ``max_frames``),
    evenly spaced from ``t[0]`` to ``t[-1]``.

    Args:
        t: Logged sample times [s], shape ``(T,)``, ``T >= 1``.
        fps: Frame rate [1/s], an integer >= 1.
        speed: Playing speed, > 0 (1 = real time).
        max_frames: Most frames, an integer >= 1 (beyond it the animation plays faster
            than ``speed``).

    Returns:
        The frame times [s], shape ``(frames,)``.

    Raises:
        InputError: An option out of range, or no logged sample.
    """
    _check_options(fps, speed, max_frames, DEFAULT_DPI)
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise InputError("a run needs at least one logged sample to animate")
    span = float(t[-1] - t[0])
    n = min(max_frames, max(1, round(span / speed * fps)))
    return np.linspace(float(t[0]), float(t[-1]), n)


def load_run(run_dir: str | os.PathLike[str]) -> tuple[Cell, Track]:
    """Rebuild the cell of a run directory and read its samples.

    The cell comes from the directory's ``scenario.json`` (as ``coavoid run ... --out
    DIR`` writes it), the samples from ``trajectory.csv`` and the status from
    ``metrics.json`` when there is one (see ``docs/formats.md``).

    Args:
        run_dir: The run directory.

    Returns:
        ``(cell, track)``: the rebuilt :class:`~coavoid.model.cell.Cell` and the
            :class:`Track` of the run (status ``"unknown"`` without ``metrics.json``).

    Raises:
        InputError: Anything that is not a readable run directory: missing files,
            unreadable JSON, an invalid scenario, a trajectory that does not fit the cell.
    """
    from coavoid.scenarios import parse_scenario
    from coavoid.scenarios.build import build

    d = Path(run_dir)
    if not d.exists():
        raise InputError(f"no run directory {d}")
    if not d.is_dir():
        raise InputError(f"{d} is not a directory (a run directory is what "
                         "`coavoid run SCENARIO --out DIR` writes)")
    missing = [f for f in RUN_FILES if not (d / f).is_file()]
    if missing:
        raise InputError(f"{d} is not a run directory: no {' and no '.join(missing)} "
                         "(`coavoid run SCENARIO --out DIR` writes one)")
    try:
        data = json.loads((d / "scenario.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{d / 'scenario.json'}: cannot read it as JSON: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"{d / 'scenario.json'}: expected a JSON object (a scenario)")
    try:
        scenario = parse_scenario(data, source=str(d / "scenario.json"))
        setup = build(scenario)
    except ScenarioError as exc:
        raise InputError(f"{d / 'scenario.json'}: {exc}") from None
    cell = setup.cell
    status, message = "unknown", "no metrics.json"
    if (d / "metrics.json").is_file():
        try:
            metrics = json.loads((d / "metrics.json").read_text())
            status = str(metrics.get("status", "unknown"))
            message = str(metrics.get("message", ""))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            raise InputError(f"{d / 'metrics.json'}: cannot read it as a JSON object"
                             ) from None
    t, q, phi = _read_trajectory(d / "trajectory.csv", cell)
    title = f"{scenario.name} [{scenario.controller.kind}, {scenario.plant.engine}]"
    track = Track(t=t, q=q, phi=phi, q_goal=np.asarray(setup.q_goal, dtype=float),
                  status=status, message=message, title=title)
    return cell, track


def _read_trajectory(path: Path, cell: Cell) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return t, q and phi of ``trajectory.csv``, checked against the cell.

    The columns are those of :func:`coavoid.output.files.trajectory_columns`.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    joints = [f"q_{label}_{j + 1}" for label, arm in zip(cell.labels, cell.arms, strict=True)
              for j in range(arm.n_dof)]
    pairs = [f"phi_{name}" for name in cell.pair_names()]
    want = ["t", *joints, *pairs]
    try:
        with path.open("rb") as fh:
            header = fh.readline().decode("utf-8").strip().split(",")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read it: {exc}") from None
    absent = [c for c in want if c not in header]
    if absent:
        raise InputError(f"{path}: has no column {absent[0]!r}"
                         f"{f' (and {len(absent) - 1} more)' if len(absent) > 1 else ''}; "
                         "it does not belong to the scenario.json beside it")
    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
            include_columns=want, column_types={c: pa.float64() for c in want}))
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path}: not a numeric trajectory: {' '.join(str(exc).split())}"
                         ) from None
    if table.num_rows == 0:
        raise InputError(f"{path}: has no samples")
    cols = {c: table.column(c).to_numpy() for c in want}
    t = np.asarray(cols["t"], dtype=float)
    q = np.column_stack([cols[c] for c in joints]).astype(float)
    phi = (np.column_stack([cols[c] for c in pairs]).astype(float) if pairs
           else np.zeros((t.size, 0)))
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InputError(f"{path}: the time column is not finite and non-decreasing")
    return t, q, phi


# --- drawing --------------------------------------------------------------------------

def _is_spatial(cell: Cell) -> bool:
    return any(not a.planar for a in cell.arms)


def _arm_groups(cell: Cell) -> dict[tuple[int, int], list[int]]:
    groups: dict[tuple[int, int], list[int]] = {}
    for k, p in enumerate(cell.pairs):
        groups.setdefault((p.arm_i, p.arm_j), []).append(k)
    return groups


def _arm_radii(cell: Cell) -> list[tuple[float, float]]:
    """Per arm the largest r and R of its pairs (drawn around its end effector)."""
    out = []
    for a in range(cell.n_arms):
        ks = [k for k, p in enumerate(cell.pairs) if a in (p.arm_i, p.arm_j)]
        out.append((float(cell.r[ks].max()), float(cell.R[ks].max())) if ks else (0.0, 0.0))
    return out


def _capsule_ranges(cell: Cell) -> list[range]:
    """The primitive indices of each arm's capsules in ``Cell.primitives``."""
    p0 = cell._prim0  # the end-effector point first, then the capsules
    return [range(int(p0[a]) + 1, int(p0[a + 1])) for a in range(cell.n_arms)]


def _stadium(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 12) -> np.ndarray:
    """Outline (2-D) of the capsule of segment p0-p1 (x, y) and ``radius``."""
    d = p1 - p0
    length = float(np.hypot(d[0], d[1]))
    ang = math.atan2(d[1], d[0]) if length > 1e-12 else 0.0
    a1 = np.linspace(ang - np.pi / 2, ang + np.pi / 2, n)  # cap around p1
    a0 = a1 + np.pi                                       # cap around p0
    pts1 = p1[None, :2] + radius * np.column_stack([np.cos(a1), np.sin(a1)])
    pts0 = p0[None, :2] + radius * np.column_stack([np.cos(a0), np.sin(a0)])
    return np.vstack([pts1, pts0])


def _perp_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def _tube(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 12,
          spokes: int = 6) -> list[np.ndarray]:
    """Return the wireframe (3-D polylines) of a capsule.

    Rings at both ends and in the middle, lines along it, and a half ring over each end
    cap in two planes.
    """
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    if length < 1e-9:
        return _sphere_rings(p0, radius, n)
    a = axis / length
    u, v = _perp_basis(axis)
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    ring = radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)
    lines = [c + ring for c in (p0, 0.5 * (p0 + p1), p1)]
    for s in np.linspace(0.0, 2 * np.pi, spokes, endpoint=False):
        off = radius * (math.cos(s) * u + math.sin(s) * v)
        lines.append(np.array([p0 + off, p1 + off]))
    half = np.linspace(0.0, np.pi, n // 2 + 1)
    for w in (u, v):
        lines.append(p1 + radius * (np.cos(half)[:, None] * w + np.sin(half)[:, None] * a))
        lines.append(p0 + radius * (np.cos(half)[:, None] * w - np.sin(half)[:, None] * a))
    return lines


def _sphere_rings(c: np.ndarray, radius: float, n: int = 24) -> list[np.ndarray]:
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    cs, sn = np.cos(th), np.sin(th)
    z = np.zeros_like(th)
    return [c + radius * np.column_stack(x) for x in ((cs, sn, z), (cs, z, sn), (z, cs, sn))]


def _limits(points: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    lo = points.min(axis=0) - pad
    hi = points.max(axis=0) + pad
    return lo, hi


class _Scene:
    """The figure of an animation and its artists; :meth:`draw` sets them to frame k."""

    def __init__(self, cell: Cell, track: Track, times: np.ndarray, *,
                 trail: bool = True) -> None:
        self.cell, self.track, self.times = cell, track, times
        self.idx = np.clip(np.searchsorted(track.t, times), 0, track.t.size - 1)
        # the nearest logged sample to each frame time
        prev = np.clip(self.idx - 1, 0, track.t.size - 1)
        closer = np.abs(track.t[prev] - times) < np.abs(track.t[self.idx] - times)
        self.idx = np.where(closer, prev, self.idx)
        self.spatial = _is_spatial(cell)
        self.trail = trail
        self.has_capsules = any(len(c) for c in cell.capsules)
        self.caps = _capsule_ranges(cell)
        self.radii = _arm_radii(cell)
        # kinematics at every frame, computed once with the cell's forward kinematics
        n_f, A = times.size, cell.n_arms
        self.joints = [[arm.joint_positions(track.q[i, sl]) for i in self.idx]
                       for arm, sl in zip(cell.arms, cell.slices, strict=True)]
        self.ee = np.empty((n_f, A, 3))
        for a, (arm, sl) in enumerate(zip(cell.arms, cell.slices, strict=True)):
            self.ee[:, a] = arm.end_effector_path(track.q[self.idx, sl])
        self.goal = None
        if track.q_goal is not None:
            self.goal = np.array([arm.end_effector(track.q_goal[sl])[0]
                                  for arm, sl in zip(cell.arms, cell.slices, strict=True)])
        self.prims = ([cell.primitives(track.q[i])[:3] for i in self.idx]
                      if self.has_capsules else None)
        self.fig = plt.figure(figsize=(11.0, 4.8))
        grid = self.fig.add_gridspec(1, 2, width_ratios=(1.15, 1.0), left=0.04, right=0.98,
                                     bottom=0.12, top=0.83, wspace=0.18)
        if self.spatial:
            self.ax = self.fig.add_subplot(grid[0], projection="3d")
            self._setup_3d()
        else:
            self.ax = self.fig.add_subplot(grid[0])
            self._setup_2d()
        self.axd = self.fig.add_subplot(grid[1])
        self._setup_distances()
        self.title = self.fig.suptitle("", fontsize=10)

    # bounds of everything that moves, so the axes never rescale between frames
    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        pts = [p for arm in self.joints for p in arm]
        pts.append(self.ee.reshape(-1, 3))
        if self.goal is not None:
            pts.append(self.goal)
        pad = 0.05
        if self.prims is not None:
            rad = self.prims[0][2]
            pad = max(pad, float(rad.max()) if rad.size else 0.0)
            idx = [j for r in self.caps for j in r]
            for p0, p1, _ in self.prims:
                pts += [p0[idx], p1[idx]]
        if not self.has_capsules:
            pad = max(pad, max(r for r, _ in self.radii))
        return _limits(np.vstack(pts), pad + 0.05)

    def _setup_2d(self) -> None:
        ax, cell = self.ax, self.cell
        lo, hi = self._bounds()
        if not self.has_capsules and cell.n_pairs:
            R_max = max(R for _, R in self.radii)
            lo, hi = lo - 0.5 * R_max, hi + 0.5 * R_max
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, lw=0.3, alpha=0.5)
        self.links, self.ee_marks, self.trails, self.circles, self.cap_patches = [], [], [], [], []
        for a in range(cell.n_arms):
            c = COLORS[a % len(COLORS)]
            base = self.joints[a][0][0]
            ax.plot(base[0], base[1], "s", color=c, ms=8, alpha=0.8)
            (line,) = ax.plot([], [], "-o", color=c, lw=3, ms=5, mfc="white",
                              label=cell.labels[a])
            self.links.append(line)
            (trail,) = ax.plot([], [], color=c, lw=1, alpha=0.6)
            self.trails.append(trail)
            (mark,) = ax.plot([], [], "o", color=c, ms=7)
            self.ee_marks.append(mark)
            if self.goal is not None:
                ax.plot(self.goal[a, 0], self.goal[a, 1], "x", color=c, ms=9, mew=2)
            if not self.has_capsules and cell.n_pairs:
                r, R = self.radii[a]
                cr = Circle((0, 0), r, fill=False, color=c, lw=1.2)
                cR = Circle((0, 0), R, fill=False, color=c, lw=0.8, ls="--", alpha=0.7)
                ax.add_patch(cr)
                ax.add_patch(cR)
                self.circles.append((cr, cR))
            patches = []
            for _ in self.caps[a]:
                poly = Polygon(np.zeros((3, 2)), closed=True, fc=c, ec=c, alpha=0.25, lw=1)
                ax.add_patch(poly)
                patches.append(poly)
            self.cap_patches.append(patches)
        (self.witness,) = ax.plot([], [], color="k", lw=1, ls=":")
        ax.legend(fontsize=7, loc="upper right")

    def _setup_3d(self) -> None:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        ax, cell = self.ax, self.cell
        lo, hi = self._bounds()
        span = hi - lo
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(min(lo[2], 0.0), hi[2])
        span[2] = hi[2] - min(lo[2], 0.0)
        ax.set_box_aspect(tuple(float(s) for s in span / span.max()))
        ax.view_init(elev=24, azim=-62)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.set_zlabel("z [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        self.links, self.ee_marks, self.trails, self.wires, self.spheres = [], [], [], [], []
        for a, _arm in enumerate(cell.arms):
            c = COLORS[a % len(COLORS)]
            base = self.joints[a][0][0]
            ax.scatter([base[0]], [base[1]], [base[2]], color=c, marker="s", s=40)
            (line,) = ax.plot([], [], [], "-o", color=c, lw=2.5, ms=3, label=cell.labels[a])
            self.links.append(line)
            (trail,) = ax.plot([], [], [], color=c, lw=1.2, alpha=0.8)
            self.trails.append(trail)
            (mark,) = ax.plot([], [], [], "o", color=c, ms=5)
            self.ee_marks.append(mark)
            if self.goal is not None:
                ax.plot([self.goal[a, 0]], [self.goal[a, 1]], [self.goal[a, 2]], "x",
                        color=c, ms=8, mew=2)
            wire = Line3DCollection([], colors=c, linewidths=0.6, alpha=0.55)
            ax.add_collection3d(wire, autolim=False)
            self.wires.append(wire)
            if not self.has_capsules and cell.n_pairs:
                sr = Line3DCollection([], colors=c, linewidths=1.0)
                sR = Line3DCollection([], colors=c, linewidths=0.6, linestyles="--", alpha=0.6)
                ax.add_collection3d(sr, autolim=False)
                ax.add_collection3d(sR, autolim=False)
                self.spheres.append((sr, sR))
        (self.witness,) = ax.plot([], [], [], color="k", lw=1.2, ls=":")
        ax.legend(fontsize=7, loc="upper left")

    def _setup_distances(self) -> None:
        ax, cell, tr = self.axd, self.cell, self.track
        self.groups = _arm_groups(cell)
        self.dist_marks = []
        if cell.n_pairs:
            for g, ((i, j), ks) in enumerate(self.groups.items()):
                label = (f"{cell.labels[i]} self" if i == j
                         else f"{cell.labels[i]}-{cell.labels[j]}")
                y = tr.phi[:, ks].min(axis=1)
                c = PAIR_COLORS[g % len(PAIR_COLORS)] if len(self.groups) > 1 else "k"
                ax.plot(*thin(tr.t, y), color=c, lw=1.2, label=label)
                (mark,) = ax.plot([], [], "o", color=c, ms=5)
                self.dist_marks.append((mark, ks))
            r, R = float(cell.r.min()), float(cell.R.max())
            ax.axhline(r, color="red", lw=1.0, label=f"r = {r:g} m")
            ax.axhline(R, color="gray", lw=0.9, ls="--", label=f"R = {R:g} m")
            finite = tr.phi[np.isfinite(tr.phi)]
            top = max(1.5 * R, min(float(finite.max()) * 1.05 if finite.size else R, 3 * R))
            ax.set_ylim(0.0, top)
            ax.legend(fontsize=7, loc="upper right")
        else:
            ax.text(0.5, 0.5, "no collision pairs", ha="center", va="center",
                    transform=ax.transAxes)
        t0, t1 = float(tr.t[0]), float(tr.t[-1])
        ax.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("distance phi [m] (min per pair of arms)")
        ax.grid(True, lw=0.3, alpha=0.5)
        self.cursor = ax.axvline(t0, color="k", lw=0.8)

    def _phase(self, i: int) -> tuple[str, float | None]:
        cell, phi = self.cell, self.track.phi[i]
        if not cell.n_pairs:
            return "no pairs", None
        k = int(np.argmin(phi))
        if phi[k] <= cell.r[k]:
            return "collision: phi <= r", float(phi[k])
        if np.any(phi <= cell.R):
            return "avoiding: phi <= R", float(phi[k])
        return "clear: phi > R", float(phi[k])

    def draw(self, f: int) -> None:
        cell, tr = self.cell, self.track
        i = int(self.idx[f])
        t = float(tr.t[i])
        st = cell.state(tr.q[i], np.zeros(cell.n_dof)) if cell.n_pairs else None
        for a in range(cell.n_arms):
            pts = self.joints[a][f]
            path = self.ee[: f + 1, a] if self.trail else self.ee[f:f + 1, a]
            if self.spatial:
                self.links[a].set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
                self.trails[a].set_data_3d(path[:, 0], path[:, 1], path[:, 2])
                e = self.ee[f, a]
                self.ee_marks[a].set_data_3d([e[0]], [e[1]], [e[2]])
                segs: list[np.ndarray] = []
                if self.prims is not None:
                    p0, p1, rad = self.prims[f]
                    for j in self.caps[a]:
                        segs += _tube(p0[j], p1[j], float(rad[j]))
                self.wires[a].set_segments(segs)
                if self.spheres:
                    r, R = self.radii[a]
                    self.spheres[a][0].set_segments(_sphere_rings(e, r))
                    self.spheres[a][1].set_segments(_sphere_rings(e, R))
            else:
                self.links[a].set_data(pts[:, 0], pts[:, 1])
                self.trails[a].set_data(path[:, 0], path[:, 1])
                e = self.ee[f, a]
                self.ee_marks[a].set_data([e[0]], [e[1]])
                for circ in self.circles[a] if self.circles else ():
                    circ.set_center((float(e[0]), float(e[1])))
                if self.prims is not None:
                    p0, p1, rad = self.prims[f]
                    for poly, j in zip(self.cap_patches[a], self.caps[a], strict=True):
                        poly.set_xy(_stadium(p0[j], p1[j], float(rad[j])))
        phase, phi_min = self._phase(i)
        if st is not None:
            k = int(np.argmin(tr.phi[i]))
            w = st.witness[k]
            near = tr.phi[i, k] <= cell.R[k]
            self.witness.set_color("red" if near else "0.4")
            if self.spatial:
                self.witness.set_data_3d(w[:, 0], w[:, 1], w[:, 2])
            else:
                self.witness.set_data(w[:, 0], w[:, 1])
        self.cursor.set_xdata([t, t])
        for mark, ks in self.dist_marks:
            mark.set_data([t], [float(tr.phi[i, ks].min())])
        closest = "" if phi_min is None else f", min phi = {phi_min:.3f} m"
        run = f"run status: {tr.status}" + (f" ({tr.message})" if tr.message else "")
        if len(run) > 110:  # a long message (a collision's) must not leave the figure
            run = run[:108].rstrip() + "...)"
        self.title.set_text(f"{tr.title}   t = {t:6.2f} s of {float(tr.t[-1]):.2f} s\n"
                            f"{phase}{closest}\n{run}")


# --- writing --------------------------------------------------------------------------

def _read_back(path: Path, fps: int) -> tuple[int, float]:
    """Frame count and playing time as stored in the written file."""
    if path.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(path) as im:
            n = int(getattr(im, "n_frames", 1))
            total = 0.0
            for k in range(n):
                im.seek(k)
                total += float(im.info.get("duration", 1000.0 / fps))
        return n, round(total / 1000.0, 6)
    if path.suffix.lower() == ".mp4":
        import imageio_ffmpeg

        n, secs = imageio_ffmpeg.count_frames_and_secs(str(path))
        return int(n), float(secs)
    return 1, 0.0


def _ffmpeg_writer(fps: int) -> Any:
    from matplotlib.animation import FFMpegWriter

    try:
        import imageio_ffmpeg
    except ImportError:  # pragma: no cover - a declared dependency
        raise InputError("MP4 output needs the package imageio-ffmpeg "
                         "(pip install imageio-ffmpeg), or write a .gif") from None
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return FFMpegWriter(fps=int(fps), codec="h264", extra_args=["-pix_fmt", "yuv420p"])


def render(cell: Cell, track: Track, out: str | os.PathLike[str], *,
           fps: int = DEFAULT_FPS, speed: float = 1.0, max_frames: int = DEFAULT_MAX_FRAMES,
           dpi: int = DEFAULT_DPI, at: float | None = None, trail: bool = True
           ) -> AnimationInfo:
    """Write the animation of ``track`` on ``cell`` to ``out``.

    A .gif or .mp4 gets the animation, a .png the one frame nearest time ``at``
    (default: the closest approach).  The frame count follows :func:`frame_times`.

    Args:
        cell: The cell to draw (its kinematics place the arms).
        track: The samples to draw; they must fit ``cell``.
        out: The output file, ending in .gif, .mp4 or .png.
        fps: Frame rate [1/s], an integer >= 1.
        speed: Playing speed, > 0 (1 = real time).
        max_frames: Most frames, an integer >= 1 (beyond it the animation plays faster
            than ``speed``).
        dpi: Resolution [dots per inch], an integer >= 10.
        at: Time of the single PNG frame [s], within the run.
        trail: Draw the end-effector paths trailing.

    Returns:
        The :class:`AnimationInfo` of the file written.

    Raises:
        InputError: An option out of range, a bad extension or a directory as ``out``,
            samples that do not fit the cell, ``at`` outside the run, MP4 without
            ``imageio-ffmpeg``, or a file that cannot be written.
    """
    _check_options(fps, speed, max_frames, dpi)
    path = _out_path(out)
    t = track.t
    if track.q.shape != (t.size, cell.n_dof) or track.phi.shape != (t.size, cell.n_pairs):
        raise InputError(f"the samples do not fit the cell: q {track.q.shape}, phi "
                         f"{track.phi.shape} for {t.size} samples, {cell.n_dof} joints and "
                         f"{cell.n_pairs} pairs")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".png":
        if at is None:
            at = (float(t[int(np.argmin(track.phi.min(axis=1)))]) if cell.n_pairs
                  else float(t[-1]))
        if not (math.isfinite(at) and t[0] <= at <= t[-1]):
            raise InputError(f"at = {at!r} s is outside the run [{t[0]:g}, {t[-1]:g}] s")
        frames = frame_times(t, fps=fps, speed=speed, max_frames=max_frames)
        frames = np.append(frames[frames < at], at)  # the trail up to `at`
        scene = _Scene(cell, track, frames, trail=trail)
        scene.draw(frames.size - 1)
        scene.fig.savefig(path, dpi=dpi)
        plt.close(scene.fig)
        return AnimationInfo(path=path, frames=1, fps=float(fps), seconds=0.0)
    times = frame_times(t, fps=fps, speed=speed, max_frames=max_frames)
    scene = _Scene(cell, track, times, trail=trail)
    if path.suffix.lower() == ".gif":
        from matplotlib.animation import PillowWriter

        writer: Any = PillowWriter(fps=int(fps))
    else:
        writer = _ffmpeg_writer(fps)
    try:
        with writer.saving(scene.fig, str(path), dpi):
            for f in range(times.size):
                scene.draw(f)
                writer.grab_frame()
    except OSError as exc:
        raise InputError(f"{path}: cannot write it: {exc}") from None
    finally:
        plt.close(scene.fig)
    n, seconds = _read_back(path, fps)
    return AnimationInfo(path=path, frames=n, fps=float(fps), seconds=seconds)


def animate_run(run_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None,
                *, fps: int = DEFAULT_FPS, speed: float = 1.0,
                max_frames: int = DEFAULT_MAX_FRAMES, dpi: int = DEFAULT_DPI,
                at: float | None = None) -> AnimationInfo:
    """Animate the run in ``run_dir`` (written by ``coavoid run``) into ``out``.

    Args:
        run_dir: The run directory (see :func:`load_run`).
        out: The output file (.gif, .mp4, or .png for the one frame at ``at``); default
            ``run_dir/animation.gif``.
        fps: Frame rate [1/s], an integer >= 1.
        speed: Playing speed, > 0 (1 = real time).
        max_frames: Most frames, an integer >= 1 (beyond it the animation plays faster
            than ``speed``).
        dpi: Resolution [dots per inch], an integer >= 10.
        at: Time of the single frame [s]; needs a .png ``out``.

    Returns:
        The :class:`AnimationInfo` of the file written.

    Raises:
        InputError: As :func:`load_run` and :func:`render`, and ``at`` without a .png
            output.
    """
    if out is not None:
        _out_path(out)  # refuse a bad extension before the (slower) rebuild of the cell
    if at is not None and (out is None or Path(out).suffix.lower() != ".png"):
        raise InputError("at (the time of a single frame) needs a .png output")
    _check_options(fps, speed, max_frames, dpi)
    cell, track = load_run(run_dir)
    target = Path(run_dir) / "animation.gif" if out is None else Path(out)
    return render(cell, track, target, fps=fps, speed=speed, max_frames=max_frames, dpi=dpi,
                  at=at)


def animate_result(result: SimulationResult, out: str | os.PathLike[str], *,
                   cell: Cell | None = None, title: str | None = None,
                   fps: int = DEFAULT_FPS, speed: float = 1.0,
                   max_frames: int = DEFAULT_MAX_FRAMES, dpi: int = DEFAULT_DPI,
                   at: float | None = None) -> AnimationInfo:
    """Animate a :class:`SimulationResult` in memory.

    Args:
        result: The run to animate.
        out: The output file, ending in .gif, .mp4 or .png.
        cell: The cell to draw; default the result's own (pass another cell with the
            same arms and pairs to draw it differently).
        title: Title of the animation; default ``"[kind]"`` of the controller.
        fps: Frame rate [1/s], an integer >= 1.
        speed: Playing speed, > 0 (1 = real time).
        max_frames: Most frames, an integer >= 1 (beyond it the animation plays faster
            than ``speed``).
        dpi: Resolution [dots per inch], an integer >= 10.
        at: Time of the single PNG frame [s].

    Returns:
        The :class:`AnimationInfo` of the file written.

    Raises:
        InputError: As :func:`render`.
    """
    cell = result.cell if cell is None else cell
    q_goal = getattr(result.controller, "q_goal", None)
    track = Track(t=np.asarray(result.t, dtype=float), q=np.asarray(result.q, dtype=float),
                  phi=np.asarray(result.phi, dtype=float),
                  q_goal=None if q_goal is None else np.asarray(q_goal, dtype=float),
                  status=result.status, message=result.message,
                  title=title if title is not None else f"[{result.controller.kind}]")
    return render(cell, track, out, fps=fps, speed=speed, max_frames=max_frames, dpi=dpi,
                  at=at)


__all__: Sequence[str] = ("AnimationInfo", "FORMATS", "Track", "animate_result", "animate_run",
                          "frame_times", "load_run", "render")
