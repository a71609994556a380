"""Randomized planar swaps with drawn torque limits: collisions of the bounded law and the others.

``coavoid robustness --bounded-campaign N`` (``docs/mujoco.md``, The bounded law's torque
threshold).  Scenario ``i`` is the ``swaps-10k`` campaign's scenario ``i`` (its seeded
generator: planar swaps of 2 to 4 arms, mirror swaps among them, the campaign's paper
gains) with one effort limit ``τ̄_i`` on every joint, drawn log-uniformly from
:data:`LIMIT_RANGE` by a seed of its own.  Each runs for :data:`DURATION` on MuJoCo with
its actuators saturated at ``τ̄_i`` under the four controllers of
:mod:`coavoid.scenarios.limit_variants` (the bounded law with auto gains, the paper's law clipped
by the actuators, the same with auto gains, ``cbf-qp`` with the limits as constraints).
Per controller: the collisions (a MuJoCo contact or ``φ <= r``) with their exact 95 %
upper bound (Clopper–Pearson), and for the bounded law how often the theorem covered the
run.  Runs that collide or stop early are counted as they are; none is dropped.
"""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from coavoid.campaign.stats import upper_bound
from coavoid.errors import CoavoidError, InputError

__all__ = ["DURATION", "LIMIT_RANGE", "PROGRESS_LOG", "reproduce_bounded_campaign"]

LIMIT_RANGE = (10.0, 300.0)
"""The range [N m] the limits are drawn from, log-uniformly."""
DURATION = 10.0
"""Simulated time of a run [s]: the swaps' closest approaches, not always convergence."""
CAMPAIGN = "swaps-10k"
"""The campaign whose generator draws the swaps."""
SEED = 15
"""The seed of the limits' draws (the swaps have the campaign's)."""
PROGRESS_LOG = "progress.jsonl"
"""The progress log's name in the output directory of ``coavoid robustness
--bounded-campaign`` (one line per finished swap; a rerun resumes from it)."""


def _limit(index: int) -> float:
    rng = np.random.default_rng([SEED, index])
    lo, hi = LIMIT_RANGE
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _one(index: int, duration: float = DURATION) -> list[dict[str, Any]]:
    """Run scenario ``index`` under every controller (in a worker process)."""
    import dataclasses

    from coavoid.campaign.generate import generate
    from coavoid.campaign.spec import load_campaign
    from coavoid.output.files import run_metrics
    from coavoid.scenarios.build import build
    from coavoid.scenarios.limit_variants import LIMIT_CONTROLLERS, limit_row, limited

    base = generate(load_campaign(CAMPAIGN), index).scenario
    limit = _limit(index)
    rows = []
    for controller in LIMIT_CONTROLLERS:
        try:
            s = limited(base, controller, limit, duration)
            if controller == "paper, saturated":  # the campaign's own gains, as written
                s = dataclasses.replace(s, controller=base.controller)
            setup = build(s)
            row = limit_row(controller, limit, setup, run_metrics(setup.run()))
        except CoavoidError as exc:  # a refusal is a result, not a crash
            row = {"controller": controller, "torque_limit": limit, "status": "refused",
                   "safe": False, "converged": False, "message": str(exc),
                   "predicted_guaranteed": None, "plant_contacts": None,
                   "limits_guaranteed": None}
        row.update(index=index, n_arms=len(base.arms))
        rows.append(row)
    return rows


def _params(controllers: tuple[str, ...], duration: float) -> dict[str, Any]:
    """What a swap's rows depend on besides its index (a resumed log must match it)."""
    return {"campaign": CAMPAIGN, "duration": duration, "limit_range": list(LIMIT_RANGE),
            "seed": SEED, "controllers": list(controllers)}


def _read_log(log: Path, params: dict[str, Any]) -> dict[int, list[dict[str, Any]]]:
    """Return the swaps a progress log already holds, by index (refuses other params)."""
    done: dict[int, list[dict[str, Any]]] = {}
    if not log.is_file():
        return done
    lines = log.read_text().splitlines()
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):  # a last line cut short by an interrupted run:
                log.write_text("".join(x + "\n" for x in lines[:-1]))  # dropped, rerun
                break
            raise InputError(f"{log}: line {number} is not JSON; remove the file to start "
                             "again") from None
        if number == 1:
            if entry != {"params": params}:
                raise InputError(f"{log} holds a campaign with other settings "
                                 f"({entry.get('params')}); use another file or remove it")
            continue
        done[int(entry["index"])] = entry["rows"]
    return done


