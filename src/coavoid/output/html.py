"""One self-contained HTML page for an output directory of coavoid.

The directory is a run, a comparison, a campaign summary or the paper reproduction.
``write_report(dir)`` detects what ``dir`` holds, and writes ``dir/report.html`` (or
``out``): a title, a status banner (a run that collided, diverged, timed out or has a
non-finite metric is shown as a failure, never as a success), the metrics table with
every contract key of ``docs/formats.md``, the claims table (comparison: claims 3-5 of
``docs/reproduction/report.md``; reproduction: its claims; campaign: the rates with
their 95 % intervals), every PNG figure embedded as a base64 data URI with a caption, the
scenario or campaign file and the command that reproduces the directory.  The page has
no external resource and no script; every text that comes from the files is escaped.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
import shlex
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from coavoid._version import __version__
from coavoid.errors import InputError
from coavoid.output.format import format_value, header, nobreak_numbers
from coavoid.scenarios.catalog import builtin_files
from coavoid.sim.metrics import LIMIT_KEYS, SPEC_KEYS

__all__ = ["KINDS", "detect_kind", "reproduce_command", "write_report"]

KINDS = ("run", "comparison", "campaign", "reproduction")
"""The kinds of output directory a report is written for (:func:`detect_kind`)."""
REPORT = "report.html"
"""The report's file name in the directory when no other path is given."""
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: statuses of a run that finished without a failure of the run itself
OK_STATUS = "ok"
#: ... and of one that finished safely short of its goals (a warning, not a failure)
STALLED_STATUS = "stalled"
#: statuses that are not a failure of the controller (the run did not apply)
SKIPPED = ("not applicable", "refused")

RUN_CAPTIONS = {
    "joint_angles.png": "Joint angles q(t) of every arm, with their goals",
    "paths.png": "End-effector paths of the arms",
    "lyapunov.png": "Lyapunov function V(t) of the run, the certificate of Theorem 1",
    "distance.png": "Distance phi(t) of every pair, with the collision radius r and the "
                    "detection radius R",
    "weight.png": "Relative-velocity weight W(t) of every pair",
    "snapshots.png": "Link capsules at snapshots of the run",
}
COMPARISON_CAPTIONS = {
    "energy.png": "Control energy of every controller on every scenario (log scale)",
    "min_distance.png": "Minimum distance of every controller on every scenario",
    "step_times.png": "Per-step compute time of every controller, all scenarios",
    "scaling.png": "Step time against the number of arms",
}
CAMPAIGN_CAPTIONS = {
    "rates.png": "Collision, convergence and deadlock rates per controller, with 95 % "
                 "intervals",
    "min_distance.png": "Empirical distribution of the minimum distance (runs that finished "
                        "ok)",
    "energy.png": "Empirical distribution of the control energy (runs that finished ok)",
    "convergence_time.png": "Empirical distribution of the convergence time (converged runs)",
    "distributions.png": "Distributions of the metrics per controller",
    "sweep_pareto.png": "Gain sweep: median clearance against median energy, with the "
                        "Pareto front",
}


# --------------------------------------------------------------------------- reading


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read it as JSON ({exc})") from None


def detect_kind(directory: Path) -> str:
    """Return what ``directory`` holds: one of :data:`KINDS`.

    A ``campaign.json`` (with a ``summary.json``) is a campaign; ``comparison.csv`` with
    ``summary.json`` a comparison; a ``summary.json`` alone a campaign summary written
    elsewhere or the paper reproduction, by its keys; ``metrics.json`` a run.

    Args:
        directory: The output directory.

    Returns:
        ``"run"``, ``"comparison"``, ``"campaign"`` or ``"reproduction"``.

    Raises:
        InputError: If ``directory`` does not exist, is a campaign without
            ``summary.json``, has an unreadable ``summary.json``, or is none of these.
    """
    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"{d}: no such directory")
    summary = d / "summary.json"
    if (d / "campaign.json").is_file():
        if not summary.is_file():
            raise InputError(f"{d}: a campaign without summary.json; run "
                             f"`coavoid summarize {d}` first")
        return "campaign"
    if (d / "comparison.csv").is_file() and summary.is_file():
        return "comparison"
    if summary.is_file():
        data = _read_json(summary)
        if isinstance(data, dict):
            if "confidence" in data and isinstance(data.get("controllers"), dict):
                return "campaign"  # `coavoid summarize DIR --out REPORT_DIR`
            if isinstance(data.get("claims"), list) and isinstance(data.get("paper"), dict):
                return "reproduction"
    if (d / "metrics.json").is_file():
        return "run"
    raise InputError(f"{d}: not a coavoid output directory (expected metrics.json of "
                     "`coavoid run`, comparison.csv and summary.json of `coavoid compare`, "
                     "campaign.json or summary.json of a campaign, or summary.json of "
                     "`coavoid reproduce paper`)")


# --------------------------------------------------------------------------- formatting


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _finite(x: Any) -> bool:
    return not (isinstance(x, float) and not math.isfinite(x))


