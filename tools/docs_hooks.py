"""MkDocs hooks of the coavoid site (``hooks:`` in mkdocs.yml).

Two pages are partly generated at build time, so that they cannot drift from the code:

* ``commands.md``: every subcommand of ``coavoid`` with its help, usage and options, read
  from the argparse parser ``coavoid.cli.make_parser()``. A command added to the parser
  appears on the page at the next build.
* ``benchmarks.md``: every committed ``benchmarks/results/*.json``, with the machine it was
  measured on, its timings (median, p95) and its ratios and targets.

The docstrings are written with Sphinx cross-reference roles
(``:class:`~coavoid.model.cell.State```),
which mkdocstrings renders as Markdown, leaving the role's name before the code span;
:func:`on_page_content` drops the role and, for the ``~`` form, shows the last component,
as Sphinx would.

Each page holds a marker line (``MARKERS`` below) that the hook replaces; a page without its
marker fails the build, so the generated part cannot be lost silently.

The package is imported from the tree being built (``src/`` beside mkdocs.yml), not from
whatever ``coavoid`` happens to be installed.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

COMMANDS_MARKER = "<!-- generated: coavoid commands -->"
BENCHMARKS_MARKER = "<!-- generated: benchmark results -->"
MARKERS = {"commands.md": COMMANDS_MARKER, "benchmarks.md": BENCHMARKS_MARKER}

_ROOT: Path | None = None


def on_config(config: Any) -> Any:
    global _ROOT
    _ROOT = Path(config.config_file_path).resolve().parent
    src = str(_ROOT / "src")
    if src not in sys.path:
        sys.path.insert(0, src)
    # drop a coavoid imported earlier in this process (``mkdocs serve`` rebuilds), so that
    # the page shows the parser as it is now
    for name in [m for m in sys.modules if m == "coavoid" or m.startswith("coavoid.")]:
        del sys.modules[name]
    return config


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    uri = page.file.src_uri
    marker = MARKERS.get(uri)
    if marker is None:
        return markdown
    if marker not in markdown:
        raise RuntimeError(f"docs/{uri}: the marker line {marker!r} is missing")
    if uri == "commands.md":
        from coavoid.cli import make_parser

        columns = os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "90"  # argparse wraps usage to the terminal: make it fixed
        try:
            generated = commands_markdown(make_parser())
        finally:
            if columns is None:
                del os.environ["COLUMNS"]
            else:
                os.environ["COLUMNS"] = columns
    else:
        assert _ROOT is not None
        generated = benchmarks_markdown(_ROOT)
    return markdown.replace(marker, generated)


#: A Sphinx role left in front of a rendered code span: ``:class:<code>~a.b.C</code>``.
SPHINX_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj|const):"
                         r"<code>(~?)([^<]*)</code>")


def _role(m: re.Match[str]) -> str:
    target = m.group(2)
    if m.group(1):
        target = target.rsplit(".", 1)[-1]
    return f"<code>{target}</code>"


MATH_BLOCK = re.compile(r"<p>\.\. math::</p>\s*<pre><code>(.*?)</code></pre>", re.S)
"""A docstring's ``.. math::`` directive as mkdocstrings renders it: a paragraph with the
directive's name, then the formula as a code block."""


def on_page_content(html: str, page: Any, config: Any, files: Any) -> str:
    """Sphinx roles in the rendered docstrings become plain code spans, and ``.. math::``
    blocks become formula blocks (the site has no math renderer: the formulas are Unicode
    text, shown as a display block without the directive's name)."""
    html = MATH_BLOCK.sub(lambda m: f'<pre class="formula"><code>{m.group(1)}</code></pre>',
                          html)
    return SPHINX_ROLE.sub(_role, html)


# --------------------------------------------------------------------------- commands


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return " ".join(text.split()).replace("|", "\\|")


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return None


def subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, help, parser) of every subcommand, in the parser's order."""
    sub = _subparsers(parser)
    if sub is None:
        return []
    helps = {a.dest: a.help or "" for a in sub._choices_actions}
    return [(name, helps.get(name, ""), p) for name, p in sub.choices.items()]


def _metavar(action: argparse.Action, default: str) -> str:
    metavar = action.metavar
    if isinstance(metavar, tuple):
        return " ".join(metavar)
    return metavar or default


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if action.option_strings:
            name = ", ".join(action.option_strings)
            if action.nargs != 0:
                metavar = _metavar(action, action.dest.upper())
                if action.choices is not None:
                    metavar = "{" + ",".join(map(str, action.choices)) + "}"
                name += f" {metavar}"
        else:
            name = _metavar(action, action.dest)
        notes = []
        if action.required and action.option_strings:
            notes.append("required")
        if action.choices is not None:
            notes.append("one of " + ", ".join(f"`{c}`" for c in action.choices))
        if action.nargs in ("+", "*"):
            notes.append("one or more" if action.nargs == "+" else "zero or more")
        if isinstance(action, argparse._AppendAction):
            notes.append("repeatable")
        if action.default not in (None, False, argparse.SUPPRESS) and action.nargs != 0:
            notes.append(f"default `{action.default}`")
        help_text = action.help if action.help not in (None, argparse.SUPPRESS) else ""
        rows.append(f"| `{_cell(name)}` | {_cell(str(help_text))} | {_cell('; '.join(notes))} |")
    return rows


