"""The HTML report (coavoid.output.html, ``coavoid report``): kinds, status, metrics, claims,
figures, escaping, the reproducing command, the CLI lines, and a render of every kind in
headless Chromium (5 launches: each one dumps the DOM and takes a screenshot; the last
renders the comparison in a narrow window, where its numbers must stay on one line and its
wide table must scroll)."""

from __future__ import annotations

import base64
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from coavoid.cli import main
from coavoid.errors import InputError
from coavoid.output.format import format_value
from coavoid.output.html import detect_kind, reproduce_command, write_report
from coavoid.scenarios.io import parse_scenario
from coavoid.sim.metrics import SPEC_KEYS
from conftest import ROOT

DEMO = ROOT / "docs" / "campaigns" / "demo"
REPRODUCTION = ROOT / "docs" / "reproduction"

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


class _Doc(HTMLParser):
    """The cells with a data-key (per table id), the images, the scripts and every text."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: dict[str, list[tuple[str, str, str]]] = {}
        self.imgs: list[dict[str, str]] = []
        self.scripts = 0
        self.links: list[str] = []
        self.by_id: dict[str, str] = {}
        self.body: dict[str, str] = {}
        self._table = ""
        self._open: list[tuple[str, dict[str, str], list[str]]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "table":
            self._table = a.get("id", "")
        if tag == "img":
            self.imgs.append(a)
        if tag == "script":
            self.scripts += 1
        if tag == "body":
            self.body = a
        for key in ("src", "href"):
            if key in a:
                self.links.append(a[key])
        if tag in ("td", "strong", "pre", "p", "h1"):
            self._open.append((tag, a, []))

    def handle_endtag(self, tag: str) -> None:
        if self._open and self._open[-1][0] == tag:
            _, a, text = self._open.pop()
            s = "".join(text)
            if tag == "td" and "data-key" in a:
                self.cells.setdefault(self._table, []).append(
                    (a["data-key"], a.get("data-value", ""), s))
            if "id" in a:
                self.by_id[a["id"]] = s

    def handle_data(self, data: str) -> None:
        for _, _, text in self._open:
            text.append(data)


def _parse(text: str) -> _Doc:
    doc = _Doc()
    doc.feed(text)
    return doc


def _check_metrics(doc: _Doc, metrics: dict[str, Any]) -> None:
    """Every SPEC key shown once, its text and its exact value equal to metrics.json's."""
    cells = {k: (v, t) for k, v, t in doc.cells["metrics"]}
    assert set(SPEC_KEYS) <= set(cells), set(SPEC_KEYS) - set(cells)
    for key in SPEC_KEYS:
        exact, text = cells[key]
        want = metrics[key]
        assert json.loads(exact) == want, (key, exact, want)
        if isinstance(want, bool):
            assert text == ("yes" if want else "no"), (key, text)
        elif isinstance(want, float) and math.isfinite(want):
            # 4 significant digits, the rule of every report (the exact value is above)
            assert float(text) == float(f"{want:.3e}"), (key, text)
            assert text == format_value(want), (key, text)
        elif isinstance(want, float):
            assert text == {"nan": "NaN", "inf": "inf", "-inf": "-inf"}[str(want)], (key, text)
        elif want is None:
            assert text == "n/a"
        else:
            assert text == str(want), (key, text)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("reports")
    ok = base / "run-ok"
    col = base / "run-collision"
    cmp_ = base / "comparison"
    assert main(["run", "paper-dual-2dof", "--out", str(ok), "--set", "duration=1.0"]) == 0
    assert main(["run", "paper-dual-2dof", "--out", str(col), "--controller", "none",
                 "--set", "duration=0.5"]) == 0
    assert main(["compare", "paper-dual-2dof", "--controllers", "cooperative,none",
                 "--out", str(cmp_), "--duration", "1", "--quiet"]) == 0
    camp = base / "campaign"
    shutil.copytree(DEMO, camp)
    (camp / "report.html").unlink(missing_ok=True)
    rep = base / "reproduction"
    shutil.copytree(REPRODUCTION, rep)
    (rep / "report.html").unlink(missing_ok=True)
    return {"run": ok, "collision": col, "comparison": cmp_, "campaign": camp,
            "reproduction": rep}


