"""Figures of runs (matplotlib, Agg backend; nothing is shown on screen)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from coavoid.output.series import thin, thin_indices
from coavoid.sim.metrics import end_effector_paths
from coavoid.sim.simulate import SimulationResult

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
STYLES = {"cooperative": "-", "distance-only": "--", "apf": ":", "none": "-."}


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def joint_angles(res: SimulationResult, path: Path, title: str = "Joint angles") -> Path:
    """Plot the joint angles over time with the goals dashed (paper Figure 2).

    Args:
        res: The run to draw.
        path: The PNG file to write.
        title: Title of the figure.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    cell = res.cell
    goal = res.controller.q_goal
    col = 0
    for arm, sl in zip(cell.arms, cell.slices, strict=True):
        for j in range(sl.start, sl.stop):
            c = COLORS[col % len(COLORS)]
            ax.plot(*thin(res.t, res.q[:, j]), color=c,
                    label=f"{arm.name} q{j - sl.start + 1}")
            ax.axhline(goal[j], color=c, ls="--", lw=0.8)
            col += 1
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint angle [rad]")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def end_effector_paths_plot(res: SimulationResult, path: Path, title: str) -> Path:
    """Plot the end-effector paths in the plane (paper Figures 3 and 4).

    With start (o) and goal (x), the arms at t = 0 (solid) and at the end (dotted), and
    circles of diameter ``r`` around the end effectors at the closest approach.

    Args:
        res: The run to draw.
        path: The PNG file to write.
        title: Title of the figure.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    paths = end_effector_paths(res)
    cell = res.cell
    goal = res.controller.q_goal
    for a, (arm, sl) in enumerate(zip(cell.arms, cell.slices, strict=True)):
        c = COLORS[a % len(COLORS)]
        keep = thin_indices(paths[:, a, 0], paths[:, a, 1])
        ax.plot(paths[keep, a, 0], paths[keep, a, 1], color=c, label=arm.name)
        ax.plot(*paths[0, a, :2], "o", color=c)
        gp = arm.end_effector(goal[sl])[0]
        ax.plot(gp[0], gp[1], "x", color=c, ms=9)
        pts = arm.joint_positions(res.q[0, sl])
        ax.plot(pts[:, 0], pts[:, 1], color=c, alpha=0.35, lw=3)
        pts = arm.joint_positions(res.q[-1, sl])
        ax.plot(pts[:, 0], pts[:, 1], color=c, alpha=0.35, lw=3, ls=":")
    if cell.n_pairs and res.phi.size:
        k = int(np.argmin(res.phi.min(axis=1)))
        for a in range(cell.n_arms):
            circ = plt.Circle(tuple(paths[k, a, :2]), cell.r[0] / 2, color="k", fill=False,
                              lw=0.7)
            ax.add_patch(circ)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def distance_comparison(
    runs: Mapping[str, SimulationResult], path: Path, title: str = "End-effector distance",
    t_max: float | None = None,
) -> Path:
    """Plot the pair distance over time for several controllers, with r and R (paper Figure 5).

    Args:
        runs: The runs by controller name (the name picks the line style).
        path: The PNG file to write.
        title: Title of the figure.
        t_max: Right end of the time axis [s]; ``None``: the whole run.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    r = R = None
    for i, (name, res) in enumerate(runs.items()):
        for k in range(res.cell.n_pairs):
            label = name if res.cell.n_pairs == 1 else f"{name} {res.cell.pair_names()[k]}"
            ax.plot(*thin(res.t, res.phi[:, k]), STYLES.get(name, "-"),
                    color=COLORS[i % len(COLORS)], label=label)
        r, R = float(res.cell.r.min()), float(res.cell.R.max())
    if r is not None and R is not None:
        ax.axhline(r, color="red", lw=1.0, label=f"r = {r:g} m")
        ax.axhline(R, color="gray", lw=0.8, ls="--", label=f"R = {R:g} m")
    if t_max is not None:
        ax.set_xlim(0, t_max)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("phi [m]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def relative_velocity(res: SimulationResult, path: Path, t_max: float | None = None) -> Path:
    """Plot the rate of the pair distance and the end-effector speeds (paper Figure 6).

    Args:
        res: The run to draw.
        path: The PNG file to write.
        t_max: Right end of the time axis [s]; ``None``: the whole run.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    paths = end_effector_paths(res)
    if res.t.size > 1:
        vel = np.gradient(paths, res.t, axis=0)
        for a, arm in enumerate(res.cell.arms):
            ax.plot(*thin(res.t, np.linalg.norm(vel[:, a], axis=1)), color=COLORS[a % len(COLORS)],
                    label=f"|v| {arm.name}")
    for k, name in enumerate(res.cell.pair_names()):
        ax.plot(*thin(res.t, res.phidot[:, k]), color="k", lw=1.0, label=f"phidot {name}")
    ax.axhline(0.0, color="gray", lw=0.5)
    if t_max is not None:
        ax.set_xlim(0, t_max)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("speed, distance rate [m/s]")
    ax.set_title("End-effector speeds and relative velocity")
    ax.legend(fontsize=8)
    return _save(fig, path)


def lyapunov(runs: Mapping[str, SimulationResult], path: Path) -> Path:
    """Plot V(t) on a log scale for one or several runs.

    Args:
        runs: The runs by name (the name picks the line style).
        path: The PNG file to write.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for i, (name, res) in enumerate(runs.items()):
        v = np.where(res.V > 0, res.V, np.nan)
        ax.semilogy(*thin(res.t, v), STYLES.get(name, "-"), color=COLORS[i % len(COLORS)],
                    label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V")
    ax.set_title("Lyapunov function V(t) (never increases)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def weight(res: SimulationResult, path: Path, t_max: float | None = None) -> Path:
    """Plot the relative-velocity weight W(t) against delta, and |u_a|.

    Args:
        res: The run to draw.
        path: The PNG file to write.
        t_max: Right end of the time axis [s]; ``None``: the whole run.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    for k, name in enumerate(res.cell.pair_names()):
        ax.plot(*thin(res.t, res.W[:, k]), label=f"W {name}")
        ax.axhline(res.cell.delta[k], color="gray", ls="--", lw=0.8, label="delta")
    ax2 = ax.twinx()
    ax2.plot(*thin(res.t, np.linalg.norm(res.u_a, axis=1)), color="tab:red", lw=0.8, alpha=0.7)
    ax2.set_ylabel("|u_a| [N m]", color="tab:red")
    if t_max is not None:
        ax.set_xlim(0, t_max)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("W [m/s]")
    ax.set_title("Avoidance weight W(t) and avoidance torque")
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


def step_study(rows: Sequence[Mapping[str, object]], path: Path) -> Path:
    """Plot the minimum distance against the RK4 step (log x axis).

    Only rows with ``integrator == "rk4"``, ``status == "ok"`` and a ``min_distance``
    are drawn, one line per controller.

    Args:
        rows: Rows of the step-size study with the keys ``controller``, ``dt`` [s],
            ``integrator``, ``status`` and ``min_distance`` [m].
        path: The PNG file to write.

    Returns:
        ``path``, written.
    """
    fig, ax = plt.subplots(figsize=(5.6, 3.6))
    for ctrl in sorted({str(r["controller"]) for r in rows}):
        pts = [(float(r["dt"]), r["min_distance"]) for r in rows  # type: ignore[arg-type]
               if r["controller"] == ctrl and r["integrator"] == "rk4"
               and r["status"] == "ok" and r["min_distance"] is not None]
        if pts:
            xs, ys = zip(*sorted(pts), strict=True)
            ax.semilogx(xs, ys, "o-" if ctrl == "cooperative" else "s--", label=ctrl)
    ax.set_xlabel("RK4 step [s]")
    ax.set_ylabel("min distance [m]")
    ax.set_title("Step-size study (runs that finished)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _is_spatial(res: SimulationResult) -> bool:
    return any(not a.planar for a in res.cell.arms)


def capsule_snapshots(res: SimulationResult, path: Path, times: Sequence[float] | None = None,
                      title: str = "Arms and their capsules") -> Path:
    """Plot the arms' capsules and skeletons at a few times, in 3-D; one panel per time.

    Capsules are segments drawn with a width that grows with the radius.

    Args:
        res: The run to draw.
        path: The PNG file to write.
        times: The times to draw [s] (the nearest samples); ``None``: the start, the
            closest approach and the end.
        title: Title of the figure.

    Returns:
        ``path``, written.
    """
    cell = res.cell
    if times is None:
        k_min = int(np.argmin(res.phi.min(axis=1))) if cell.n_pairs else 0
        times = [float(res.t[0]), float(res.t[k_min]), float(res.t[-1])]
    fig = plt.figure(figsize=(4.2 * len(times), 4.2))
    for i, t in enumerate(times):
        k = int(np.argmin(np.abs(res.t - t)))
        ax = fig.add_subplot(1, len(times), i + 1, projection="3d")
        p0, p1, rad, _, _ = cell.primitives(res.q[k])
        for a, (arm, sl) in enumerate(zip(cell.arms, cell.slices, strict=True)):
            c = COLORS[a % len(COLORS)]
            pts = arm.joint_positions(res.q[k, sl])
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=c, lw=1, alpha=0.6)
            i0 = int(cell._prim0[a])
            for j in range(i0 + 1, int(cell._prim0[a + 1])):
                ax.plot([p0[j, 0], p1[j, 0]], [p0[j, 1], p1[j, 1]], [p0[j, 2], p1[j, 2]],
                        color=c, lw=max(1.0, 120 * rad[j]), alpha=0.45, solid_capstyle="round")
        if cell.n_pairs:
            kk = int(np.argmin(res.phi[k]))
            ax.set_title(f"t = {res.t[k]:.2f} s, min phi = {res.phi[k, kk]:.3f} m", fontsize=9)
        ax.set_box_aspect((1, 1, 0.7))
    fig.suptitle(title)
    return _save(fig, path)


def end_effector_paths_3d(res: SimulationResult, path: Path, title: str) -> Path:
    """Plot the end-effector paths in 3-D with start (o) and end (x).

    Args:
        res: The run to draw.
        path: The PNG file to write.
        title: Title of the figure.

    Returns:
        ``path``, written.
    """
    fig = plt.figure(figsize=(5.4, 4.8))
    ax = fig.add_subplot(111, projection="3d")
    paths = end_effector_paths(res)
    for a, label in enumerate(res.cell.labels):
        c = COLORS[a % len(COLORS)]
        keep = thin_indices(paths[:, a])
        ax.plot(paths[keep, a, 0], paths[keep, a, 1], paths[keep, a, 2], color=c,
                label=label)
        ax.scatter(*paths[0, a], color=c, marker="o")
        ax.scatter(*paths[-1, a], color=c, marker="x")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def arm_pair_distances(res: SimulationResult, path: Path, title: str = "Distances") -> Path:
    """Plot, for every pair of arms, the smallest distance over its link pairs, with r and R.

    Args:
        res: The run to draw.
        path: The PNG file to write.
        title: Title of the figure.

    Returns:
        ``path``, written.
    """
    cell = res.cell
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    groups: dict[tuple[int, int], list[int]] = {}
    for k, p in enumerate(cell.pairs):
        groups.setdefault((p.arm_i, p.arm_j), []).append(k)
    for g, ((i, j), ks) in enumerate(groups.items()):
        label = (f"{cell.labels[i]} self" if i == j else f"{cell.labels[i]}-{cell.labels[j]}")
        ax.plot(*thin(res.t, res.phi[:, ks].min(axis=1)), color=COLORS[g % len(COLORS)],
                label=label)
    ax.axhline(float(cell.r.min()), color="red", lw=1.0, label=f"r = {cell.r.min():g} m")
    ax.axhline(float(cell.R.max()), color="gray", lw=0.8, ls="--", label=f"R = {cell.R.max():g} m")
    ax.set_ylim(bottom=0.0, top=max(3 * float(cell.R.max()), 0.1))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min phi over link pairs [m]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def run_figures(res: SimulationResult, out: Path, label: str = "") -> list[Path]:
    """Write the standard figure set of one run into ``out``.

    Planar cells: joint angles, end-effector paths, V(t), and with pairs the distance
    and the weight W.  Spatial cells: joint angles, 3-D paths, V(t), and with pairs the
    per-arm-pair distances and capsule snapshots.

    Args:
        res: The run to draw.
        out: Directory of the figures (created if missing).
        label: Name in the titles; empty: the controller's kind.

    Returns:
        The PNG files written.
    """
    out.mkdir(parents=True, exist_ok=True)
    name = res.controller.kind
    if _is_spatial(res):
        files = [joint_angles(res, out / "joint_angles.png", f"Joint angles ({label or name})"),
                 end_effector_paths_3d(res, out / "paths.png",
                                       f"End-effector paths ({label or name})"),
                 lyapunov({name: res}, out / "lyapunov.png")]
        if res.cell.n_pairs:
            files.append(arm_pair_distances(res, out / "distance.png"))
            files.append(capsule_snapshots(res, out / "snapshots.png"))
        return files
    files = [
        joint_angles(res, out / "joint_angles.png", f"Joint angles ({label or name})"),
        end_effector_paths_plot(res, out / "paths.png", f"End-effector paths ({label or name})"),
        lyapunov({name: res}, out / "lyapunov.png"),
    ]
    if res.cell.n_pairs:
        files.append(distance_comparison({name: res}, out / "distance.png"))
        files.append(weight(res, out / "weight.png"))
    return files
