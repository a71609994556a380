"""``coavoid summarize DIR``: the statistics of a campaign, as Markdown, JSON and figures.

:func:`summarize` writes ``summary.md``, ``summary.json`` and the figures.  Definitions
(``docs/campaigns.md``):

* a run is *simulated* when it has a status other than those of
  :data:`coavoid.campaign.store.NOT_SIMULATED` (``ok``, ``collision``, ``diverged``,
  ``timeout``, ``infeasible``, ``uncertified`` and ``stalled`` (each also counted on its
  own), ``joint_limit``, and any status a newer simulator adds); runs that do not apply
  to a controller, that the build refused, or that raised or lost their worker are
  counted apart and left out of every rate;
* rates are shares of the simulated runs: *collision* (any ``phi <= r``), *convergence*
  (``converged`` of ``docs/formats.md``), *deadlock* (:func:`coavoid.campaign.runner.classify`);
  each with its exact Clopper-Pearson 95 % interval, and the collision rate also with the
  exact one-sided 95 % upper bound (``1 - 0.05^(1/n)`` when no run collided);
* distributions of minimum distance and control energy are over the runs that finished
  ``ok`` or ``stalled`` (:data:`coavoid.sim.status.SOUND`: finished with the certificate
  held, at the goals or short of them); convergence time over the converged runs;
* paired comparisons take the runs of two controllers on the same scenario and sweep point
  that both finished ``ok`` or ``stalled``;
* a gain sweep's Pareto front is over its points (per controller), minimizing
  (-median minimum distance, median control energy, median convergence time), among the
  points without a collision.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from coavoid._version import __version__
from coavoid.campaign import store
from coavoid.campaign.stats import clopper_pearson, pareto_mask, upper_bound
from coavoid.control.options import GOAL_TOL
from coavoid.errors import InputError
from coavoid.output.files import write_json
from coavoid.output.format import format_value
from coavoid.sim.status import SOUND

__all__ = ["summarize"]

CONFIDENCE = 0.95
"""The confidence level of every interval and upper bound of the summary."""
#: Two paired values within this relative difference are a tie (the same trajectory).
TIE = 1e-9
_NEEDED = ("run_key", "scenario", "controller", "sweep_point", "n_arms", "swap_kind",
           "family", "goal_inside", "kv", "ka", "delta", "mu_eps", "status", "outcome", "collided",
           "converged", "min_distance", "control_energy", "convergence_time",
           "step_time_us", "wall_time_s", "engine")


class _Runs:
    """The columns of a campaign as numpy arrays (floats with NaN for missing values)."""

    def __init__(self, out: Path) -> None:
        table = store.read_runs(out, columns=_NEEDED)
        self.n = table.num_rows
        self.cols: dict[str, np.ndarray] = {}
        for name in _NEEDED:
            values = table.column(name).to_pylist()
            kind = dict(store.COLUMNS)[name]
            if kind == "float":
                self.cols[name] = np.array([math.nan if v is None else v for v in values],
                                           dtype=float)
            elif kind == "int":
                self.cols[name] = np.array([-1 if v is None else v for v in values],
                                           dtype=np.int64)
            elif kind == "bool":
                self.cols[name] = np.array([bool(v) for v in values], dtype=bool)
            else:
                self.cols[name] = np.array(["" if v is None else v for v in values],
                                           dtype=object)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.cols[name]


def _simulated(status: np.ndarray) -> np.ndarray:
    """Which rows are simulated runs, the runs every rate is a share of.

    Every status but those of :data:`coavoid.campaign.store.NOT_SIMULATED` (and a
    missing one): a status this version does not know is a simulated run that did not
    end ``ok``, so it counts in every rate and never as a convergence.
    """
    return ~np.isin(status, store.NOT_SIMULATED) & (status != "")


def _rate(k: int, n: int) -> dict[str, Any]:
    lo, hi = clopper_pearson(k, n, CONFIDENCE)
    return {"k": k, "n": n, "rate": k / n if n else None,
            "ci95": [lo, hi] if n else None}


def _quantiles(x: np.ndarray) -> dict[str, Any]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0}
    p = np.percentile(x, [5, 25, 50, 75, 95])
    return {"n": int(x.size), "min": float(x.min()), "p5": float(p[0]), "p25": float(p[1]),
            "median": float(p[2]), "p75": float(p[3]), "p95": float(p[4]),
            "max": float(x.max()), "mean": float(x.mean())}


def _sound(runs: _Runs) -> np.ndarray:
    """Which rows finished with the certificate held (:data:`~coavoid.sim.status.SOUND`).

    Their distances and energies count: ``ok`` runs and ``stalled`` ones (short of their
    goals), as before the ``stalled`` status existed (such a run was ``ok``).
    """
    return np.isin(runs["status"], SOUND)


def _controller_stats(runs: _Runs, sel: np.ndarray) -> dict[str, Any]:
    status, outcome = runs["status"][sel], runs["outcome"][sel]
    sim = _simulated(status)
    n = int(sim.sum())
    ok = sel & _sound(runs)
    conv = sel & (runs["outcome"] == "converged")
    k_col = int((outcome[sim] == "collision").sum())
    out: dict[str, Any] = {
        "rows": int(sel.sum()), "simulated": n,
        "not_applicable": int((status == "not applicable").sum()),
        "refused": int((status == "refused").sum()), "error": int((status == "error").sum()),
        "uncertified": int((status == "uncertified").sum()),
        "stalled": int((status == "stalled").sum()),
        "outcomes": {str(o): int((outcome == o).sum()) for o in sorted(set(outcome))},
        "collision": {**_rate(k_col, n),
                      "upper95": upper_bound(k_col, n, CONFIDENCE) if n else None},
        "convergence": _rate(int((outcome[sim] == "converged").sum()), n),
        "deadlock": _rate(int((outcome[sim] == "deadlock").sum()), n),
        "min_distance": _quantiles(runs["min_distance"][ok]),
        "control_energy": _quantiles(runs["control_energy"][ok]),
        "convergence_time": _quantiles(runs["convergence_time"][conv]),
        "step_time_us": _quantiles(runs["step_time_us"][ok]),
        "wall_time_s": _quantiles(runs["wall_time_s"][sel & _simulated(runs["status"])]),
        "engines": sorted({str(e) for e in runs["engine"][sel] if e}),
    }
    return out


def _strata(runs: _Runs, controllers: Sequence[str]) -> dict[str, Any]:
    groups: list[tuple[str, np.ndarray]] = []
    for kind in sorted({str(s) for s in runs["swap_kind"] if s}):
        groups.append((kind, runs["swap_kind"] == kind))
    for family in sorted({str(s) for s in runs["family"] if s}):
        groups.append((family, runs["family"] == family))
    groups.append(("goals inside R", runs["goal_inside"]))
    groups.append(("goals outside R", ~runs["goal_inside"]))
    for n in sorted({int(a) for a in runs["n_arms"] if a > 0}):
        groups.append((f"{n} arms", runs["n_arms"] == n))
    out: dict[str, Any] = {}
    sim = _simulated(runs["status"])
    for c in controllers:
        row = {}
        for label, mask in groups:
            sel = (runs["controller"] == c) & mask & sim
            n = int(sel.sum())
            row[label] = {"n": n,
                          "convergence": _rate(int((runs["outcome"][sel] == "converged").sum()),
                                               n),
                          "collision": _rate(int((runs["outcome"][sel] == "collision").sum()),
                                             n),
                          "deadlock": _rate(int((runs["outcome"][sel] == "deadlock").sum()),
                                            n)}
        out[c] = row
    return out


def _index(runs: _Runs, controller: str) -> dict[tuple[int, int], int]:
    rows = np.nonzero(runs["controller"] == controller)[0]
    return {(int(runs["scenario"][i]), int(runs["sweep_point"][i])): int(i) for i in rows}


def _paired(runs: _Runs, a: str, b: str) -> dict[str, Any]:
    ia, ib = _index(runs, a), _index(runs, b)
    common = [(ia[k], ib[k]) for k in sorted(set(ia) & set(ib))
              if runs["status"][ia[k]] in SOUND and runs["status"][ib[k]] in SOUND]
    out: dict[str, Any] = {"a": a, "b": b, "n": len(common)}
    for key, label in (("min_distance", "closer"), ("control_energy", "less_energy")):
        va = np.array([runs[key][i] for i, _ in common])
        vb = np.array([runs[key][j] for _, j in common])
        fin = np.isfinite(va) & np.isfinite(vb)
        va, vb = va[fin], vb[fin]
        tie = np.abs(va - vb) <= TIE * np.maximum(np.abs(va), np.abs(vb))
        out[label] = _rate(int(np.sum((va < vb) & ~tie)), int(fin.sum()))
        out[label]["ties"] = int(tie.sum())
        ratio = va / vb if va.size else np.zeros(0)
        ratio = ratio[np.isfinite(ratio)]
        out[f"{key}_ratio_median"] = float(np.median(ratio)) if ratio.size else None
    return out


def _perturbation(runs: _Runs, without: str = "cooperative-noperturb"
                  ) -> dict[str, Any] | None:
    """Count the deadlocks of the cooperative law without the perturbation (or the detours).

    Also what the law with it did on the same scenarios.

    Args:
        runs: The campaign's runs.
        without: The controller without it: ``cooperative-noperturb`` (no perturbation,
            no detours) or ``cooperative-nodetour`` (no detour supervisor).

    Returns:
        The counts, or ``None`` when the campaign did not run both controllers.
    """
    names = set(runs["controller"])
    if not {"cooperative", without} <= names:
        return None
    ia, ib = _index(runs, "cooperative"), _index(runs, without)
    keys = sorted(set(ia) & set(ib))
    stuck = [k for k in keys if runs["outcome"][ib[k]] == "deadlock"]
    after = {str(o): 0 for o in ("converged", "deadlock", "unsettled", "collision")}
    for k in stuck:
        o = str(runs["outcome"][ia[k]])
        after[o] = after.get(o, 0) + 1
    return {"pairs": len(keys), "deadlocks_without": len(stuck), "with_perturbation": after,
            "escaped": _rate(after.get("converged", 0), len(stuck))}


def _or(value: float | None, default: float) -> float:
    return default if value is None else float(value)


def _sweep(runs: _Runs, meta: dict[str, Any]) -> dict[str, Any] | None:
    spec = meta.get("spec", {})
    if "sweep" not in spec:
        return None
    names = [k for k in ("ka", "delta", "kv", "mu_eps") if k in spec["sweep"]]
    out: dict[str, Any] = {"mode": spec["sweep"].get("mode", "grid"), "params": names,
                           "controllers": {}}
    sim = _simulated(runs["status"])
    for c in sorted(set(runs["controller"]), key=str):
        points: list[dict[str, Any]] = []
        for p in sorted({int(x) for x in runs["sweep_point"][runs["controller"] == c]}):
            sel = (runs["controller"] == c) & (runs["sweep_point"] == p)
            s = sel & sim
            ok = sel & _sound(runs)
            conv = sel & (runs["outcome"] == "converged")
            first = int(np.nonzero(sel)[0][0])
            n = int(s.sum())
            md, en, ct = (runs["min_distance"][ok], runs["control_energy"][ok],
                          runs["convergence_time"][conv])
            points.append({
                "point": p, "gains": {k: float(runs[k][first]) for k in names},
                "n": n, "collisions": int((runs["outcome"][s] == "collision").sum()),
                "convergence": _rate(int((runs["outcome"][s] == "converged").sum()), n),
                "min_distance_median": float(np.median(md)) if md.size else None,
                "min_distance_p5": float(np.percentile(md, 5)) if md.size else None,
                "energy_median": float(np.median(en)) if en.size else None,
                "convergence_time_median": float(np.median(ct)) if ct.size else None,
            })
        obj = np.array([[-_or(q["min_distance_median"], math.nan),
                         _or(q["energy_median"], math.nan),
                         _or(q["convergence_time_median"], math.inf)] for q in points],
                       dtype=np.float64).reshape(len(points), 3)
        safe = np.array([q["collisions"] == 0 for q in points])
        obj[~safe] = math.nan
        front = pareto_mask(obj) if len(points) else np.zeros(0, bool)
        front2 = pareto_mask(obj[:, :2]) if len(points) else np.zeros(0, bool)
        for q, f, f2 in zip(points, front, front2, strict=True):
            q["pareto"] = bool(f)
            q["pareto_distance_energy"] = bool(f2)
        out["controllers"][c] = points
    return out


# --------------------------------------------------------------------------- figures


def _colors(controllers: Sequence[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {c: cmap(i % 10) for i, c in enumerate(controllers)}


def _rates_figure(stats: dict[str, Any], controllers: Sequence[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(max(7.0, 1.4 * len(controllers) + 2), 4))
    metrics = (("collision", "collision"), ("convergence", "convergence"),
               ("deadlock", "deadlock"))
    width = 0.8 / len(metrics)
    x = np.arange(len(controllers))
    for m, (key, label) in enumerate(metrics):
        rates: list[float] = []
        err: list[list[float]] = [[], []]
        for c in controllers:
            r = stats[c][key]
            rate = r["rate"] if r["rate"] is not None else math.nan
            rates.append(100 * rate)
            lo, hi = r["ci95"] if r["ci95"] else (math.nan, math.nan)
            err[0].append(100 * (rate - lo))
            err[1].append(100 * (hi - rate))
        ax.bar(x + (m - 1) * width, rates, width, yerr=err, capsize=3, label=label)
    ax.set_xticks(x, controllers, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("share of simulated runs [%]")
    ax.set_title("rates with exact 95 % (Clopper-Pearson) intervals", fontsize=9)
    ax.set_ylim(0, 105)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _ecdf(runs: _Runs, controllers: Sequence[str], key: str, mask: np.ndarray,
          xlabel: str, path: Path, *, log: bool = False, line: float | None = None
          ) -> Path:
    """Draw empirical distribution functions, one step line per controller.

    They are normalized, so controllers with different run counts compare directly.
    """
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = _colors(controllers)
    styles = ("-", "--", "-.", ":")
    shown = []
    for n, c in enumerate(controllers):
        v = runs[key][mask & (runs["controller"] == c)]
        v = np.sort(v[np.isfinite(v) & ((v > 0) if log else True)])
        if not v.size:
            continue
        shown.append(v)
        y = np.arange(1, v.size + 1) / v.size
        ax.step(np.concatenate([[v[0]], v]), np.concatenate([[0.0], y]), where="post",
                color=colors[c], ls=styles[n % len(styles)], lw=1.6,
                label=f"{c} (n = {v.size})")
    if shown:
        allv = np.concatenate(shown)
        hi = float(np.percentile(allv, 99))
        lo = float(allv.min())
        if hi > lo:
            ax.set_xlim(lo / 1.1 if log else lo - 0.02 * (hi - lo), hi * 1.1 if log
                        else hi + 0.02 * (hi - lo))
    if log:
        ax.set_xscale("log")
    if line is not None:
        ax.axvline(line, color="k", ls="--", lw=1, label="r")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("share of runs at or below")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _boxes(runs: _Runs, controllers: Sequence[str], path: Path) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    ok = _sound(runs)
    panels = (("min_distance", ok, "minimum distance [m]", False),
              ("control_energy", ok, "control energy [N² m² s]", True),
              ("convergence_time", runs["outcome"] == "converged", "convergence time [s]",
               False))
    for ax, (key, mask, label, log) in zip(axes, panels, strict=True):
        data, labels = [], []
        for c in controllers:
            v = runs[key][mask & (runs["controller"] == c)]
            v = v[np.isfinite(v) & ((v > 0) if log else True)]
            if v.size:
                data.append(v)
                labels.append(c)
        if data:
            ax.boxplot(data, whis=(5, 95), showfliers=False)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right",
                          fontsize=7)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("box: quartiles, whiskers: 5-95 %", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _pareto_figure(sweep: dict[str, Any], path: Path) -> Path:
    ctrls = list(sweep["controllers"])
    fig, axes = plt.subplots(1, len(ctrls), figsize=(6.5 * len(ctrls), 4.8), squeeze=False)
    for ax, c in zip(axes[0], ctrls, strict=True):
        pts = [q for q in sweep["controllers"][c] if q["energy_median"] is not None
               and q["min_distance_median"] is not None]
        if not pts:
            continue
        e = np.array([q["energy_median"] for q in pts])
        d = np.array([q["min_distance_median"] for q in pts])
        t = np.array([q["convergence_time_median"] if q["convergence_time_median"] is not None
                      else math.nan for q in pts])
        front = np.array([q["pareto"] for q in pts])
        unsafe = np.array([q["collisions"] > 0 for q in pts])
        sc = ax.scatter(e, d, c=t, cmap="viridis", s=40, zorder=3)
        fig.colorbar(sc, ax=ax, label="median convergence time [s]")
        ax.scatter(e[front], d[front], s=130, facecolors="none", edgecolors="r", lw=1.5,
                   zorder=4, label="Pareto-optimal (3 objectives)")
        if unsafe.any():
            ax.scatter(e[unsafe], d[unsafe], marker="x", color="k", s=60, zorder=5,
                       label="a collision")
        # the 2-D front: more clearance for less energy
        order = np.argsort(e)
        best, fx, fy = -math.inf, [], []
        for i in order:
            if not unsafe[i] and d[i] > best:
                best = d[i]
                fx.append(e[i])
                fy.append(d[i])
        ax.step(fx, fy, where="post", color="r", lw=1, alpha=0.6,
                label="front: energy vs distance")
        ax.set_xscale("log")
        ax.set_xlabel("median control energy [N² m² s]")
        ax.set_ylabel("median minimum distance [m]")
        ax.set_title(f"gain sweep: {c}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- report


def _pct(r: dict[str, Any], upper: bool = False) -> str:
    if not r["n"]:
        return "–"
    lo, hi = r["ci95"]
    text = f"{100 * r['rate']:.2f} % [{100 * lo:.2f}, {100 * hi:.2f}]"
    if upper and r.get("upper95") is not None:
        text += f" (≤ {100 * r['upper95']:.3g} %)"
    return text


def _num(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format_value(x, digits)


def _throughput(meta: dict[str, Any]) -> dict[str, Any]:
    sessions = meta.get("sessions", [])
    runs = sum(s.get("new_runs", 0) for s in sessions)
    seconds = sum(s.get("seconds", 0.0) for s in sessions)
    return {"sessions": len(sessions), "runs": runs, "seconds": round(seconds, 1),
            "runs_per_second": runs / seconds if seconds > 0 else None,
            "backends": sorted({s.get("backend", "") for s in sessions}),
            "workers": sorted({s.get("workers", 0) for s in sessions})}


def summarize(out: Path, report_dir: Path | None = None) -> Path:
    """Write the statistics of a campaign directory and return the report's path.

    The files are ``summary.md``, ``summary.json`` and the figures (``rates.png``,
    ``min_distance.png``, ``energy.png``, ``convergence_time.png``,
    ``distributions.png``, and ``sweep_pareto.png`` for a gain sweep); the definitions
    are in the module docstring.

    Args:
        out: The campaign directory.
        report_dir: Where to write the files (default ``out``), created if needed.

    Returns:
        The path of ``summary.md``.

    Raises:
        InputError: If ``out`` is not a campaign directory (no ``campaign.json``), the
            description cannot be read, or the campaign has no runs yet.
    """
    out = Path(out)
    meta = store.read_meta(out)
    if meta is None:
        raise InputError(f"{out}: not a campaign directory (no {store.META}); run "
                         "`coavoid campaign SPEC --out DIR` first")
    runs = _Runs(out)
    if runs.n == 0:
        raise InputError(f"{out}: the campaign has no runs yet")
    rep = Path(report_dir) if report_dir is not None else out
    rep.mkdir(parents=True, exist_ok=True)
    spec = meta.get("spec", {})
    listed = list(spec.get("campaign", {}).get("controllers", []))
    present = {str(c) for c in runs["controller"]}
    controllers = [c for c in listed if c in present] + sorted(present - set(listed))
    per = {c: _controller_stats(runs, runs["controller"] == c) for c in controllers}
    strata = _strata(runs, controllers)
    paired = [_paired(runs, "cooperative", c) for c in controllers
              if c != "cooperative" and "cooperative" in present]
    perturb = _perturbation(runs)
    detours = _perturbation(runs, "cooperative-nodetour")
    sweep = _sweep(runs, meta)
    thr = _throughput(meta)
    r = spec.get("safety", {}).get("r")

    figs = {"rates": _rates_figure(per, controllers, rep / "rates.png"),
            "min_distance": _ecdf(runs, controllers, "min_distance",
                                       _sound(runs), "minimum distance [m]",
                                       rep / "min_distance.png", line=r),
            "energy": _ecdf(runs, controllers, "control_energy", _sound(runs),
                                 "control energy [N² m² s]", rep / "energy.png", log=True),
            "convergence_time": _ecdf(runs, controllers, "convergence_time",
                                      runs["outcome"] == "converged", "convergence time [s]",
                                      rep / "convergence_time.png"),
            "boxes": _boxes(runs, controllers, rep / "distributions.png")}
    if sweep is not None:
        figs["pareto"] = _pareto_figure(sweep, rep / "sweep_pareto.png")

    camp = spec.get("campaign", {})
    summary = {"coavoid": __version__, "campaign": camp.get("name"),
               "identity": meta.get("identity"), "seed": camp.get("seed"),
               "n_scenarios": camp.get("n_scenarios"), "rows": runs.n,
               "controllers": per, "strata": strata, "paired": paired,
               "perturbation": perturb, "detours": detours, "sweep": sweep, "throughput": thr,
               "confidence": CONFIDENCE,
               "figures": {k: p.name for k, p in figs.items()}}
    write_json(_finite(summary), rep / "summary.json")
    (rep / "summary.md").write_text(_markdown(summary, meta, controllers))
    return rep / "summary.md"


def _goal_tol(meta: dict[str, Any]) -> float:
    """The campaign's goal tolerance [rad]: its ``[controller] goal_tol`` (every run's)."""
    return float(meta.get("spec", {}).get("controller", {}).get("goal_tol", GOAL_TOL))


def _finite(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _spec_argument(source: str) -> str:
    """How to name the spec on the command line: a built-in's name, else the file."""
    from coavoid.campaign.spec import builtin_campaigns

    if not source:
        return "SPEC.toml"
    path = Path(source)
    for name, builtin in builtin_campaigns().items():
        if path.resolve() == builtin.resolve():
            return name
    return str(path)


