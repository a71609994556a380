"""The compiled engine against the reference simulator: the same runs, to rounding.

The engine's fast kernels (:mod:`coavoid.sim.engine`, ``kernels="fast"``: fused, plain
sums and LU) compute the reference's quantities in another summation order, so the two
runs have the same statuses, messages and events, metrics equal to 1e-9 relative (1e-12
absolute for those that are rounding noise, zero in exact arithmetic), and
logs close (:data:`LOG_RTOL` relative to each field's scale; measured on the paper,
two-Panda, three-arm and four-arm cases: within 1.1e-13).  With
``kernels="reference"`` the engine runs the reference's own kernels and agrees to
rounding (measured: bit for bit; 1e-9 allows the BLAS dot products another order).
Each case is one where the trajectories do not bifurcate: no symmetric saddle.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from coavoid.errors import InputError
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.engine import LOG_FIELDS, refusal, simulate_compiled
from conftest import one_link_pair

RTOL = 1e-9
LOG_RTOL = 1e-8
METRIC_ATOL = 1e-12  # a metric that is rounding noise (e.g. a power of 1e-15 W) is zero
# wall times and the reference's timing of each controller evaluation differ by nature
UNTIMED = {"wall_time_s", "step_time_us", "step_time_p95_us", "simulator"}


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= RTOL * max(abs(a), abs(b)) + METRIC_ATOL
    return bool(a == b)


def agree(setup: Setup, kernels: str = "fast", **overrides: Any) -> tuple[Any, Any]:
    """Run both engines; assert the same status, message, events, log and metrics.

    The log to :data:`LOG_RTOL` of each field's largest magnitude with the fast kernels,
    to :data:`RTOL` elementwise with the reference's.
    """
    rr = setup.simulate(engine="reference", **overrides)
    if kernels == "fast":
        rc = setup.simulate(engine="compiled", **overrides)
    else:
        sc = setup.scenario
        rc = simulate_compiled(setup.cell, setup.controller, rr.q[0], rr.qd[0],
                               duration=overrides.get("duration", sc.duration),
                               dt=overrides.get("dt", sc.dt), rtol=rr.rtol,
                               stop_on_collision=overrides.get("stop_on_collision", True),
                               kernels=kernels)
    assert (rc.simulator, rr.simulator) == ("compiled", "reference")
    assert rc.status == rr.status and rc.message == rr.message
    assert [e for _, e in rc.events] == [e for _, e in rr.events]
    np.testing.assert_allclose([t for t, _ in rc.events], [t for t, _ in rr.events],
                               rtol=RTOL, atol=0)
    for name in LOG_FIELDS:
        a, b = getattr(rc, name), getattr(rr, name)
        if kernels == "fast":
            scale = float(np.max(np.abs(b), initial=0.0))
            np.testing.assert_allclose(a, b, rtol=0, atol=LOG_RTOL * scale + 1e-300,
                                       err_msg=name)
        else:
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=1e-300, err_msg=name)
    np.testing.assert_allclose(rc.located_min, rr.located_min, rtol=RTOL)
    assert rc.n_rhs == rr.n_rhs
    mc, mr = rc.metrics(), rr.metrics()
    assert mc.keys() == mr.keys()
    bad = {k: (mc[k], mr[k]) for k in mr if k not in UNTIMED and not _close(mc[k], mr[k])}
    assert not bad
    assert mc["simulator"] == "compiled" and mr["simulator"] == "reference"
    assert mc["step_time_us"] > 0  # timed where the compiled loop returns to Python
    return rc, rr


def pass_through(dt: float, *, geometry: str = "end-effector", duration: float = 0.06,
                 base: float = 1.5, a0: float = 0.2) -> Setup:
    """Two mirrored 1-link arms meeting head on at 20 rad/s (as tests/sim/test_outcomes).

    Bases ``base`` apart [m], arm 0 from angle ``a0`` [rad], arm 1 mirrored.
    """
    return one_link_pair(name="pass-through", dt=dt, duration=duration,
                         q0=(a0, math.pi - a0), qd0=(20.0, -20.0),
                         q_goal=(1.5, math.pi - 1.5), base1=(base, 0.0), geometry=geometry)


def test_the_paper_example() -> None:
    rc, _ = agree(build(load_scenario("paper-dual-2dof")), duration=1.0)
    assert rc.status == "ok"


@pytest.mark.parametrize("name", ["paper-dual-2dof", "two-pandas-crossing"])
def test_the_reference_kernels(name: str) -> None:
    """``kernels="reference"``: the reference's own kernels in the compiled loop."""
    agree(build(load_scenario(name)), kernels="reference", duration=0.1)


