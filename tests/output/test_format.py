"""One number format, one Markdown cell and one pair label for every report
(coavoid.output.format; the pair names of coavoid.scenarios.build)."""

from __future__ import annotations

import math
import re

import markdown
import pytest

from coavoid.output.format import (
    METRIC_HEADERS,
    format_value,
    header,
    markdown_cell,
    markdown_table,
    nobreak_numbers,
)
from coavoid.sim.metrics import SPEC_KEYS


@pytest.mark.parametrize("x, text", [
    (None, "n/a"), (True, "yes"), (False, "no"), (0.0, "0"), (-0.0, "0"), (7, "7"),
    (123456789, "123456789"), (0.14710420767575058, "0.1471"), (0.753, "0.753"),
    (1234.5678, "1235"), (9999.4, "9999"), (9999.5, "1.000e+04"), (12345.0, "1.234e+04"),
    (3.36403e-14, "3.364e-14"), (0.001, "0.001"), (0.000999, "9.990e-04"),
    (-2.5e-7, "-2.500e-07"), (math.nan, "NaN"), (math.inf, "inf"), (-math.inf, "-inf"),
    ("ok", "ok"),
])
def test_one_number_format(x: object, text: str) -> None:
    assert format_value(x) == text


def test_floats_keep_four_significant_digits() -> None:
    """Whatever the magnitude, the text reads back as the value rounded to 4 digits."""
    for e in range(-20, 20):
        for mantissa in (1.0, 1.23456, 4.99999, 9.87654, -3.14159):
            x = mantissa * 10.0 ** e
            text = format_value(x)
            assert float(text) == float(f"{x:.3e}"), (x, text)
            fixed = 1e-3 <= abs(float(text)) < 1e4
            assert ("e" in text) != fixed, (x, text)


def test_containers_are_items_not_json() -> None:
    assert format_value({"left": 0.351210536, "right": None}) == "left: 0.3512; right: n/a"
    assert format_value([1.0, 2.5e-9]) == "1, 2.500e-09"
    assert format_value({}) == "none"
    np = pytest.importorskip("numpy")
    assert format_value(np.float64(3.36403e-14)) == "3.364e-14"
    assert format_value(np.int64(3)) == "3"


def test_markdown_cells_never_split_a_row() -> None:
    assert markdown_cell("max |u| [N m]") == r"max \|u\| [N m]"
    assert markdown_cell("already \\| escaped") == "already \\| escaped"
    assert markdown_cell("a `x|y` code span") == "a `x|y` code span"
    assert markdown_cell("two\nlines") == "two lines"
    assert markdown_cell(3.36403e-14) == "3.364e-14"
    rows = [{"run": "a|b", "u": 1.0e4, "ev": "integral of |u|^2\nand `p|q`"},
            {"run": "c", "u": None}]
    table = markdown_table(rows, [("run", "run"), ("u", "max |u|"), ("ev", "")])
    html = markdown.markdown(table, extensions=["tables"])
    assert html.count("<tr>") == 3
    cells = re.findall(r"<t[hd]>(.*?)</t[hd]>", html)
    assert cells == ["run", "max |u|", "ev", "a|b", "1.000e+04",
                     "integral of |u|^2 and <code>p|q</code>", "c", "n/a", "n/a"]


def test_every_contract_key_has_a_header() -> None:
    for key in SPEC_KEYS:
        assert key in METRIC_HEADERS, key
    assert header("min_distance") == "min distance [m]"
    assert header("control_energy").endswith("[N² m² s]")
    assert header("no_such_key") == "no such key"


def test_numbers_in_html_are_kept_whole() -> None:
    text = ('a 3.364e-14 rad; <code>1e-3</code> <td data-value="1e-14">-2.5E+07</td> '
            "v1e-3 0.5 <pre>2e-9</pre>")
    out = nobreak_numbers(text)
    assert out == ('a <span class="num">3.364e-14</span> rad; <code>1e-3</code> '
                   '<td data-value="1e-14"><span class="num">-2.5E+07</span></td> '
                   "v1e-3 0.5 <pre>2e-9</pre>")


def test_pairs_are_named_by_their_links() -> None:
    """A pair of fitted capsules is named arm:link-arm:link, the URDF's link names."""
    from coavoid.scenarios import load_scenario
    from coavoid.scenarios.build import build

    cell = build(load_scenario("two-pandas-crossing")).cell
    names = cell.pair_names()
    assert len(set(names)) == len(names) == cell.n_pairs
    links = {f.name for f in cell.arms[0].model.frames}
    for name in names:
        left, right = name.split("-")
        for side, arm in ((left, "left"), (right, "right")):
            arm_name, link = side.split(":")
            assert arm_name == arm and link in links, name
    assert "left:panda_link4-right:panda_link4" in names
    assert not any("body" in n for n in names)