def _markdown(s: dict[str, Any], meta: dict[str, Any], controllers: Sequence[str]) -> str:
    spec = meta.get("spec", {})
    camp = spec.get("campaign", {})
    thr = s["throughput"]
    source = _spec_argument(meta.get("source", ""))
    lines = [f"# Campaign {camp.get('name')}", ""]
    if camp.get("description"):
        lines += [str(camp["description"]), ""]
    lines += [f"Seed {camp.get('seed')}, {camp.get('n_scenarios')} scenarios, "
              f"{s['rows']} runs (rows), controllers {', '.join(controllers)}; "
              f"{camp.get('duration')} s per run at dt = {camp.get('dt')} s "
              f"({camp.get('integrator')}). Spec identity `{meta.get('identity')}`, "
              f"summarized by coavoid {__version__}.", "",
              "Reproduce (the spec is also copied to `DIR/campaign.toml`):", "", "```sh",
              f"coavoid campaign {source} --out DIR   # resumable; --scheduler ADDRESS for Dask",
              "coavoid summarize DIR", "```", ""]
    if thr["runs"]:
        lines += [f"Throughput: {thr['runs']} runs in {thr['seconds']:.0f} s of wall time "
                  f"over {thr['sessions']} session(s) = **{thr['runs_per_second']:.3g} "
                  f"runs/s** ({'; '.join(thr['backends'])}).", ""]
    lines += ["## Rates", "",
              "Shares of the simulated runs, with exact Clopper-Pearson 95 % intervals; "
              "for collisions also the exact one-sided 95 % upper bound (≤).", "",
              "| controller | simulated | collision | convergence | deadlock | other |",
              "|---|---|---|---|---|---|"]
    for c in controllers:
        p = s["controllers"][c]
        other = {k: v for k, v in p["outcomes"].items()
                 if k not in ("converged", "collision", "deadlock")}
        lines.append(f"| {c} | {p['simulated']} | {_pct(p['collision'], upper=True)} | "
                     f"{_pct(p['convergence'])} | {_pct(p['deadlock'])} | "
                     + (", ".join(f"{k} {v}" for k, v in sorted(other.items())) or "–")
                     + " |")
    lines += ["", "![rates](rates.png)", ""]
    if s["perturbation"] is not None:
        pt = s["perturbation"]
        w = pt["with_perturbation"]
        text = (f"Without the perturbation (`cooperative-noperturb`) "
                f"{pt['deadlocks_without']} of {pt['pairs']} runs end in a deadlock.")
        if pt["deadlocks_without"]:
            text += (" On those scenarios the law with the perturbation (`cooperative`) "
                     "ended " + ", ".join(f"{k} {v}" for k, v in w.items() if v)
                     + f": it escaped {_pct(pt['escaped'])} of the deadlocks.")
        lines += ["## Deadlocks with and without the perturbation", "", text, ""]
    if s["detours"] is not None:
        pt = s["detours"]
        text = (f"Without the detour supervisor (`cooperative-nodetour`) "
                f"{pt['deadlocks_without']} of {pt['pairs']} runs end in a deadlock.")
        if pt["deadlocks_without"]:
            text += (" On those scenarios the law with it (`cooperative`) ended "
                     + ", ".join(f"{k} {v}" for k, v in pt["with_perturbation"].items() if v)
                     + f": the detours ended {_pct(pt['escaped'])} of the deadlocks.")
        lines += ["## Deadlocks with and without the detour supervisor", "", text, ""]
    lines += ["## Distributions", "",
              "Minimum distance and control energy over the runs that finished `ok` or "
              "`stalled`, convergence time over the converged runs: median [5 %, 95 %].", "",
              "| controller | min distance [m] | control energy | convergence time [s] "
              "| step [µs] | run wall time [s] |", "|---|---|---|---|---|---|"]

    def q(d: dict[str, Any]) -> str:
        if not d.get("n"):
            return "–"
        return f"{_num(d['median'])} [{_num(d['p5'])}, {_num(d['p95'])}]"

    for c in controllers:
        p = s["controllers"][c]
        lines.append(f"| {c} | {q(p['min_distance'])} | {q(p['control_energy'])} | "
                     f"{q(p['convergence_time'])} | {_num(p['step_time_us'].get('median'))} "
                     f"| {_num(p['wall_time_s'].get('mean'))} |")
    lines += ["", "![distributions](distributions.png)", "",
              "Empirical distribution functions:", "",
              "![minimum distance](min_distance.png)", "", "![energy](energy.png)", "",
              "![convergence time](convergence_time.png)", "",
              "## By scenario kind", "", "Convergence rate [%] (simulated runs) per stratum.",
              ""]
    labels = list(next(iter(s["strata"].values())).keys()) if s["strata"] else []
    lines += ["| controller | " + " | ".join(labels) + " |",
              "|---|" + "---|" * len(labels)]
    for c in controllers:
        cells = []
        for lab in labels:
            r = s["strata"][c][lab]["convergence"]
            cells.append(f"{100 * r['rate']:.1f} (n = {r['n']})" if r["n"] else "–")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines.append("")
    if s["paired"]:
        lines += ["## Paired comparisons (claims 3 and 4)", "",
                  "Same scenario and sweep point, both runs `ok` or `stalled`: the share of "
                  "pairs where "
                  "`cooperative` passes strictly closer (smaller minimum distance: less "
                  "conservative, claim 3) and uses strictly less control energy over the "
                  "whole run, start-up transient included (claim 4; the reproduction "
                  "compares after it), "
                  "with 95 % intervals; *ties* are pairs with equal values (relative "
                  "difference ≤ 1e-9: the avoidance never acted differently); the median "
                  "ratio cooperative / other.", "",
                  "| against | pairs | closer | ties | distance ratio | less energy | ties "
                  "| energy ratio |", "|---|---|---|---|---|---|---|---|"]
        for p in s["paired"]:
            lines.append(f"| {p['b']} | {p['n']} | {_pct(p['closer'])} | "
                         f"{p['closer'].get('ties', 0)} | "
                         f"{_num(p['min_distance_ratio_median'])} | {_pct(p['less_energy'])}"
                         f" | {p['less_energy'].get('ties', 0)} | "
                         f"{_num(p['control_energy_ratio_median'])} |")
        lines.append("")
    if s["sweep"] is not None:
        sw = s["sweep"]
        lines += ["## Gain sweep", "",
                  f"{sw['mode']} over {', '.join(sw['params'])}. Pareto-optimal points "
                  "(★) minimize (−median minimum distance, median energy, median "
                  "convergence time) among the points without a collision; ☆ marks the "
                  "front of the first two alone (more clearance for less energy), the red "
                  "line of the plot.", "",
                  "![pareto](sweep_pareto.png)", ""]
        for c, pts in sw["controllers"].items():
            lines += [f"### {c}", "",
                      "| point | " + " | ".join(sw["params"]) + " | n | collisions | "
                      "convergence | min distance median (p5) [m] | energy median | "
                      "convergence time median [s] | Pareto |",
                      "|---|" + "---|" * (len(sw["params"]) + 7)]
            for p in sorted(pts, key=lambda p: (not p["pareto_distance_energy"],
                                                not p["pareto"],
                                                p["energy_median"] or math.inf)):
                lines.append(
                    f"| {p['point']} | " + " | ".join(_num(p["gains"][k]) for k in sw["params"])
                    + f" | {p['n']} | {p['collisions']} | {_pct(p['convergence'])} | "
                    f"{_num(p['min_distance_median'])} ({_num(p['min_distance_p5'])}) | "
                    f"{_num(p['energy_median'])} | {_num(p['convergence_time_median'])} | "
                    f"{'★' if p['pareto'] else ''}"
                    f"{' ☆' if p['pareto_distance_energy'] else ''} |")
            lines.append("")
    lines += ["## Definitions", "",
              "- *simulated*: the run finished with a status (ok, collision, diverged, timeout, "
              "infeasible, uncertified, stalled, ...; uncertified: its V rose beyond the "
              "integration tolerance; stalled: it ended above goal_tol with no 5 % progress "
              "over the last second; both are classified by what they reached); not "
              "applicable, refused and error rows (an exception, or a worker process that "
              "died) are left out of the rates.",
              "- *collision*: some pair reached φ ≤ r. *convergence*: `converged` of "
              f"docs/formats.md (‖q − q_goal‖ ≤ goal_tol = {_goal_tol(meta):g} rad reached "
              "and kept to the end).",
              "- *deadlock*: finished (`ok` or `stalled`) without collision or convergence, "
              "still ≥ 0.05 rad from the goal, and moved < 0.01 rad over the last second. "
              "*unsettled*: any other finished run that did not converge.",
              "- Intervals: exact binomial (Clopper–Pearson) at 95 %; runs of one "
              "controller are independent draws of the generator, runs of two controllers "
              "on one scenario are paired.", ""]
    return "\n".join(lines)