def fmt(x: Any) -> str:
    """Return a value as the page shows it: :func:`~coavoid.output.format.format_value`.

    The one number format of every report (4 significant digits; ``NaN``, ``inf``
    spelled out; booleans as yes/no; ``None`` as ``n/a``).

    Args:
        x: A value of a metrics or summary file.

    Returns:
        The text of the table cell.
    """
    return format_value(x)


def _value_html(x: Any) -> str:
    """Return the escaped content of a cell (never a JSON dump).

    A mapping is a definition list, a list of mappings or lists an ordered list, anything
    else the text of :func:`fmt`.
    """
    if isinstance(x, dict):
        if not x:
            return "none"
        items = "".join(f"<dt>{_e(k)}</dt><dd>{_value_html(v)}</dd>" for k, v in x.items())
        return f'<dl class="kv">{items}</dl>'
    if isinstance(x, list) and any(isinstance(v, dict | list) for v in x):
        return "<ol>" + "".join(f"<li>{_value_html(v)}</li>" for v in x) + "</ol>"
    return _e(fmt(x))


def _exact(x: Any) -> str:
    """Return the value of a cell exactly, as JSON, for the ``data-value`` attribute.

    Floats round-trip; NaN is written ``NaN``.
    """
    return json.dumps(x, default=str)


def _cell(x: Any, key: str = "") -> str:
    cls = ' class="num"' if _is_number(x) else ""
    if not _finite(x):
        cls = ' class="num bad"'
    attr = f' data-key="{_e(key)}"' if key else ""
    return f'<td{cls}{attr} data-value="{_e(_exact(x))}">{_value_html(x)}</td>'