def commands_markdown(parser: argparse.ArgumentParser, level: int = 2) -> str:
    """Markdown for every subcommand of ``parser`` (recursively for nested subcommands)."""
    out: list[str] = []
    if level == 2:
        out += ["```text", parser.format_usage().strip(), "```", ""]
        rows = _option_rows(parser)
        if rows:
            out += ["| option | meaning | notes |", "| --- | --- | --- |", *rows, ""]
    for _name, help_text, sub in subcommands(parser):
        anchor = "-".join(sub.prog.split())
        out += [f"{'#' * level} `{sub.prog}` {{#{anchor}}}", ""]
        if help_text:
            stop = "" if help_text.endswith(".") else "."
            out += [help_text[0].upper() + help_text[1:] + stop, ""]
        if sub.description:
            out += [sub.description, ""]
        out += ["```text", sub.format_usage().strip(), "```", ""]
        rows = _option_rows(sub)
        if rows:
            out += ["| argument | meaning | notes |", "| --- | --- | --- |", *rows, ""]
        if _subparsers(sub) is not None:
            out.append(commands_markdown(sub, level + 1))
    return "\n".join(out)


# --------------------------------------------------------------------------- benchmarks

_MACHINE_KEYS = ("commit", "cpu", "cpu_count", "machine", "python", "numpy", "numba",
                 "coavoid")
_TIMINGS = (("median_us", "p95_us", "µs"), ("median_s", "p95_s", "s"),
            ("runs_per_min_median", "runs_per_min_min", "runs/min"))


def _fmt(x: Any) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _label(item: Any, index: int) -> str:
    if isinstance(item, dict):
        for key in ("name", "scenario", "arms"):
            if key in item and not isinstance(item[key], (dict, list)):
                return f"{key}={item[key]}"
    return str(index)


def _walk(node: Any, path: str, timings: list[str], ratios: list[str], targets: list[str]) -> None:
    if isinstance(node, list):
        for n, item in enumerate(node):
            if isinstance(item, (dict, list)):
                _walk(item, f"{path}[{_label(item, n)}]", timings, ratios, targets)
        return
    if not isinstance(node, dict):
        return
    for median, spread, unit in _TIMINGS:
        if isinstance(node.get(median), (int, float)):
            second = node.get(spread)
            spread_name = "p95" if spread.startswith("p95") else "min"
            samples = node.get("n", node.get("runs_per_repeat", ""))
            tail = "".join(f", {q} {_fmt(node[f'{q}_us'])} {unit}" for q in ("p99", "max")
                           if unit == "µs" and isinstance(node.get(f"{q}_us"), (int, float)))
            timings.append(f"| `{_cell(path)}` | {_fmt(node[median])} {unit} | "
                           f"{spread_name} {_fmt(second)} {unit}{tail} | {_fmt(samples)} |")
            break
    for key, value in node.items():
        sub = f"{path}.{key}" if path else key
        if isinstance(value, (dict, list)):
            _walk(value, sub, timings, ratios, targets)
        elif path.rsplit(".", 1)[-1] == "targets":
            targets.append(f"| {_cell(key)} | {_fmt(value)} |")
        elif (key.startswith("ratio") or path.rsplit(".", 1)[-1].startswith("ratio")) \
                and isinstance(value, (int, float)) and not isinstance(value, bool):
            ratios.append(f"| `{_cell(sub)}` | {_fmt(value)} |")


def _script_summary(root: Path, stem: str) -> tuple[str, str]:
    for name in (f"bench_{stem}.py", f"{stem}.py"):
        script = root / "benchmarks" / name
        if script.is_file():
            doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or ""
            return f"benchmarks/{name}", doc.split("\n\n")[0].replace("\n", " ")
    return "", ""


def benchmarks_markdown(root: Path) -> str:
    """One section per ``benchmarks/results/*.json``: machine, timings, ratios, targets."""
    out: list[str] = []
    results = sorted((root / "benchmarks" / "results").glob("*.json"))
    if not results:
        raise RuntimeError("no benchmarks/results/*.json to summarise")
    for path in results:
        data = json.loads(path.read_text(encoding="utf-8"))
        out += [f"## `{path.stem}`", ""]
        script, summary = _script_summary(root, path.stem)
        if summary:
            out += [summary, ""]
        if script:
            out += [f"Written by `python {script} --out benchmarks/results/{path.name}`.", ""]
        machine = dict(data.get("machine", {})) if isinstance(data.get("machine"), dict) else {}
        machine.update({k: data[k] for k in _MACHINE_KEYS
                        if k in data and not isinstance(data[k], (dict, list))})
        shown = [f"{k} `{machine[k]}`" for k in _MACHINE_KEYS if machine.get(k) not in (None, "")]
        if shown:
            out += ["Measured with " + ", ".join(shown) + ".", ""]
        sticks = data.get("yardsticks")
        if isinstance(sticks, dict):
            out += ["Yardsticks measured in the same run (per call, median / p95): " + ", ".join(
                f"{k} {_fmt(v.get('median_ns'))} / {_fmt(v.get('p95_ns'))} ns"
                for k, v in sticks.items() if isinstance(v, dict)) + ".", ""]
        timings: list[str] = []
        ratios: list[str] = []
        targets: list[str] = []
        _walk(data, "", timings, ratios, targets)
        if timings:
            out += ["| measurement | median | spread | samples |", "| --- | --- | --- | --- |",
                    *timings, ""]
        if ratios:
            out += ["| ratio | value |", "| --- | --- |", *ratios, ""]
        if targets:
            out += ["| target | met or value |", "| --- | --- |", *targets, ""]
    return "\n".join(out)
