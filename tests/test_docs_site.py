"""The documentation site builds, strictly, and shows what the code is.

The site is built once per module with ``mkdocs build --strict`` (mkdocs.yml at the repo
root, hooks in ``tools/docs_hooks.py``); the tests then read the built HTML:

* the commands page lists every subcommand and option of ``coavoid.cli.make_parser()``;
* the API reference renders the docstrings of the main objects;
* no page links to a file or an anchor that the site does not have;
* the scenario-format page documents every key of every table of the schema, with the
  defaults of the dataclasses, and nothing else;
* the benchmark page summarises every committed ``benchmarks/results/*.json``;
* nothing is loaded from the network (no web fonts, no CDN);
* every Markdown table renders as a table (no ``| a | b |`` line left as text), and the
  report tables keep their numbers on one line and scroll when wide.

The build is not timed: a timed test on a shared machine fails for the machine's load.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import math
import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

from coavoid.cli import make_parser
from coavoid.control import options
from coavoid.scenarios import schema

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@dataclasses.dataclass
class Build:
    site: Path
    returncode: int
    output: str


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Build:
    site = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    return Build(site, proc.returncode, proc.stdout + proc.stderr)


class _Page(HTMLParser):
    """Links, ids, headings and visible text of one HTML page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.links: list[str] = []
        self.ids: set[str] = set()
        self.text: list[str] = []
        #: the visible text outside <pre> and <code>
        self.prose: list[str] = []
        self._skip = 0
        self._code = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(str(a["id"]))
        if a.get("name") and tag == "a":
            self.ids.add(str(a["name"]))
        for key in ("href", "src"):
            if a.get(key) and not (tag == "link" and key == "href" and "canonical" in
                                   (a.get("rel") or "")):
                self.links.append(str(a[key]))
        if tag in ("script", "style"):
            self._skip += 1
        if tag in ("pre", "code"):
            self._code += 1

    def handle_endtag(self, tag: str) -> None:
        if tag in ("script", "style") and self._skip:
            self._skip -= 1
        if tag in ("pre", "code") and self._code:
            self._code -= 1

    def handle_data(self, data: str) -> None:
        if not self._skip:
            self.text.append(data)
            if not self._code:
                self.prose.append(data)


def _page(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def _words(text: str) -> str:
    """Lower-case alphanumeric words joined by single spaces (markup-blind comparison)."""
    return " ".join(re.findall(r"[a-z0-9]+", text.lower()))


def _html(build: Build, page: str) -> Path:
    return build.site / page / "index.html" if page else build.site / "index.html"


# --------------------------------------------------------------------------- the build


def test_strict_build_succeeds(build: Build) -> None:
    assert build.returncode == 0, build.output[-4000:]
    assert "WARNING" not in build.output, build.output[-4000:]
    for page in ("", "quickstart", "math", "scenarios", "commands", "reference",
                 "benchmarks", "reproduction/report", "baselines", "mpc", "batch"):
        assert _html(build, page).is_file(), page


def test_large_generated_data_stay_out_of_the_site(build: Build) -> None:
    assert list(DOCS.rglob("*.parquet")), "the test expects committed parquet parts in docs/"
    assert not list(build.site.rglob("*.parquet"))
    assert not list(build.site.rglob("*.csv"))


def test_site_loads_nothing_from_the_network(build: Build) -> None:
    """No web fonts, no CDN scripts or styles: the site works offline."""
    remote = re.compile(r"<(?:script|link|img)\b[^>]*\b(?:src|href)=\"(?:https?:)?//", re.I)
    for html in build.site.rglob("*.html"):
        text = html.read_text(encoding="utf-8")
        assert not remote.search(text), html.relative_to(build.site)
        assert "fonts.googleapis" not in text, html.relative_to(build.site)


def test_math_page_shows_the_corrections(build: Build) -> None:
    text = _words(" ".join(_page(_html(build, "math")).text))
    assert "correction 1" in text
    # the true distance rate, as the page writes it in plain-text math
    assert "φ̇_k = g_ki q̇_i + g_kj q̇_j" in (build.site / "math" / "index.html").read_text(
        encoding="utf-8")


# --------------------------------------------------------------------------- commands


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def test_commands_page_lists_every_subcommand_and_option(build: Build) -> None:
    page = _page(_html(build, "commands"))
    text = " ".join(page.text)
    parser = make_parser()
    subs = _subcommands(parser)
    assert len(subs) >= 8
    for name, sub in subs.items():
        assert f"coavoid-{name}" in page.ids, name
        for action in sub._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert option in text, (name, option)
            if not action.option_strings and action.help:
                assert _words(action.help) in _words(text), (name, action.dest)
    # and nothing that the parser does not have
    listed = {i[len("coavoid-"):] for i in page.ids if i.startswith("coavoid-")}
    assert listed == set(subs)
    helps = {a.dest: a.help for a in parser._subparsers._group_actions[0]._choices_actions}
    for name, help_text in helps.items():
        assert _words(help_text) in _words(text), name


# --------------------------------------------------------------------------- API reference


def _sphinx_text(doc: str) -> str:
    """``:role:`~a.b.C``` as Sphinx shows it: ``C`` (``a.b.C`` without the tilde)."""
    return re.sub(r":(?:py:)?[a-z]+:`(~?)([^`]*)`",
                  lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), doc)