def reproduce_bounded_campaign(out: Path, n: int, *, processes: int = 2,
                               progress: bool = True, duration: float = DURATION,
                               log: Path | None = None) -> Path:
    """Run ``n`` swaps under every controller and write ``campaign.md`` and ``runs.json``.

    With ``log``, every swap's rows are appended to that file (JSON lines, its first line
    the settings) as it finishes, and the swaps it already holds are not run again: an
    interrupted campaign resumes where it stopped.  The rows of a swap depend on its
    index and the settings only, so a resumed campaign gives the rows of one run.

    Args:
        out: The output directory (created).
        n: The number of swaps, >= 1.
        processes: Worker processes.
        progress: Print a line every 10 swaps on stderr.
        duration: Simulated time of a run [s] (:data:`DURATION`; shorter for tests).
        log: The progress log (``None``: none, every swap runs).

    Returns:
        The path of ``campaign.md``.

    Raises:
        InputError: If ``log`` holds a campaign with other settings or is not JSON lines.
    """
    import sys
    from concurrent.futures import as_completed

    from coavoid.scenarios.limit_variants import LIMIT_CONTROLLERS

    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    params = _params(LIMIT_CONTROLLERS, duration)
    done = _read_log(log, params) if log is not None else {}
    todo = [i for i in range(n) if i not in done]
    if log is not None and not log.is_file():
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(json.dumps({"params": params}) + "\n")
    if progress and done:
        print(f"bounded campaign: {n - len(todo)}/{n} swaps from {log}", file=sys.stderr)
    with ProcessPoolExecutor(max_workers=processes) as pool:
        futures = {pool.submit(_one, i, duration): i for i in todo}
        for k, fut in enumerate(as_completed(futures)):
            i = futures[fut]
            done[i] = fut.result()
            if log is not None:
                with log.open("a") as fh:
                    fh.write(json.dumps({"index": i, "rows": done[i]}) + "\n")
            if progress and (k + 1) % 10 == 0:
                print(f"bounded campaign: {n - len(todo) + k + 1}/{n} swaps", file=sys.stderr)
    rows: list[dict[str, Any]] = [r for i in range(n) for r in done[i]]
    summary: dict[str, Any] = {"campaign": CAMPAIGN, "n": n, "duration": duration,
                               "limit_range": list(LIMIT_RANGE), "seed": SEED,
                               "controllers": {}}
    for c in LIMIT_CONTROLLERS:
        mine = [r for r in rows if r["controller"] == c]
        unsafe = [r for r in mine if not r["safe"]]
        collided = [r for r in mine if r.get("plant_contacts") or r.get("status") == "collision"]
        entry: dict[str, Any] = {
            "runs": len(mine), "collisions": len(collided),
            "collision_upper_95": upper_bound(len(collided), len(mine)),
            "not_safe": len(unsafe),
            "statuses": {s: sum(r["status"] == s for r in mine)
                         for s in sorted({r["status"] for r in mine})},
            "converged": sum(bool(r["converged"]) for r in mine),
        }
        if c == "bounded":
            entry["predicted_guaranteed"] = sum(r["predicted_guaranteed"] is True for r in mine)
            entry["limits_guaranteed"] = sum(r["limits_guaranteed"] is True for r in mine)
        summary["controllers"][c] = entry
    summary["wall_time_s"] = time.perf_counter() - start
    summary["resumed_swaps"] = n - len(todo)  # run by an earlier, interrupted invocation
    (out / "runs.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1)
                                   + "\n")
    report = out / "campaign.md"
    report.write_text(_markdown(summary))
    return report


def _markdown(summary: dict[str, Any]) -> str:
    lo, hi = summary["limit_range"]
    lines = [
        "# Randomized swaps with drawn torque limits",
        "",
        f"{summary['n']} planar swaps of the `{summary['campaign']}` generator, each with one "
        f"effort limit on every joint drawn log-uniformly from {lo:g} to {hi:g} N m (seed "
        f"{summary['seed']}), {summary['duration']:g} s on MuJoCo with the actuators "
        "saturated at it (`coavoid robustness --bounded-campaign N`). Collisions are MuJoCo "
        "contacts or φ ≤ r; the upper bound is the exact 95 % (Clopper–Pearson) one.",
        "",
        "| controller | runs | collisions | 95 % upper bound | not safe (any reason) | "
        "converged | statuses |",
        "|---|---|---|---|---|---|---|",
    ]
    for c, e in summary["controllers"].items():
        statuses = ", ".join(f"{k} {v}" for k, v in e["statuses"].items())
        lines.append(f"| {c} | {e['runs']} | {e['collisions']} | "
                     f"{e['collision_upper_95']:.3g} | {e['not_safe']} | {e['converged']} | "
                     f"{statuses} |")
    b = summary["controllers"].get("bounded")
    if b:
        lines += ["", f"The theorem covered {b['predicted_guaranteed']} of the bounded law's "
                  f"{b['runs']} runs at their start (the others ran with "
                  "`allow_unguaranteed`); "
                  f"{b['limits_guaranteed']} kept V within the budget level throughout "
                  "(`limits_guaranteed`)."]
    lines.append("")
    return "\n".join(lines)
