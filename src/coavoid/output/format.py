r"""How every report shows a value: one number format, one Markdown cell, one set of headers.

Every Markdown table of the studies, the comparison and the campaign summaries is
written by :func:`markdown_table` (or cell by cell through :func:`markdown_cell`), and
every number of the Markdown and HTML reports is formatted by :func:`format_value`:

* floats to 4 significant digits, in fixed notation from 1e-3 up to 1e4 and in
  scientific notation with 3 decimals outside (``3.364e-14``, ``1.047e+04``); 0 as
  ``0``; NaN and infinities spelled ``NaN``, ``inf``, ``-inf``;
* integers in full, booleans as ``yes``/``no``, a missing value (``None``) as ``n/a``;
* a mapping as ``key: value`` items and a sequence as its items, separated by ``; ``
  and ``, `` (never a JSON dump).

In HTML, :func:`nobreak_numbers` keeps a number in scientific notation on one line
(browsers may break a line after the exponent's ``-``).

A Markdown cell escapes its pipes as ``\|`` (Python-Markdown's tables extension, which
the documentation site uses, and GitHub both read it as a literal ``|``), except inside
a code span, where both take a pipe literally; line breaks become spaces.

:data:`METRIC_HEADERS` gives the column header, with its unit, of every metric key of
``docs/formats.md`` that a report shows.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["DIGITS", "METRIC_HEADERS", "format_value", "header", "markdown_cell",
           "markdown_table", "nobreak_numbers"]

DIGITS = 4
"""Significant digits of a float in every report."""
_FIXED = (1e-3, 1e4)
"""Magnitudes from the first up to (not including) the second are shown in fixed notation."""

METRIC_HEADERS: dict[str, str] = {
    "scenario": "scenario",
    "controller": "controller",
    "status": "status",
    "min_distance": "min distance [m]",
    "t_min_distance": "at t [s]",
    "collided": "collided",
    "final_error": "final error [rad]",
    "converged": "converged",
    "convergence_time": "converged at [s]",
    "control_energy": "energy ∫‖u‖² [N² m² s]",
    "max_torque": "max ‖u‖∞ [N m]",
    "avoidance_active_fraction": "avoidance active [share of time]",
    "lyapunov_max_increase": "max rise of V",
    "step_time_us": "step median [µs]",
    "step_time_p95_us": "step p95 [µs]",
    "smoothness": "torque-rate ∫‖du/dt‖² [N² m²/s]",
    "avoidance_energy": "avoidance energy ∫‖u_a‖² [N² m² s]",
    "t_end": "end [s]",
    "goal_switches": "goal switches",
    "wall_time_s": "wall time [s]",
    "path_length": "path length [m]",
    "min_distance_per_pair": "min distance per pair [m]",
    "perturbation_active_fraction": "perturbation active [share of time]",
    "perturbation_max_power": "max |qdᵀ u_eps| [W]",
    "lyapunov_initial": "V at start",
    "lyapunov_final": "V at end",
    "lyapunov_max_increase_between_switches": "max rise of V between goal switches",
    "vdot_max": "max dV/dt",
    "dt": "dt [s]",
    "duration": "duration [s]",
    "n_rhs_evaluations": "right-hand side evaluations",
    "switch_events": "switch events",
    "integrator": "integrator",
    "message": "message",
    "max_torque_ratio": "max |u + G| / effort limit",
    "max_velocity_ratio": "max |qd| / velocity limit",
    "joint_limit_time": "joint limit reached at [s]",
    "joint_limit_joint": "joint outside its range",
    "limits_guaranteed": "bounded-torque theorem held",
    "plant_max_torque_ratio": "MuJoCo: max applied torque / effort limit",
    "goal_tol": "goal tolerance [rad]",
    "stall_time": "no progress since [s]",
    "stall_error": "stalled at error [rad]",
    "stall_pair": "closest pair at the stall",
    "stall_phi": "its distance at the end [m]",
}
"""The report header, with its unit, of each metric key (``docs/formats.md``)."""


def header(key: str) -> str:
    """Return the report header of a metric key: :data:`METRIC_HEADERS`, else the key.

    Args:
        key: A key of ``metrics.json`` or of a study's rows.

    Returns:
        The column header, with its unit where the key has one.
    """
    return METRIC_HEADERS.get(key, key.replace("_", " "))


def _float(x: float, digits: int) -> str:
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0.0:
        return "0"
    if _FIXED[0] <= abs(x) < _FIXED[1]:
        text = f"{x:.{digits}g}"
        if "e" not in text:  # .4g of 9999.5 is 1e+04: fall through to scientific
            return text
    return f"{x:.{max(digits - 1, 0)}e}"


def format_value(x: Any, digits: int = DIGITS) -> str:
    """Return ``x`` as every report shows it (the rules of the module docstring).

    Args:
        x: A value of a metrics file, a study's row or a summary.
        digits: Significant digits of a float (:data:`DIGITS`; fewer for a coarse
            column).

    Returns:
        The cell's text.
    """
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return _float(x, digits)
    if isinstance(x, int):
        return str(x)
    if hasattr(x, "dtype") and getattr(x, "shape", None) == ():  # a numpy scalar
        return format_value(x.item(), digits)
    if isinstance(x, Mapping):
        return "; ".join(f"{k}: {format_value(v, digits)}" for k, v in x.items()) or "none"
    if isinstance(x, Sequence) and not isinstance(x, str | bytes):
        return ", ".join(format_value(v, digits) for v in x) or "none"
    return str(x)


_CODE_SPAN = re.compile(r"(`+)(.+?)\1", re.S)


def markdown_cell(x: Any, digits: int = DIGITS) -> str:
    r"""Return ``x`` as the text of one Markdown table cell.

    The value is formatted by :func:`format_value` (strings as they are), white space
    (line breaks too) collapsed to single spaces, and every ``|`` outside a code span
    escaped as ``\|``, so that a cell never splits its row.

    Args:
        x: The value of the cell.
        digits: Significant digits of a float.

    Returns:
        The cell's Markdown text.
    """
    text = " ".join((x if isinstance(x, str) else format_value(x, digits)).split())
    out, last = [], 0
    for m in _CODE_SPAN.finditer(text):
        out.append(_escape_pipes(text[last:m.start()]))
        out.append(m.group(0))
        last = m.end()
    out.append(_escape_pipes(text[last:]))
    return "".join(out)


def _escape_pipes(text: str) -> str:
    return re.sub(r"(?<!\\)\|", r"\\|", text)


def markdown_table(rows: Sequence[Mapping[str, Any]], cols: Sequence[tuple[str, str]],
                   digits: Mapping[str, int] | None = None) -> str:
    """Return a Markdown table of ``rows``, each cell by :func:`markdown_cell`.

    Args:
        rows: One mapping per table row; a missing key gives ``n/a``.
        cols: The columns, ``[(key, header), ...]``, in table order; an empty header
            is the key's :func:`header`.
        digits: Significant digits per column key where not :data:`DIGITS`.

    Returns:
        The table: header line, separator line and one line per row, joined by newlines
            (no trailing newline).
    """
    digits = digits or {}
    heads = [markdown_cell(h or header(k)) for k, h in cols]
    head = "| " + " | ".join(heads) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"
    body = ["| " + " | ".join(markdown_cell(r.get(k), digits.get(k, DIGITS))
                              for k, _ in cols) + " |" for r in rows]
    return "\n".join([head, sep, *body])


_SCI = re.compile(r"(?<![\w.])[-+−]?\d+(?:\.\d+)?[eE][-+]?\d+(?![\w.])")
_TAG = re.compile(r"(<[^>]*>)")


def nobreak_numbers(html_text: str, cls: str = "num") -> str:
    """Wrap every number in scientific notation of an HTML fragment in a span of ``cls``.

    The span's class sets ``white-space: nowrap`` in the report's style sheet, so that
    ``3.364e-14`` is never broken after its ``-``.  Tags (and their attributes) are left
    as they are, and so is the text inside ``<code>`` and ``<pre>``.

    Args:
        html_text: Escaped HTML.
        cls: The class of the spans.

    Returns:
        The fragment with its numbers wrapped.
    """
    out, depth = [], 0
    for part in _TAG.split(html_text):
        if part.startswith("<"):
            name = re.match(r"</?\s*([a-zA-Z0-9]+)", part)
            if name and name.group(1).lower() in ("code", "pre"):
                depth += -1 if part.startswith("</") else 1
            out.append(part)
        elif depth > 0:
            out.append(part)
        else:
            out.append(_SCI.sub(lambda m: f'<span class="{cls}">{m.group(0)}</span>', part))
    return "".join(out)