def _first_sentence(obj: object) -> str:
    doc = _sphinx_text(inspect.getdoc(obj) or "")
    first = doc.split("\n\n")[0]
    return _words(first.split(". ")[0])


def test_api_reference_renders_docstrings(build: Build) -> None:
    from coavoid import CooperativeController, simulate
    from coavoid.control.cbf_qp.controller import CbfQpController
    from coavoid.control.mpc.controller import MpcController
    from coavoid.model.cell import Cell
    from coavoid.scenarios import load_scenario
    from coavoid.sim.batch import run_compiled
    from coavoid.sim.metrics import compute_metrics

    expected = {
        "reference/cell": [Cell],
        "reference/control": [CooperativeController, CbfQpController, MpcController],
        "reference/sim": [simulate, run_compiled],
        "reference/metrics": [compute_metrics],
        "reference/scenarios": [load_scenario, schema.ControllerSpec],
    }
    for page, objects in expected.items():
        html = _html(build, page).read_text(encoding="utf-8")
        assert ":::" not in html, page
        text = _words(" ".join(_page(_html(build, page)).text))
        for obj in objects:
            sentence = _first_sentence(obj)
            assert len(sentence.split()) >= 4, obj
            assert sentence in text, (page, obj)
    cell = _words(" ".join(_page(_html(build, "reference/cell")).text))
    assert "no term can land in the wrong joint columns" in cell


# --------------------------------------------------------------------------- links


def test_api_reference_shows_no_sphinx_roles(build: Build) -> None:
    """The docstrings' ``:class:`~a.b.C``` roles render as the code span ``C``."""
    pages = sorted((build.site / "reference").rglob("index.html"))
    assert len(pages) >= 8
    role = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj|const):\s*\S")
    for path in pages:
        text = " ".join(_page(path).text)
        assert not role.search(text), (path, role.search(text))
    cell = " ".join(_page(_html(build, "reference/cell")).text)
    assert "~coavoid." not in cell


def test_api_reference_renders_math_blocks(build: Build) -> None:
    """A docstring's ``.. math::`` block shows as a formula, without the directive."""
    pages = sorted((build.site / "reference").rglob("index.html"))
    html = {path: path.read_text() for path in pages}
    assert not [path for path, text in html.items() if ".. math::" in text]
    assert any('<pre class="formula">' in text for text in html.values())