def test_an_unknown_kernel_is_refused() -> None:
    setup = build(load_scenario("paper-dual-2dof"))
    with pytest.raises(InputError, match="unknown kernels 'exact'"):
        simulate_compiled(setup.cell, setup.controller, np.zeros(4), np.zeros(4),
                          duration=0.01, dt=1e-3, kernels="exact")


def test_two_pandas_crossing_shortened() -> None:
    agree(build(load_scenario("two-pandas-crossing")), duration=0.15)


def test_three_arms_mixed_shortened() -> None:
    agree(build(load_scenario("three-arms-mixed")), duration=0.08)


@pytest.mark.parametrize(("dt", "geometry"), [(1e-2, "end-effector"), (1e-3, "capsules")])
def test_a_crossing_between_samples(dt: float, geometry: str) -> None:
    """At 1 ms as at 10 ms the crossing lies between two samples (a sample inside ``r``
    puts the crossing on the step before it); "capsules": link capsules, the chain kernel."""
    setup = pass_through(dt, geometry=geometry) if geometry == "end-effector" \
        else pass_through(dt, geometry=geometry, base=2.0, a0=-0.5)  # links apart at start
    assert setup.cell.fast == (geometry == "end-effector")
    rc, _ = agree(setup)
    assert rc.status == "collision" and "between samples" in rc.message


def test_a_run_continued_past_a_collision() -> None:
    rc, _ = agree(pass_through(1e-3), stop_on_collision=False)
    assert rc.status == "collision" and "(run continued)" in rc.message
    assert rc.t[-1] == pytest.approx(0.06)


def test_yield_detours() -> None:
    rc, _ = agree(build(load_scenario("four-planar-3link")), duration=1.3)
    labels = [e for _, e in rc.events]
    assert "yield-start:arm1:to:arm0" in labels and "yield-step:arm3" in labels


def test_escalating_detours() -> None:
    """The escalating supervisor's first remedy on the four-arm jam, both engines alike."""
    s = load_scenario("four-planar-3link").replace(controller={"detour_mode": "escalate"})
    rc, _ = agree(build(s), duration=1.3)
    labels = [e for _, e in rc.events]
    assert labels and labels[0].startswith("detour-start:")  # deflect comes first


def test_an_uncertified_run() -> None:
    rc, _ = agree(build(load_scenario("paper-dual-2dof")), dt=1.9e-3, duration=2.0)
    assert rc.status == "uncertified"


def test_auto_picks_the_engine_and_compiled_refuses_clearly() -> None:
    setup = build(load_scenario("paper-dual-2dof"))
    assert setup.simulate(duration=0.01).simulator == "compiled"
    assert setup.simulate(duration=0.01, control_period=2e-3).simulator == "reference"
    with pytest.raises(InputError, match="engine 'compiled' cannot run this setup: it "
                       "integrates with fixed-step RK4 only"):
        setup.simulate(duration=0.01, engine="compiled", integrator="adaptive")
    with pytest.raises(InputError, match="control_period"):
        setup.simulate(duration=0.01, engine="compiled", control_period=2e-3)
    with pytest.raises(InputError, match="unknown engine"):
        setup.simulate(duration=0.01, engine="fast")
    assert refusal(setup.cell, setup.controller) is None


def test_run_engine_option_is_recorded(tmp_path: Any, capsys: Any) -> None:
    """``coavoid run --engine``: the engine used is the metrics' ``simulator``; compiled on
    the MuJoCo plant is refused (exit 2, one line)."""
    import json

    from coavoid.cli import main

    for engine, expect in (("auto", "compiled"), ("reference", "reference")):
        out = tmp_path / engine
        assert main(["run", "paper-dual-2dof", "--engine", engine, "--no-figures", "--set",
                     "duration=0.02", "--out", str(out)]) == 0
        assert json.loads((out / "metrics.json").read_text())["simulator"] == expect
    assert main(["run", "paper-dual-2dof", "--engine", "compiled", "--plant", "mujoco",
                 "--out", str(tmp_path / "m")]) == 2
    assert "--engine compiled runs coavoid's own plant" in capsys.readouterr().err
