"""The gains are checked when they are made (ArmGains) and when a controller is built
(its ArmGains per arm and the cell's pair values), against the ranges of
:mod:`coavoid.control.options` (issue 13 item 6)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

import coavoid
from coavoid.control import options
from coavoid.control.gains import ArmGains
from coavoid.errors import InputError
from coavoid.model.cell import Cell, Pair

FIELDS = [f.name for f in dataclasses.fields(ArmGains)]


def bad_values(bound: options.Bound) -> list[Any]:
    """Values outside ``bound``: NaN, below, at the bound when it is strict, +inf when it
    is not allowed, -inf, and things that are not numbers."""
    vals: list[Any] = [math.nan, bound.low - 1.0, -math.inf, "1.0", None, True]
    if bound.strict:
        vals.append(bound.low)
    if not bound.inf:
        vals.append(math.inf)
    return vals


def test_every_gain_has_a_range_and_the_defaults_are_in_it() -> None:
    assert set(options.ARM_GAIN_BOUNDS) == set(FIELDS)
    defaults = ArmGains()  # the paper's section 5.1 values
    for name, bound in options.ARM_GAIN_BOUNDS.items():
        v = getattr(defaults, name)
        assert v is None or bound.admits(v), name
    for name, default in (("r", options.R_COLLISION), ("R", options.R_DETECTION),
                          ("k_a", options.K_A), ("delta", options.DELTA)):
        assert options.PAIR_GAIN_BOUNDS[name].admits(default)


@pytest.mark.parametrize("name", [n for n in FIELDS if n != "k_v_joints"])
def test_a_gain_out_of_range_is_refused_by_name(name: str) -> None:
    bound = options.ARM_GAIN_BOUNDS[name]
    for v in bad_values(bound):
        with pytest.raises(InputError, match=rf"^{name}(: expected a number| must be )") as exc:
            ArmGains(**{name: v})
        assert "\n" not in str(exc.value)
    # the edges of the range are accepted, and stored as floats
    edge = bound.low if not bound.strict else bound.low + 1e-300
    assert getattr(ArmGains(**{name: edge}), name) == edge
    assert type(getattr(ArmGains(**{name: int(bound.low) + 1}), name)) is float
    if bound.inf:
        assert getattr(ArmGains(**{name: math.inf}), name) == math.inf


def test_per_joint_damping_is_checked_value_by_value() -> None:
    assert ArmGains(k_v_joints=[1, 2.5]).k_v_joints == (1.0, 2.5)
    assert ArmGains(k_v_joints=np.array([3.0])).k_v_joints == (3.0,)
    for bad, where in (([1.0, 0.0], "k_v_joints\\[1\\]"), ([math.nan], "k_v_joints\\[0\\]"),
                       ([-2.0, 1.0], "k_v_joints\\[0\\]"), (5.0, "k_v_joints"),
                       ("12", "k_v_joints")):
        with pytest.raises(InputError, match=rf"^{where}"):
            ArmGains(k_v_joints=bad)


def paper_cell(**pair: float) -> Cell:
    """The paper's two arms with one end-effector pair of the given values (the Cell
    itself checks only ``0 < r < R``)."""
    s = coavoid.paper_example()
    values = {"r": 0.1, "R": 0.6, "k_a": 0.5, "delta": 0.1, **pair}
    return Cell(s.cell.arms, [Pair(arm_i=0, arm_j=1, name="tips", **values)])


def build_every_kind(cell: Cell) -> list[tuple[str, str]]:
    """Build every kind on ``cell``; return (kind, message) of each refusal."""
    goal = coavoid.paper_example().q_goal
    out = []
    for kind in options.CONTROLLER_KINDS:
        opts = {"control_period": 0.01} if kind == options.MPC_KIND else {}
        try:
            coavoid.make_controller(cell, kind, q_goal=goal, **opts)
        except InputError as exc:
            out.append((kind, str(exc)))
    return out


@pytest.mark.parametrize("pair, name", [
    ({"k_a": -0.5}, "k_a"), ({"k_a": 0.0}, "k_a"), ({"k_a": math.nan}, "k_a"),
    ({"delta": 0.0}, "delta"), ({"delta": -0.1}, "delta"), ({"delta": math.inf}, "delta"),
    ({"R": math.inf}, "R"),
])
def test_every_kind_refuses_pair_values_out_of_range(pair: dict[str, float], name: str) -> None:
    refusals = build_every_kind(paper_cell(**pair))
    assert [k for k, _ in refusals] == list(options.CONTROLLER_KINDS)
    for _, msg in refusals:
        assert msg.startswith(f"pair tips: {name} must be "), msg


def test_every_kind_refuses_r_at_or_above_r_detection() -> None:
    with pytest.raises(InputError, match="0 < r < R"):
        coavoid.make_cell(coavoid.paper_example().cell.arms, r=0.6, R=0.6)
    with pytest.raises(InputError, match="k_a must be finite and > 0"):
        coavoid.make_cell(coavoid.paper_example().cell.arms, k_a=-1.0)
    cell = paper_cell()
    cell.r[0] = 0.7  # the arrays the controllers read, changed after the cell was built
    refusals = build_every_kind(cell)
    assert [k for k, _ in refusals] == list(options.CONTROLLER_KINDS)
    assert all(msg.startswith("pair tips: need r < R") for _, msg in refusals), refusals
    assert build_every_kind(paper_cell()) == []  # and the valid cell builds


@pytest.mark.parametrize("gain", ["k_p", "k_v", "mu_o", "rho", "mu_eps", "k_eps"])
def test_make_controller_names_a_bad_scalar_gain(gain: str) -> None:
    s = coavoid.paper_example()
    with pytest.raises(InputError, match=rf"^{gain} must be ") as exc:
        coavoid.make_controller(s.cell, q_goal=s.q_goal, **{gain: -1.0})
    assert "got -1.0" in str(exc.value)


def test_gains_that_are_not_one_armgains_per_arm_are_refused() -> None:
    s = coavoid.paper_example()
    for gains in ((ArmGains(),), (ArmGains(), {"k_p": 1.0}), 3):
        for kind in options.CLOSED_FORM_KINDS + (options.CBF_QP_KIND,):
            with pytest.raises(InputError, match=r"^gains: "):
                coavoid.make_controller(s.cell, kind, q_goal=s.q_goal, gains=gains)


@pytest.mark.parametrize("option, value", [
    ("eta", -1.0), ("eta", math.nan), ("detour_step", math.inf), ("detour_step", -0.1),
    ("detour_timeout", 0.0), ("detour_tol", math.nan), ("w_eps", -1.0),
])
def test_closed_form_options_out_of_range_are_refused(option: str, value: float) -> None:
    s = coavoid.paper_example()
    with pytest.raises(InputError, match=option):
        coavoid.make_controller(s.cell, q_goal=s.q_goal, **{option: value})


@pytest.mark.parametrize("option, value", [
    ("torque_weight", math.nan), ("margin", -1.0), ("torque_limit", math.nan),
    ("accept_violation", -1.0), ("warm_tolerance", math.nan), ("substeps", 1.5),
    ("max_iter", 0), ("control_period", math.inf), ("control_period", "fast"),
])
def test_mpc_options_out_of_range_are_refused(option: str, value: Any) -> None:
    s = coavoid.paper_example()
    opts = {"control_period": 0.01, option: value}
    with pytest.raises(InputError, match=rf"^mpc {option}"):
        coavoid.make_controller(s.cell, options.MPC_KIND, q_goal=s.q_goal, **opts)


def test_the_api_page_states_the_ranges_of_options() -> None:
    """The table of ``docs/api.md`` gives every gain the range of
    :data:`~coavoid.control.options.ARM_GAIN_BOUNDS` / ``PAIR_GAIN_BOUNDS``."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[2] / "docs" / "api.md").read_text(encoding="utf-8")
    table = text[text.index("| gains | valid range |"):].split("\n\n")[0].splitlines()[2:]
    stated: dict[str, str] = {}
    for row in table:
        names, valid = (c.strip() for c in row.strip("|").split("|"))
        for name in re.findall(r"`(\w+)`", names):
            stated[name] = valid
    bounds = {**options.ARM_GAIN_BOUNDS, **options.PAIR_GAIN_BOUNDS}
    assert {n: str(b) for n, b in bounds.items()} == stated