def test_no_page_links_to_a_missing_file_or_anchor(build: Build) -> None:
    pages = {p: _page(p) for p in build.site.rglob("*.html")}
    assert len(pages) > 20
    checked = 0
    for path, page in pages.items():
        if path.name == "404.html":
            continue  # served from any depth, so its links are absolute by design
        for link in page.links:
            parts = urlsplit(link)
            if parts.scheme or parts.netloc or link.startswith(("mailto:", "data:")):
                continue
            target = path if not parts.path else (path.parent / unquote(parts.path)).resolve()
            if target.is_dir():
                target = target / "index.html"
            assert target.is_file(), f"{path.relative_to(build.site)} links to {link}"
            assert build.site.resolve() in target.resolve().parents, link
            if parts.fragment and target.suffix == ".html" and target in pages:
                assert unquote(parts.fragment) in pages[target].ids, \
                    f"{path.relative_to(build.site)} links to {link}: no such anchor"
            checked += 1
    assert checked > 100


_MD_LINK = re.compile(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def test_docs_links_stay_inside_docs() -> None:
    """The rule: a file outside docs/ is named by its path from the repo root, never linked
    (the site holds docs/ only)."""
    for md in DOCS.rglob("*.md"):
        text = re.sub(r"```.*?```", "", md.read_text(encoding="utf-8"), flags=re.S)
        text = re.sub(r"`[^`\n]*`", "", text)
        for target in _MD_LINK.findall(text):
            if urlsplit(target).scheme or target.startswith("#"):
                continue
            resolved = (md.parent / unquote(target.split("#")[0])).resolve()
            assert DOCS.resolve() in resolved.parents, f"{md.relative_to(ROOT)}: {target}"


# --------------------------------------------------------------------------- scenarios


_SECTIONS = {
    "## Top level": (schema.Scenario, {"controller", "safety", "arms", "plant"}),
    "## `[controller]`": (schema.ControllerSpec, set()),
    "## `[safety]`": (schema.SafetySpec, set()),
    "### `[[safety.pairs]]`": (schema.PairSpec, set()),
    "## `[[arms]]`": (schema.ArmSpec, set()),
    "### `[[arms.capsules]]`": (schema.CapsuleSpec, set()),
    "## `[plant]`": (schema.PlantSpec, set()),
}


def _section_rows(text: str, heading: str) -> dict[str, str]:
    """{key: default cell} of the first table after ``heading``."""
    start = text.index(heading + "\n")
    body = text[start + len(heading):]
    stop = re.search(r"\n#{2,3} ", body)
    body = body[: stop.start()] if stop else body
    rows = {}
    for line in body.splitlines():
        m = re.match(r"\| `([a-z_0-9A-Z]+)` \| ([^|]*) \|", line)
        if m:
            rows[m.group(1)] = m.group(2).strip()
    return rows


def _default(field: dataclasses.Field[object]) -> object:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def test_scenario_page_documents_every_key_with_its_default() -> None:
    text = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    compared = 0
    for heading, (cls, excluded) in _SECTIONS.items():
        rows = _section_rows(text, heading)
        keys = {f.name for f in dataclasses.fields(cls)
                if f.metadata.get("toml", True) and f.name not in excluded}
        assert set(rows) == keys, (heading, set(rows) ^ keys)
        for f in dataclasses.fields(cls):
            if f.name not in rows:
                continue
            cell = rows[f.name]
            default = _default(f)
            if cell == "required":
                assert default is dataclasses.MISSING, (heading, f.name)
                continue
            m = re.fullmatch(r"`([^`]+)`", cell)
            if not m:
                continue  # a default described in words (a dependent one)
            ref = re.fullmatch(r"(controller|safety)\.([a-zA-Z_]+)", m.group(1))
            if ref:  # inherited from another table: that key must exist there
                owner = schema.ControllerSpec if ref[1] == "controller" else schema.SafetySpec
                assert ref[2] in {g.name for g in dataclasses.fields(owner)}, (heading, cell)
                assert f.default is None or f.default == (), (heading, f.name)
                compared += 1
                continue
            documented = tomllib.loads(f"x = {m.group(1)}")["x"]
            value = list(default) if isinstance(default, tuple) else default
            if isinstance(value, float) and math.isinf(value):
                assert documented == value, (heading, f.name)
            else:
                assert documented == value, (heading, f.name, documented, value)
            compared += 1
    assert compared > 40


def test_scenario_page_lists_every_choice() -> None:
    text = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    for choices in (options.CONTROLLER_KINDS, options.QP_SOLVERS, options.CBF_WEIGHTS,
                    options.KP_READINGS, options.DEADLOCK_DETECTORS, options.DETOUR_MODES,
                    options.GEOMETRIES, options.INTEGRATORS, options.PLANT_ENGINES,
                    options.MUJOCO_INTEGRATORS, options.GRAVITY_COMPENSATIONS):
        for value in choices:
            assert f'`"{value}"`' in text, value


# --------------------------------------------------------------------------- benchmarks


def test_benchmark_page_summarises_every_results_file(build: Build) -> None:
    page = _page(_html(build, "benchmarks"))
    text = " ".join(page.text)
    results = sorted((ROOT / "benchmarks" / "results").glob("*.json"))
    assert results
    for path in results:
        assert path.stem in page.ids, path.name
        data = json.loads(path.read_text(encoding="utf-8"))
        assert isinstance(data, dict)
    # one known figure, formatted as the page formats it
    step = json.loads((ROOT / "benchmarks" / "results" / "step.json").read_text())
    median = step["controller_evaluation"]["cooperative"]["median_us"]
    assert f"{median:.4g} µs" in text


# --------------------------------------------------------------------------- tables

#: a line of visible text that is a Markdown table row (3 pipes or more, first and last
#: character a pipe) or a separator row: a table that did not render
_RAW_ROW = re.compile(r"^\s*\|(?:[^|\n]*\|){2,}\s*$")
_RAW_SEPARATOR = re.compile(r"\|\s*:?-{3,}:?\s*\|")


def _raw_table_lines(text: str) -> list[str]:
    return [line for line in text.splitlines()
            if _RAW_ROW.match(line) or _RAW_SEPARATOR.search(line)]


def test_raw_table_lines_are_recognised() -> None:
    """The detector of the next test finds the broken tables it is meant to find."""
    import markdown

    from coavoid.output.format import markdown_table

    broken = "| run | max |u| |\n|---|---|\n| a | 1 |"
    page = _Page()
    page.feed(markdown.markdown(broken, extensions=["tables"]))
    assert _raw_table_lines("".join(page.prose))
    fixed = markdown_table([{"run": "a", "u": 1.0}], [("run", "run"), ("u", "max |u|")])
    page = _Page()
    page.feed(markdown.markdown(fixed, extensions=["tables"]))
    assert not _raw_table_lines("".join(page.prose))
    assert "max |u|" in page.text


def test_every_table_renders(build: Build) -> None:
    """No page shows a Markdown table as raw text (outside code): every cell was escaped."""
    pages = sorted(build.site.rglob("*.html"))
    assert len(pages) > 20
    broken = {}
    for path in pages:
        lines = _raw_table_lines("".join(_page(path).prose))
        if lines:
            broken[str(path.relative_to(build.site))] = lines[0][:160]
    assert not broken, broken
    # the generated reports render their tables
    html = _html(build, "comparison/comparison").read_text(encoding="utf-8")
    assert html.count("<table>") >= 10
    assert "max ‖u‖∞ [N m]" in " ".join(_page(_html(build, "comparison/comparison")).text)


def test_report_numbers_stay_on_one_line_and_tables_scroll(build: Build) -> None:
    """Every number in scientific notation of a table is in a no-wrap span, and the style
    sheet makes wide tables scroll."""
    sci = re.compile(r"\d[eE][-+]\d")
    html = _html(build, "comparison/comparison").read_text(encoding="utf-8")
    tables = re.findall(r"<table\b.*?</table>", html, re.S)
    assert tables and any(sci.search(t) for t in tables)
    for table in tables:
        bare = re.sub(r'<span class="num">[^<]*</span>', "", table)
        assert not sci.search(re.sub(r"<[^>]*>", " ", bare)), table[:200]
    css = (build.site / "stylesheets" / "extra.css").read_text(encoding="utf-8")
    assert re.search(r"span\.num\s*\{[^}]*white-space:\s*nowrap", css)
    assert re.search(r"table:not\(\[class\]\)\s*\{[^}]*overflow-x:\s*auto", css)
    assert "stylesheets/extra.css" in html