def _table(headers: Sequence[str], rows: Iterable[Sequence[str]], table_id: str,
           cls: str = "") -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join(f"<tr>{''.join(r)}</tr>" for r in rows)
    c = f' class="{cls}"' if cls else ""
    return (f'<table id="{_e(table_id)}"{c}><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table>")


def _text_td(x: Any, cls: str = "") -> str:
    c = f' class="{cls}"' if cls else ""
    return f"<td{c}>{nobreak_numbers(_e(x))}</td>"


def _rate(r: dict[str, Any] | None, upper: bool = False) -> str:
    if not r or not r.get("n") or r.get("rate") is None:
        return "–"
    text = f"{100 * r['rate']:.2f} %"
    if r.get("ci95"):
        lo, hi = r["ci95"]
        text += f" [{100 * lo:.2f}, {100 * hi:.2f}]"
    text += f" ({r.get('k')} of {r['n']})"
    if upper and r.get("upper95") is not None:
        text += f", ≤ {100 * r['upper95']:.3g} %"
    return text


def _verdict_class(verdict: str) -> str:
    v = verdict.lower()
    if v.startswith("holds in") or v.startswith("partly"):
        return "verdict partial"
    if v in ("holds", "yes", "confirmed"):
        return "verdict good"
    if v.startswith("does not") or v in ("no", "fails", "refuted"):
        return "verdict bad"
    return "verdict neutral"


# --------------------------------------------------------------------------- status


def run_status(metrics: dict[str, Any]) -> tuple[str, str, str]:
    """Return the banner of one run: its level, headline and detail.

    A run fails when its status is not ``ok`` or ``stalled`` (``uncertified``: the
    certificate broke; ``joint_limit``: a joint left its position range), when it
    collided, or when a contract metric of ``docs/formats.md`` is NaN or infinite; it is a
    warning when it is ``stalled`` (safe, but the arms stopped short of their goals: its
    message says where), when it finished ``ok`` without converging, with its
    certificate not held (``certificate_held`` false, a MuJoCo run), beyond its arms'
    effort or velocity limits (``max_torque_ratio``, ``plant_max_torque_ratio`` or
    ``max_velocity_ratio`` above 1) or with contract keys missing.

    Args:
        metrics: The run's ``metrics.json``.

    Returns:
        ``(level, headline, detail)``, the level ``"ok"``, ``"warn"`` or ``"fail"``.
    """
    status = metrics.get("status")
    message = str(metrics.get("message", "") or "")
    bad = [k for k in SPEC_KEYS if isinstance(metrics.get(k), float)
           and not math.isfinite(metrics[k])]
    missing = [k for k in SPEC_KEYS if k not in metrics]
    if not isinstance(status, str) or not status:
        return "fail", "STATUS UNKNOWN", "metrics.json has no status"
    if status == "uncertified":
        return "fail", "UNCERTIFIED: THE CERTIFICATE BROKE", message or \
            "V rose beyond the integration tolerance"
    if status == "joint_limit":
        return "fail", "JOINT LIMIT: A JOINT LEFT ITS POSITION RANGE", message or \
            "a joint was outside its position range"
    if status not in (OK_STATUS, STALLED_STATUS):
        return "fail", status.upper(), message or f"the run ended with status {status!r}"
    if metrics.get("collided"):
        return "fail", "COLLISION", f"status {status} but collided is true"
    if bad:
        return "fail", "NON-FINITE METRICS", f"NaN or infinite: {', '.join(bad)}"
    if status == STALLED_STATUS:
        return "warn", "STALLED: THE ARMS STOPPED SHORT OF THEIR GOALS", message or \
            f"final error {fmt(metrics.get('final_error'))} rad"
    if metrics.get("certificate_held") is False:  # a plant whose status does not say so
        return "warn", "OK, CERTIFICATE NOT HELD", (
            f"V rose by {fmt(metrics.get('certificate_violation'))} J, beyond the tolerance "
            f"of {fmt(metrics.get('certificate_tolerance'))} J")
    over = [k for k in ("max_torque_ratio", "plant_max_torque_ratio", "max_velocity_ratio")
            if _is_number(metrics.get(k)) and metrics[k] > 1.0]
    if over:
        return "warn", "OK, LIMITS EXCEEDED", "; ".join(
            f"{header(k)}: {fmt(metrics[k])}" for k in over)
    if missing:
        return "warn", "OK, INCOMPLETE METRICS", f"missing keys: {', '.join(missing)}"
    if not metrics.get("converged"):
        return "warn", "OK, NOT CONVERGED", (message + "; " if message else "") + \
            f"final error {fmt(metrics.get('final_error'))} rad"
    return "ok", "OK", (message + "; " if message else "") + \
        f"converged at t = {fmt(metrics.get('convergence_time'))} s, min distance " \
        f"{fmt(metrics.get('min_distance'))} m"


def _worst(levels: Iterable[str]) -> str:
    order = {"ok": 0, "warn": 1, "fail": 2}
    return max(levels, key=lambda lv: order[lv], default="warn")


def _banner(level: str, headline: str, lines: Sequence[str]) -> str:
    items = "".join(f"<li>{nobreak_numbers(_e(x))}</li>" for x in lines)
    return (f'<section id="status" class="banner {level}" data-level="{level}">'
            f'<p class="headline">Status: <strong id="status-text">{_e(headline)}</strong></p>'
            f"<ul>{items}</ul></section>")


# --------------------------------------------------------------------------- figures


def _captions_from_markdown(directory: Path) -> dict[str, str]:
    caps: dict[str, str] = {}
    for md in sorted(directory.glob("*.md")):
        try:
            text = md.read_text()
        except (OSError, UnicodeDecodeError):
            continue
        for alt, target in re.findall(r"!\[([^\]]*)\]\(([^)\s]+)\)", text):
            caps.setdefault(target, alt)
    return caps


def _figures(directory: Path, pngs: Sequence[Path], known: dict[str, str],
             prefix: dict[str, str] | None = None) -> tuple[str, int]:
    md = _captions_from_markdown(directory)
    parts = []
    n = 0
    for png in pngs:
        rel = png.relative_to(directory).as_posix()
        try:
            data = png.read_bytes()
        except OSError:
            continue
        if not data.startswith(PNG_MAGIC):
            parts.append(f'<p class="note">{_e(rel)}: not a PNG file, left out</p>')
            continue
        caption = known.get(png.name) or (prefix or {}).get(png.name) or md.get(rel) \
            or png.stem.replace("_", " ")
        uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
        n += 1
        parts.append(f'<figure id="fig-{n}"><img src="{uri}" alt="{_e(caption)}" '
                     f'data-file="{_e(rel)}"><figcaption>Figure {n}. {_e(caption)} '
                     f'<span class="file">({_e(rel)})</span></figcaption></figure>')
    if not parts:
        return '<p class="note">No figures in this directory.</p>', 0
    return "".join(parts), n


# --------------------------------------------------------------------------- commands


def _toml_value(v: Any) -> str | None:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v if v in ("inf", "-inf", "nan") else json.dumps(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, list) and not any(isinstance(x, dict) for x in v):
        items = [_toml_value(x) for x in v]
        return None if any(x is None for x in items) else "[" + ", ".join(
            x for x in items if x is not None) + "]"
    return None


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(k: Any) -> str:
    return str(k) if _BARE_KEY.fullmatch(str(k)) else json.dumps(str(k))


def toml_text(data: dict[str, Any], comment: str = "") -> str:
    """Return ``data`` (a scenario's or campaign's JSON form) as a TOML file's text.

    Scalars and lists of scalars first, then each table (``[a.b]``) and array of tables
    (``[[a.b]]``); ``None`` (a value left to its default) is written as a comment.
    The reports show scenarios and campaigns this way, as the file a user writes, so
    that the text can be saved and run as it is.

    Args:
        data: The JSON-ready mapping (``Scenario.to_dict()``, a campaign spec).
        comment: A first comment line, if any.

    Returns:
        The TOML text, ending in a newline.
    """
    lines = [f"# {comment}"] if comment else []

    def table(d: dict[str, Any], path: str) -> None:
        subs = []
        for k, v in d.items():
            key = _toml_key(k)
            if isinstance(v, dict) or (isinstance(v, list) and v
                                       and all(isinstance(x, dict) for x in v)):
                subs.append((key, v))
                continue
            text = _toml_value(v) if v is not None else None
            if v is None:
                lines.append(f"# {key}: not set (its default)")
            elif text is None:  # a list mixing tables and values: no TOML form
                lines.append(f"{key} = {json.dumps(json.dumps(v, default=str))}")
            else:
                lines.append(f"{key} = {text}")
        for key, v in subs:
            name = f"{path}.{key}" if path else key
            for item in (v if isinstance(v, list) else [v]):
                lines.append("")
                lines.append(f"[[{name}]]" if isinstance(v, list) else f"[{name}]")
                table(item, name)

    table(data, "")
    return "\n".join(lines).strip("\n") + "\n"


def _diff(a: Any, b: Any, path: str, out: list[tuple[str, Any]]) -> bool:
    """Collect the leaf differences that take ``a`` to ``b`` as (dotted key, value).

    Returns False when the structure differs (a key or a table added or dropped).
    """
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return False
        return all(_diff(a[k], b[k], f"{path}.{k}" if path else k, out) for k in a)
    if (isinstance(a, list) and isinstance(b, list) and a and b
            and all(isinstance(x, dict) for x in a + b)):
        if len(a) != len(b):
            return False
        return all(_diff(x, y, f"{path}[{i}]", out)
                   for i, (x, y) in enumerate(zip(a, b, strict=True)))
    if a != b:
        out.append((path, b))
    return True


def run_command(scenario: dict[str, Any] | None, out: str) -> tuple[str, str]:
    """Return the ``coavoid run`` command that writes this scenario again, and a note.

    The command runs the built-in scenario of that name with ``--controller``,
    ``--plant`` and ``--set`` for every key that differs, or a scenario file when no
    built-in matches (or a difference has no ``--set`` form).

    Args:
        scenario: The run's ``scenario.json``, or ``None`` when it is missing.
        out: The output directory to put in the command.

    Returns:
        ``(command, note)``: the shell-quoted command line and a one-line note on it.
    """
    fallback = f"coavoid run SCENARIO.toml --out {shlex.quote(out)}"
    if not isinstance(scenario, dict):
        return fallback, "scenario.json is missing: the scenario is not recorded"
    from coavoid.scenarios import builtin_scenarios, load_scenario

    name = scenario.get("name")
    if not isinstance(name, str) or name not in builtin_scenarios():
        return fallback, ("not a built-in scenario: save the scenario above as a TOML "
                          "file and run it")
    base = load_scenario(name).to_dict()
    diffs: list[tuple[str, Any]] = []
    if not _diff(base, scenario, "", diffs):
        return fallback, (f"differs from the built-in {name!r} in its structure: save "
                          "the scenario above as a TOML file and run it")
    args = ["coavoid", "run", name, "--out", out]
    for key, value in diffs:
        if key == "controller.kind" and isinstance(value, str):
            args += ["--controller", value]
        elif key == "plant.engine" and isinstance(value, str):
            args += ["--plant", value]
        else:
            text = _toml_value(value)
            if text is None:
                return fallback, f"the value of {key} has no --set form"
            args += ["--set", f"{key}={text}"]
    return shlex.join(args), f"the built-in scenario {name!r}" + (
        f" with {len(diffs)} override(s)" if diffs else ", unchanged")


def reproduce_command(directory: Path) -> str:
    """Return the command line that writes ``directory`` again (see :func:`write_report`).

    Args:
        directory: An output directory of one of the :data:`KINDS`.

    Returns:
        The shell command line.

    Raises:
        InputError: As :func:`detect_kind`.
    """
    kind = detect_kind(directory)
    return _page(Path(directory), kind)[1]


# --------------------------------------------------------------------------- pages


def _metrics_rows(rows: Sequence[dict[str, Any]], lead: Sequence[str]) -> list[list[str]]:
    out = []
    for m in rows:
        level = run_status(m)[0] if m.get("status") not in SKIPPED else "warn"
        cells = [_text_td(m.get(k, "")) for k in lead]
        cells.append(f'<td class="status {level}">{_e(m.get("status", "–"))}</td>')
        cells += [_cell(m.get(k), k) for k in SPEC_KEYS if k != "status"]
        out.append(cells)
    return out


def _spec_headers(lead: Sequence[str]) -> list[str]:
    return [*lead, "status", *(header(k) for k in SPEC_KEYS if k != "status")]


def _run_page(d: Path) -> dict[str, Any]:
    metrics = _read_json(d / "metrics.json")
    if not isinstance(metrics, dict):
        raise InputError(f"{d / 'metrics.json'}: not a JSON object")
    scenario = _read_json(d / "scenario.json") if (d / "scenario.json").is_file() else None
    level, headline, detail = run_status(metrics)
    name = scenario.get("name") if isinstance(scenario, dict) else d.name
    kind = metrics.get("controller") or (scenario or {}).get("controller", {}).get("kind")
    spec_rows = []
    for k in SPEC_KEYS:
        if k not in metrics:
            value = f'<td class="bad" data-key="{_e(k)}">missing</td>'
        elif k == "status":
            value = (f'<td class="status {level}" data-key="status" data-value='
                     f'"{_e(_exact(metrics[k]))}">{_e(fmt(metrics[k]))}</td>')
        elif k == "collided" and metrics[k]:
            value = _cell(metrics[k], k).replace("<td", '<td class="bad"', 1)
        else:
            value = _cell(metrics.get(k), k)
        spec_rows.append([_text_td(header(k)), _text_td(k, "key"), value])
    limits = [k for k in (*LIMIT_KEYS, "plant_max_torque_ratio") if k in metrics]
    extra = [[_text_td(header(k)), _text_td(k, "key"), _cell(metrics[k], k)]
             for k in [*limits, *(k for k in metrics if k not in SPEC_KEYS
                                  and k not in limits)]]
    body = ("<p>Every contract key of metrics.json (docs/formats.md); the exact value of "
            "each cell is in its <code>data-value</code> attribute.</p>"
            + _table(["metric", "key", "value"], spec_rows, "metrics", "kv"))
    if extra:
        body += ("<h3>Other metrics</h3><p>The arms' limits first (docs/formats.md: a ratio "
                 "is n/a where no joint has a finite limit, the joint limit n/a where no "
                 "joint left its range).</p>") + _table(["metric", "key", "value"], extra,
                                                   "metrics-extra", "kv")
    command, note = run_command(scenario, str(d))
    scen_text = (toml_text(scenario, "scenario.json of this run, as a scenario file")
                 if isinstance(scenario, dict) else "scenario.json is missing")
    pngs = sorted(d.glob("*.png"))
    return {"title": f"Run {name} [{kind}]", "level": level, "headline": headline,
            "banner": [detail], "metrics": body, "claims": None, "pngs": pngs,
            "captions": RUN_CAPTIONS, "scenario": ("Scenario (scenario.json)", scen_text),
            "command": command, "command_note": note}


def _comparison_page(d: Path) -> dict[str, Any]:
    s = _read_json(d / "summary.json")
    if not isinstance(s, dict) or not isinstance(s.get("rows"), list):
        raise InputError(f"{d / 'summary.json'}: not the summary of `coavoid compare` "
                         "(no rows)")
    rows = [r for r in s["rows"] if isinstance(r, dict)]
    controllers = [str(c) for c in s.get("controllers", [])]
    scenarios = [str(c) for c in s.get("scenarios", [])]
    subject = [r for r in rows if r.get("controller") == "cooperative"] or rows
    ran = [r for r in subject if r.get("status") not in SKIPPED]
    level = _worst(run_status(r)[0] for r in ran) if ran else "warn"
    failed = [r for r in rows if r.get("status") not in SKIPPED and run_status(r)[0] == "fail"]
    skipped = [r for r in rows if r.get("status") in SKIPPED]
    lines = [f"{len(rows)} runs: {len(scenarios)} scenarios x {len(controllers)} controllers "
             f"({', '.join(controllers)})"]
    for r in failed:
        lines.append(f"{r.get('scenario')} / {r.get('controller')}: {r.get('status')} "
                     f"({r.get('message', '')})")
    if skipped:
        lines.append(f"{len(skipped)} runs did not apply: " + "; ".join(
            f"{r.get('scenario')} / {r.get('controller')}" for r in skipped))
    if not failed:
        lines.append("every run that applied finished without a collision or divergence")
    sub = "the cooperative law" if subject is not rows else "every controller"
    n_fail_subject = sum(run_status(r)[0] == "fail" for r in ran)
    headline = {"ok": f"OK: {sub}, safe and converged on every scenario",
                "warn": f"OK, WITH WARNINGS: {sub}, not converged everywhere",
                "fail": f"FAILED: {n_fail_subject} run(s) of {sub} collided, diverged or "
                        "timed out"}[level]
    if level == "ok" and failed:
        headline += f" ({len(failed)} baseline run(s) failed)"
    metrics = ("<p>Every run, with every contract key of docs/formats.md (the full set with "
               "extras is comparison.csv).</p>"
               + _table(_spec_headers(["scenario", "controller"]),
                        _metrics_rows(rows, ["scenario", "controller"]), "metrics"))
    claims = s.get("claims") or []
    claim_rows = [[_text_td(c.get("claim", "")), _text_td(c.get("statement", "")),
                   _text_td(c.get("verdict", ""), _verdict_class(str(c.get("verdict", "")))),
                   _text_td(f"{c.get('wins', '–')} of {c.get('scenarios', '–')}"),
                   _text_td("; ".join(map(str, c.get("detail", []))))]
                  for c in claims if isinstance(c, dict)]
    claims_html = ("<p>The paper's comparative claims 3, 4 and 5 measured on "
                   "these runs; a scenario counts where both controllers finished ok.</p>"
                   + _table(["claim", "statement", "verdict", "scenarios won",
                             "values (cooperative vs other)"], claim_rows, "claims"))
    defs = s.get("scenario_definitions")
    if isinstance(defs, dict) and defs:
        scen_text = "\n".join(toml_text(v, f"--- {k}") for k, v in defs.items()
                              if isinstance(v, dict))
    else:
        scen_text = _builtin_texts(scenarios)
    args = ["coavoid", "compare", *scenarios, "--controllers", ",".join(controllers),
            "--out", str(d)]
    note = "the scenarios and controllers of summary.json"
    if s.get("duration") is not None:
        args += ["--duration", repr(float(s["duration"]))]
    elif "duration" not in s:
        note += "; --duration, if any was given, is not recorded in this directory"
    distance = [p for p in sorted(d.glob("distance_*.png"))]
    pngs = distance + [p for p in sorted(d.glob("*.png")) if p not in distance]
    prefix = {p.name: f"Smallest distance over the pairs, phi(t), of every controller on "
                      f"{p.stem[len('distance_'):]}, with r and R" for p in distance}
    return {"title": f"Comparison: {len(scenarios)} scenarios x {len(controllers)} "
                     "controllers", "level": level, "headline": headline, "banner": lines,
            "metrics": metrics, "claims": claims_html, "pngs": pngs,
            "captions": {**COMPARISON_CAPTIONS, **prefix},
            "scenario": ("Scenarios", scen_text), "command": shlex.join(args),
            "command_note": note}


def _builtin_texts(names: Sequence[str]) -> str:
    from coavoid.scenarios import builtin_scenarios
    from coavoid.scenarios.random import is_random_swap, random_planar_swap

    builtins = builtin_scenarios()
    parts = []
    for name in names:
        if name in builtins:
            parts.append(f"# --- {name} (built-in)\n{builtins[name].read_text()}")
        elif is_random_swap(name):
            seed = int(name.rsplit("-", 1)[1])
            parts.append(toml_text(random_planar_swap(seed).to_dict(),
                                   f"--- {name} (generated)"))
        else:
            parts.append(f"# --- {name}: not a built-in scenario; not recorded here")
    return "\n\n".join(parts)


def _campaign_page(d: Path) -> dict[str, Any]:
    s = _read_json(d / "summary.json")
    if not isinstance(s, dict) or not isinstance(s.get("controllers"), dict):
        raise InputError(f"{d / 'summary.json'}: not the summary of a campaign")
    meta = _read_json(d / "campaign.json") if (d / "campaign.json").is_file() else {}
    per: dict[str, Any] = s["controllers"]
    name = s.get("campaign") or (meta or {}).get("name") or d.name
    subject = ["cooperative"] if "cooperative" in per else list(per)
    levels, lines, problems = [], [], []
    for c, p in per.items():
        col = p.get("collision", {})
        n_col, n = col.get("k", 0), p.get("simulated", 0)
        outcomes = p.get("outcomes", {})
        bad = {k: v for k, v in outcomes.items()
               if k in ("diverged", "timeout", "joint_limit") and v}
        errors = p.get("error", 0)
        lv = "fail" if n_col or bad or errors else ("ok" if n else "warn")
        found = ([f"{n_col} collided"] if n_col else []) + [
            f"{v} {k}" for k, v in bad.items()] + ([f"{errors} error rows"] if errors else [])
        if c in subject:
            levels.append(lv)
            if found:
                problems.append(f"{c} {', '.join(found)}")
        lines.append(f"{c}: {n} simulated, " + (", ".join(found) or "no collision, "
                                                 "divergence or error"))
    level = _worst(levels)
    n_total = sum(int(per[c].get("simulated", 0)) for c in subject)
    who = "the cooperative law" if subject == ["cooperative"] else "every controller"
    headline = {"ok": f"OK: no collision, divergence or error of {who}",
                "warn": f"NO SIMULATED RUNS of {who}",
                "fail": f"FAILED: {'; '.join(problems)} of {n_total} runs"}[level]
    rate_rows = []
    for c, p in per.items():
        other = {k: v for k, v in p.get("outcomes", {}).items()
                 if k not in ("converged", "collision", "deadlock")}
        rate_rows.append([_text_td(c), _cell(p.get("simulated"), "simulated"),
                          _text_td(_rate(p.get("collision"), upper=True)),
                          _text_td(_rate(p.get("convergence"))),
                          _text_td(_rate(p.get("deadlock"))),
                          _text_td(", ".join(f"{k} {v}" for k, v in sorted(other.items()))
                                   or "–")])
    claims = ("<p>Shares of the simulated runs with exact Clopper-Pearson "
              f"{100 * float(s.get('confidence', 0.95)):.0f} % intervals (k of n); for "
              "collisions also the one-sided upper bound (≤).</p>"
              + _table(["controller", "simulated", "collision", "convergence", "deadlock",
                        "other outcomes"], rate_rows, "claims"))
    paired = [p for p in s.get("paired") or [] if isinstance(p, dict)]
    if paired:
        claims += ("<h3>Paired comparisons (claims 3 and 4)</h3>"
                   + _table(["against", "pairs", "cooperative closer", "distance ratio",
                             "less energy", "energy ratio"],
                            [[_text_td(p.get("b")), _cell(p.get("n"), "n"),
                              _text_td(_rate(p.get("closer"))),
                              _cell(p.get("min_distance_ratio_median")),
                              _text_td(_rate(p.get("less_energy"))),
                              _cell(p.get("control_energy_ratio_median"))] for p in paired],
                            "paired"))
    dist_keys = ("min_distance", "control_energy", "convergence_time", "step_time_us")

    def q(x: Any) -> str:
        if not isinstance(x, dict) or not x.get("n"):
            return _text_td("–")
        return _text_td(f"{fmt(x.get('median'))} [{fmt(x.get('p5'))}, {fmt(x.get('p95'))}] "
                        f"(n = {x['n']})")

    metrics = ("<p>Distributions over the runs: median [5 %, 95 %]; minimum distance, energy "
               "and step time over the runs that finished ok, convergence time over the "
               "converged runs (the keys of docs/formats.md).</p>"
               + _table(["controller", *(header(k) for k in dist_keys)],
                        [[_text_td(c), *(q(p.get(k)) for k in dist_keys)]
                         for c, p in per.items()], "metrics"))
    spec_text = ""
    if (d / "campaign.toml").is_file():
        spec_text = (d / "campaign.toml").read_text()
    elif isinstance(meta, dict) and meta.get("spec"):
        spec_text = toml_text(meta["spec"], "the campaign's spec (campaign.json)")
    else:
        spec_text = "the campaign file is not in this directory"
    builtins = _builtin_campaigns()
    spec_arg = str(name) if name in builtins else str(d / "campaign.toml")
    if (d / "campaign.toml").is_file() and name in builtins:
        if builtins[str(name)].read_text() != (d / "campaign.toml").read_text():
            spec_arg = str(d / "campaign.toml")
    if (d / "campaign.json").is_file():
        command = (f"{shlex.join(['coavoid', 'campaign', spec_arg, '--out', str(d)])} && "
                   f"{shlex.join(['coavoid', 'summarize', str(d)])}")
    else:
        command = (f"{shlex.join(['coavoid', 'campaign', spec_arg, '--out', 'DIR'])} && "
                   f"{shlex.join(['coavoid', 'summarize', 'DIR', '--out', str(d)])}")
    pngs = sorted(d.glob("*.png"))
    order = list(CAMPAIGN_CAPTIONS)
    pngs.sort(key=lambda p: (order.index(p.name) if p.name in order else len(order), p.name))
    return {"title": f"Campaign {name}", "level": level, "headline": headline,
            "banner": [f"{s.get('rows')} runs, seed {s.get('seed')}, "
                       f"{s.get('n_scenarios')} scenarios", *lines],
            "metrics": metrics, "claims": claims, "pngs": pngs,
            "captions": CAMPAIGN_CAPTIONS, "scenario": ("Campaign file", spec_text),
            "command": command, "command_note": "resumable; the rows are in runs/*.parquet"}


def _builtin_campaigns() -> dict[str, Path]:
    """Return the built-in campaign files, ``{name: path}``.

    They are read as the package data of :mod:`coavoid.campaign` (the same files as
    :func:`coavoid.campaign.spec.builtin_campaigns`: the report sits below the campaign
    layer and does not import its code).
    """
    return builtin_files(Path(str(resources.files("coavoid.campaign") / "builtin")))


def _reproduction_page(d: Path) -> dict[str, Any]:
    s = _read_json(d / "summary.json")
    paper = s["paper"]
    claims = [c for c in s["claims"] if isinstance(c, dict)]
    coop = paper.get("cooperative") if isinstance(paper.get("cooperative"), dict) else None
    level = run_status(coop)[0] if coop else "fail"
    verdicts: dict[str, int] = {}
    for c in claims:
        verdicts[str(c.get("verdict"))] = verdicts.get(str(c.get("verdict")), 0) + 1
    lines = [("paper example, cooperative law: " + " - ".join(run_status(coop)[1:]))
             if coop else "the cooperative run of the paper example is missing",
             f"{len(claims)} claims: " + ", ".join(f"{n} {v}" for v, n in verdicts.items())]
    headline = {"ok": "OK: the paper example is safe and converged",
                "warn": "WARNING: the paper example did not converge",
                "fail": "FAILED: the paper example under the cooperative law failed"}[level]
    rows = []
    for group in ("paper", "paper_adaptive", "paper_optimisation"):
        g = s.get(group)
        if isinstance(g, dict):
            for kind, m in g.items():
                if isinstance(m, dict):
                    rows.append({"run": group.replace("_", " "), "controller": kind, **m})
    metrics = ("<p>The paper example (section 5) under every controller, every contract key "
               "of docs/formats.md.</p>"
               + _table(_spec_headers(["run", "controller"]),
                        _metrics_rows(rows, ["run", "controller"]), "metrics"))
    claim_rows = [[_text_td(c.get("n", "")), _text_td(c.get("claim", "")),
                   _text_td(c.get("verdict", ""), _verdict_class(str(c.get("verdict", "")))),
                   _text_td(c.get("evidence", ""))] for c in claims]
    claims_html = ("<p>The claims of the paper, each with a measured "
                   "verdict.</p>" + _table(["#", "claim", "verdict", "evidence"], claim_rows,
                                           "claims"))
    from coavoid.scenarios import builtin_scenarios

    paper_file = builtin_scenarios().get("paper-dual-2dof")
    scen = paper_file.read_text() if paper_file else "paper-dual-2dof is not built in"
    args = ["coavoid", "reproduce", "paper", "--out", str(d)]
    if s.get("quick"):
        args.append("--quick")
    figdir = d / "figures"
    pngs = sorted(figdir.glob("*.png")) + sorted(d.glob("*.png"))
    return {"title": "Reproduction of the paper's example", "level": level,
            "headline": headline, "banner": lines, "metrics": metrics,
            "claims": claims_html, "pngs": pngs, "captions": {},
            "scenario": ("Scenario (built-in paper-dual-2dof)", scen),
            "command": shlex.join(args), "command_note": "about a minute"}


_PAGES = {"run": _run_page, "comparison": _comparison_page, "campaign": _campaign_page,
          "reproduction": _reproduction_page}

CSS = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;
 color:#1b1f24;background:#f6f7f9}
main{max-width:1180px;margin:0 auto;padding:1.2em 1.6em 3em}
h1{font-size:1.7em;margin:.3em 0 .1em}h2{margin-top:1.6em;border-bottom:1px solid #d0d4da}
.sub{color:#57606a;margin:0}
.banner{border-radius:8px;padding:.8em 1.2em;margin:1em 0;border:2px solid}
.banner .headline{font-size:1.35em;margin:.1em 0 .3em}
.banner ul{margin:.2em 0;padding-left:1.2em}
.banner.ok{background:#e6f6ea;border-color:#2da44e}
.banner.warn{background:#fff6dc;border-color:#bf8700}
.banner.fail{background:#ffe5e3;border-color:#cf222e;font-size:1.08em}
.banner.fail .headline{font-size:1.7em;color:#a40e26}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em;background:#fff}
th,td{border:1px solid #d0d4da;padding:.25em .5em;vertical-align:top;text-align:left}
th{background:#eef1f4}td.num{text-align:right;font-variant-numeric:tabular-nums;
 white-space:nowrap}
span.num{white-space:nowrap}
dl.kv{margin:0;display:grid;grid-template-columns:auto auto;gap:0 .8em}
dl.kv dt{font-family:ui-monospace,monospace}dl.kv dd{margin:0;white-space:nowrap;
 font-variant-numeric:tabular-nums}
td.bad,td.status.fail{background:#ffe5e3;color:#a40e26;font-weight:600}
td.status.ok{color:#1a7f37}td.status.warn{background:#fff6dc}
td.key{font-family:ui-monospace,monospace}
.verdict.good{color:#1a7f37;font-weight:600}.verdict.bad{color:#a40e26;font-weight:600}
.verdict.partial{color:#9a6700;font-weight:600}
.scroll{overflow-x:auto;max-width:100%}
figure{background:#fff;border:1px solid #d0d4da;border-radius:6px;margin:1em 0;
 padding:.6em;text-align:center}
figure img{max-width:100%;height:auto}figcaption{color:#3d444d;margin-top:.4em}
.file{color:#8c959f;font-size:.85em}
pre{background:#fff;border:1px solid #d0d4da;padding:.7em;overflow:auto;max-height:32em;
 font-size:.85em}
.note{color:#57606a}nav a{margin-right:1em}
"""


def _page(d: Path, kind: str) -> tuple[str, str]:
    info = _PAGES[kind](d)
    figures, n_fig = _figures(d, info["pngs"], info["captions"])
    sections = [("metrics", "Metrics", f'<div class="scroll">{info["metrics"]}</div>')]
    if info["claims"] is not None:
        title = "Rates" if kind == "campaign" else "Claims"
        sections.append(("claims", title, f'<div class="scroll">{info["claims"]}</div>'))
    sections.append(("figures", f"Figures ({n_fig})", figures))
    stitle, stext = info["scenario"]
    sections.append(("scenario", stitle, f'<pre id="scenario-text">{_e(stext)}</pre>'))
    sections.append(("command", "Reproduce",
                     f'<pre id="command-text">{_e(info["command"])}</pre>'
                     f'<p class="note">{_e(info["command_note"])}</p>'))
    nav = "".join(f'<a href="#sec-{sid}">{_e(t)}</a>' for sid, t, _ in sections)
    body = "".join(f'<section><h2 id="sec-{sid}">{_e(t)}</h2>{content}</section>'
                   for sid, t, content in sections)
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_e(info['title'])}: {_e(info['headline'])}</title>"
            f"<style>{CSS}</style></head>"
            f'<body data-kind="{kind}" data-level="{info["level"]}" data-figures="{n_fig}">'
            f"<main><header><h1 id=\"title\">{_e(info['title'])}</h1>"
            f'<p class="sub">coavoid {_e(__version__)} report of the {kind} directory '
            f"<code>{_e(d)}</code></p></header>"
            + _banner(info["level"], info["headline"], info["banner"])
            + f"<nav>{nav}</nav>{body}</main></body></html>\n")
    return page, info["command"]


def write_report(directory: str | Path, out: str | Path | None = None) -> Path:
    """Write the HTML report of an output directory and return its path.

    Args:
        directory: A run, comparison, campaign or reproduction directory.
        out: The file to write (default ``directory/report.html``); its folder is
            created if needed.

    Returns:
        The absolute path of the report.

    Raises:
        InputError: For a directory that is none of these, one with unexpected
            contents, or a report that cannot be written.
    """
    d = Path(directory).absolute()
    kind = detect_kind(d)
    try:
        page, _ = _page(d, kind)
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise InputError(f"{d}: a {kind} directory with unexpected contents "
                         f"({type(exc).__name__}: {exc})") from None
    path = Path(out) if out is not None else d / REPORT
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc}") from None
    return path.absolute()