# --------------------------------------------------------------------------- content


def test_kinds_are_detected(dirs: dict[str, Path]) -> None:
    assert detect_kind(dirs["run"]) == "run"
    assert detect_kind(dirs["collision"]) == "run"
    assert detect_kind(dirs["comparison"]) == "comparison"
    assert detect_kind(dirs["campaign"]) == "campaign"
    assert detect_kind(dirs["reproduction"]) == "reproduction"
    assert detect_kind(ROOT / "docs" / "campaigns" / "gain-sweep") == "campaign"
    with pytest.raises(InputError, match="not a coavoid output directory"):
        detect_kind(ROOT / "docs")
    with pytest.raises(InputError, match="no such directory"):
        detect_kind(ROOT / "no-such-dir")


def test_run_report_has_every_metric_and_is_self_contained(dirs: dict[str, Path]) -> None:
    d = dirs["run"]
    path = d / "report.html"  # written by `coavoid run`
    assert path.is_file()
    text = path.read_text()
    doc = _parse(text)
    metrics = json.loads((d / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["converged"]
    _check_metrics(doc, metrics)
    assert doc.body["data-level"] == "ok"
    assert doc.by_id["status-text"] == "OK"
    # every PNG of the directory, embedded, decodable back to the same bytes
    pngs = sorted(p.name for p in d.glob("*.png"))
    assert len(pngs) >= 4
    assert sorted(i["data-file"] for i in doc.imgs) == pngs
    for img in doc.imgs:
        assert img["src"].startswith("data:image/png;base64,")
        data = base64.b64decode(img["src"].split(",", 1)[1])
        assert data == (d / img["data-file"]).read_bytes()
        assert img["alt"]
    # nothing from outside the file, no script
    assert doc.scripts == 0
    assert all(link.startswith(("data:", "#")) for link in doc.links), doc.links
    assert not re.search(r"https?://", text)
    # the scenario is shown as a scenario file that runs as it is: the same scenario
    shown = doc.by_id["scenario-text"]
    assert not shown.lstrip().startswith("{")
    assert parse_scenario(tomllib.loads(shown)).to_dict() == json.loads(
        (d / "scenario.json").read_text())


def test_collision_and_nan_runs_are_never_a_success(dirs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    doc = _parse((dirs["collision"] / "report.html").read_text())
    metrics = json.loads((dirs["collision"] / "metrics.json").read_text())
    assert metrics["status"] == "collision"
    _check_metrics(doc, metrics)
    assert doc.body["data-level"] == "fail"
    assert doc.by_id["status-text"] == "COLLISION"
    # a run that says "ok" but has a NaN metric, or collided, fails too
    for change, headline in (({"max_torque": math.nan}, "NON-FINITE METRICS"),
                             ({"collided": True}, "COLLISION"),
                             ({"status": "diverged"}, "DIVERGED")):
        d = tmp_path / headline.replace(" ", "-")
        shutil.copytree(dirs["run"], d)
        m = {**json.loads((d / "metrics.json").read_text()), **change}
        (d / "metrics.json").write_text(json.dumps(m))  # NaN is written as NaN
        page = _parse(write_report(d).read_text())
        assert page.body["data-level"] == "fail", change
        assert page.by_id["status-text"] == headline


def test_text_from_the_files_is_escaped(dirs: dict[str, Path], tmp_path: Path) -> None:
    d = tmp_path / "run"
    shutil.copytree(dirs["run"], d)
    m = json.loads((d / "metrics.json").read_text())
    m["message"] = '<script>alert("x")</script> & <b>'
    (d / "metrics.json").write_text(json.dumps(m))
    s = json.loads((d / "scenario.json").read_text())
    s["description"] = "<img src=http://example.com/x.png>"
    (d / "scenario.json").write_text(json.dumps(s))
    text = write_report(d, tmp_path / "elsewhere" / "r.html").read_text()
    assert "<script>" not in text and "<img src=http" not in text and "<b>" not in text
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &lt;b&gt;" in text
    assert _parse(text).scripts == 0


def test_run_command_reproduces_the_scenario(dirs: dict[str, Path], tmp_path: Path) -> None:
    d = dirs["collision"]
    command = reproduce_command(d)
    assert command == (f"coavoid run paper-dual-2dof --out {shlex.quote(str(d))} "
                       "--set duration=0.5 --controller none")
    args = shlex.split(command)[1:]
    args[args.index("--out") + 1] = str(tmp_path / "again")
    assert main([*args, "--no-figures"]) == 0
    assert json.loads((tmp_path / "again" / "scenario.json").read_text()) == \
        json.loads((d / "scenario.json").read_text())
    assert reproduce_command(dirs["run"]).endswith("--set duration=1.0")


def test_comparison_report(dirs: dict[str, Path]) -> None:
    d = dirs["comparison"]
    doc = _parse((d / "report.html").read_text())
    summary = json.loads((d / "summary.json").read_text())
    rows = summary["rows"]
    cells = doc.cells["metrics"]
    assert len(cells) == len(rows) * (len(SPEC_KEYS) - 1)  # status is its own column
    per_row = len(SPEC_KEYS) - 1
    for n, row in enumerate(rows):
        for key, exact, _ in cells[n * per_row:(n + 1) * per_row]:
            assert json.loads(exact) == row[key], (row["controller"], key)
    # `none` collides: listed in the banner, while the cooperative law is the subject
    none = next(r for r in rows if r["controller"] == "none")
    assert none["status"] == "collision"
    text = (d / "report.html").read_text()
    assert "paper-dual-2dof / none: collision" in text
    assert "baseline run(s) failed" in doc.by_id["status-text"]
    # the claims table: one row per verdict of summary.json, in order
    verdicts = re.findall(r'<td class="verdict [a-z]+">([^<]*)</td>', text)
    assert verdicts == [c["verdict"] for c in summary["claims"]]
    assert len(doc.imgs) == len(list(d.glob("*.png")))
    assert doc.by_id["command-text"] == shlex.join(
        ["coavoid", "compare", "paper-dual-2dof", "--controllers", "cooperative,none",
         "--out", str(d), "--duration", "1.0"])


def test_campaign_and_reproduction_reports(dirs: dict[str, Path]) -> None:
    d = dirs["campaign"]
    text = write_report(d).read_text()
    doc = _parse(text)
    summary = json.loads((d / "summary.json").read_text())
    coop = summary["controllers"]["cooperative"]
    lo, hi = coop["convergence"]["ci95"]
    assert f"{100 * coop['convergence']['rate']:.2f} % [{100 * lo:.2f}, {100 * hi:.2f}]" in text
    assert len(doc.imgs) == len(summary["figures"])
    assert doc.by_id["command-text"].startswith("coavoid campaign demo --out ")
    # `none` collides in the demo; the cooperative law does not: named, not hidden
    assert summary["controllers"]["none"]["collision"]["k"] > 0
    assert re.search(r"none: \d+ simulated, \d+ collided", text)

    d = dirs["reproduction"]
    text = write_report(d).read_text()
    doc = _parse(text)
    summary = json.loads((d / "summary.json").read_text())
    for claim in summary["claims"]:
        assert claim["claim"].replace("&", "&amp;").replace("<", "&lt;") \
            .replace(">", "&gt;").replace('"', "&quot;") in text
    assert len(doc.imgs) == len(list((d / "figures").glob("*.png")))
    coop = next((k, v, t) for k, v, t in doc.cells["metrics"] if k == "min_distance")
    assert json.loads(coop[1]) == summary["paper"]["none"]["min_distance"]


def test_cli_report_lines_and_refusals(dirs: dict[str, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x" / "page.html"
    assert main(["report", str(dirs["collision"]), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"report: {out.absolute().as_uri()}"] and out.is_file()
    camp = tmp_path / "camp"
    shutil.copytree(DEMO, camp)
    assert main(["summarize", str(camp)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"wrote {camp / 'summary.md'}"
    assert lines[-1] == f"report: {(camp / 'report.html').absolute().as_uri()}"
    for bad in (tmp_path, tmp_path / "missing"):
        assert main(["report", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("coavoid: error:") and \
            "Traceback" not in err
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metrics.json").write_text("{")
    assert main(["report", str(tmp_path / "broken")]) == 2
    assert "cannot read it as JSON" in capsys.readouterr().err


# --------------------------------------------------------------------------- browser

CHECK = ("<script>window.addEventListener('load',function(){var im=document.images,n=0;"
         "for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)n++;}"
         "var p=document.createElement('p');p.id='img-check';"
         "p.textContent='loaded '+n+' of '+im.length;document.body.appendChild(p);"
         # numbers laid out on more than one line, and tables cut at their box's edge
         "var nums=document.querySelectorAll('td.num, span.num'),wrapped=0;"
         "for(var i=0;i<nums.length;i++){var r=document.createRange();"
         "r.selectNodeContents(nums[i]);if(r.getClientRects().length>1)wrapped++;}"
         "var ts=document.querySelectorAll('table'),cut=0,scrolls=0;"
         "for(var i=0;i<ts.length;i++){var box=ts[i].parentElement;"
         "var over=ts[i].getBoundingClientRect().right>box.getBoundingClientRect().right+1;"
         "var can=getComputedStyle(box).overflowX=='auto'&&box.scrollWidth>box.clientWidth;"
         "if(can)scrolls++;if(over&&!can)cut++;}"
         "var de=document.documentElement;if(de.scrollWidth>de.clientWidth)cut++;"
         "var q=document.createElement('p');q.id='layout-check';"
         "q.textContent='numbers '+nums.length+' wrapped '+wrapped+' cut '+cut+"
         "' scrolling '+scrolls;document.body.appendChild(q);});"
         "</script>")
_LAYOUT = re.compile(r"numbers (\d+) wrapped (\d+) cut (\d+) scrolling (\d+)")


def _chromium() -> str:
    found = shutil.which("chromium") or ("/usr/bin/chromium"
                                          if os.path.exists("/usr/bin/chromium") else None)
    if found is None:
        if os.environ.get("COAVOID_SKIP_BROWSER") == "1":
            pytest.skip("COAVOID_SKIP_BROWSER=1: headless Chromium test skipped")
        pytest.fail("Chromium is not installed (the HTML reports are tested in headless "
                    "Chromium): run `apt-get install -y chromium` (make test does), or set "
                    "COAVOID_SKIP_BROWSER=1 to skip this test", pytrace=False)
    return found


def _render(chromium: str, page: Path, shot: Path, profile: Path, width: int = 1280) -> str:
    """One launch: the DOM after load, and a ``width`` x 2000 screenshot."""
    proc = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", f"--window-size={width},2000",
         f"--screenshot={shot}", "--dump-dom", page.absolute().as_uri()],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_reports_render_in_headless_chromium(dirs: dict[str, Path], tmp_path: Path) -> None:
    if os.environ.get("COAVOID_SKIP_BROWSER") == "1":
        pytest.skip("COAVOID_SKIP_BROWSER=1: headless Chromium test skipped")
    chromium = _chromium()
    from PIL import Image

    expect = {"collision": ("fail", "COLLISION"), "comparison": ("ok", "OK: "),
              "campaign": ("ok", "OK: "), "reproduction": ("ok", "OK: ")}
    for kind, (level, headline) in expect.items():
        d = dirs[kind]
        report = d / "report.html" if (d / "report.html").is_file() else write_report(d)
        page = tmp_path / f"{kind}.html"  # the report with a probe that counts decoded images
        page.write_text(report.read_text().replace("</body>", CHECK + "</body>"))
        shot = tmp_path / f"{kind}.png"
        dom = _render(chromium, page, shot, tmp_path / "profile")
        doc = _parse(dom)
        n = len(doc.imgs)
        assert n >= 3, kind
        assert doc.by_id.get("img-check") == f"loaded {n} of {n}", (kind, doc.by_id.get(
            "img-check"))
        assert doc.body["data-level"] == level, kind
        assert doc.by_id["status-text"].startswith(headline), (kind, doc.by_id["status-text"])
        if kind == "collision":
            _check_metrics(doc, json.loads((d / "metrics.json").read_text()))
        img = Image.open(shot).convert("RGB")
        assert img.size == (1280, 2000), kind
        colours = img.resize((160, 250)).getcolors(maxcolors=100_000)
        assert colours is not None and len(colours) > 200, kind  # not a blank page
        # the banner's colour is on the screen near the top: red for a failure
        banner = {"fail": (0xff, 0xe5, 0xe3), "ok": (0xe6, 0xf6, 0xea)}[level]
        top = img.crop((0, 0, 1280, 400))
        hits = sum(c for c, rgb in top.getcolors(maxcolors=1_000_000) or []
                   if max(abs(a - b) for a, b in zip(rgb, banner, strict=True)) <= 2)
        assert hits > 20_000, (kind, hits)
        layout = _LAYOUT.fullmatch(doc.by_id["layout-check"])
        assert layout is not None, doc.by_id["layout-check"]
        assert int(layout[1]) > 0 and int(layout[2]) == 0 and int(layout[3]) == 0, \
            (kind, layout[0])
    # in a narrow window the comparison's wide table scrolls, its numbers stay whole
    page = tmp_path / "comparison.html"
    dom = _render(chromium, page, tmp_path / "narrow.png", tmp_path / "profile", width=560)
    layout = _LAYOUT.fullmatch(_parse(dom).by_id["layout-check"])
    assert layout is not None
    assert int(layout[1]) > 10 and int(layout[2]) == 0 and int(layout[3]) == 0, layout[0]
    assert int(layout[4]) >= 1, layout[0]


# --------------------------------------------------------------------------- readability


class _Visible(HTMLParser):
    """The text a reader sees (attributes, scripts and styles left out), and the headers."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.text: list[str] = []
        self.headers: dict[str, list[str]] = {}
        self._skip = 0
        self._table = ""
        self._th: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag in ("script", "style"):
            self._skip += 1
        if tag == "table":
            self._table = dict(attrs).get("id") or ""
        if tag == "th":
            self._th = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("script", "style"):
            self._skip -= 1
        if tag == "th" and self._th is not None:
            self.headers.setdefault(self._table, []).append("".join(self._th))
            self._th = None

    def handle_data(self, data: str) -> None:
        if not self._skip:
            self.text.append(data)
        if self._th is not None:
            self._th.append(data)


def _visible(path: Path) -> _Visible:
    v = _Visible()
    v.feed(path.read_text(encoding="utf-8"))
    return v


def test_reports_show_tables_and_files_not_json(dirs: dict[str, Path]) -> None:
    """No report shows a JSON dump: values are cells or definition lists, and scenarios
    and campaigns are shown as the TOML files a user writes."""
    json_like = re.compile(r'[{\[]\s*"[^"\n]*"\s*:')
    for kind in ("run", "collision", "comparison", "campaign", "reproduction"):
        d = dirs[kind]
        path = d / "report.html" if (d / "report.html").is_file() else write_report(d)
        text = "".join(_visible(path).text)
        assert not json_like.search(text), (kind, json_like.search(text))
    # a mapping metric is a definition list, with the pair names as its terms
    d = dirs["run"]
    m = json.loads((d / "metrics.json").read_text())
    assert isinstance(m["min_distance_per_pair"], dict) and m["min_distance_per_pair"]
    html = (d / "report.html").read_text()
    for name, value in m["min_distance_per_pair"].items():
        assert f"<dt>{name}</dt><dd>{format_value(value)}</dd>" in html


def test_report_headers_have_units(dirs: dict[str, Path]) -> None:
    from coavoid.output.format import METRIC_HEADERS

    heads = _visible(dirs["comparison"] / "report.html").headers["metrics"]
    assert heads == ["scenario", "controller", "status",
                     *(METRIC_HEADERS[k] for k in SPEC_KEYS if k != "status")]
    units = [h for h in heads if re.search(r"\[[^\]]+\]$", h)]
    assert {"min distance [m]", "at t [s]", "final error [rad]", "converged at [s]",
            "max ‖u‖∞ [N m]", "step median [µs]"} <= set(units)
    assert "energy ∫‖u‖² [N² m² s]" in heads
