"""The compiled location between samples (coavoid.sim.locate) against the reference.

The compiled pair distances equal ``Cell.pair_rates`` bit for bit, the compiled
``locate`` equals the Python ``locate_between`` on Hermite segments, and the compiled
engine, which now locates between samples in its loop, still gives the reference's
runs where the screen fires at many samples, across a crossing and past a collision.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.engine import LOG_FIELDS
from coavoid.sim.locate import (
    PHI_CHAIN,
    PHI_PLANAR,
    locate,
    pair_phi,
)
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.steps import hermite_state, locate_between, suspect_pairs
from conftest import one_link_pair

RTOL = 1e-12
UNTIMED = {"wall_time_s", "step_time_us", "step_time_p95_us", "simulator"}


def _cells() -> list[tuple[Any, int, tuple, tuple]]:
    """A planar end-effector cell and a chain cell with capsule pairs (and their kinds)."""
    planar = build(load_scenario("paper-dual-2dof")).cell
    chain = build(load_scenario("three-arms-mixed")).cell
    assert planar.fast and not chain.fast and chain._chain is not None
    return [(planar, PHI_PLANAR, planar.kernel_args(), None),
            (chain, PHI_CHAIN, None, chain._chain)]


@pytest.mark.parametrize("which", [0, 1])
def test_pair_distances_equal_pair_rates_bit_for_bit(which: int) -> None:
    cell, kind, pargs, cargs = _cells()[which]
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.uniform(-math.pi, math.pi, cell.n_dof)
        qd = rng.normal(size=cell.n_dof)
        for k in range(cell.n_pairs):
            ref = float(cell.pair_rates(q, qd, np.array([k]))[0][0])
            assert pair_phi(kind, q, k, pargs, cargs) == ref


@pytest.mark.parametrize("which", [0, 1])
def test_compiled_locate_equals_the_python_one(which: int) -> None:
    """On Hermite segments through the pair's minimum, with and without a crossing."""
    cell, kind, pargs, cargs = _cells()[which]
    rng = np.random.default_rng(7)
    dt = 0.05
    crossings = 0
    for _ in range(4):
        q0 = rng.uniform(-math.pi, math.pi, cell.n_dof)
        qd0 = rng.normal(size=cell.n_dof) * 4.0
        q1 = q0 + dt * qd0
        qd1 = qd0 + rng.normal(size=cell.n_dof)
        for k in range(cell.n_pairs):
            phi0 = float(cell.pair_rates(q0, qd0, np.array([k]))[0][0])
            phi1 = float(cell.pair_rates(q1, qd1, np.array([k]))[0][0])

            def phi_at(s: float, k: int = k, ends: tuple = (q0, qd0, q1, qd1)) -> float:
                q, qd = hermite_state(ends[0], ends[1], ends[2], ends[3], dt, s)
                return float(cell.pair_rates(q, qd, np.array([k]))[0][0])

            low = min(phi_at(s) for s in np.linspace(0.0, 1.0, 21))
            # far below; through the minimum; between the two ends (phi1 <= r: a crossing)
            for r in (min(phi0, phi1) - 1.0, 0.5 * (low + min(phi0, phi1)),
                      0.5 * (phi0 + phi1)):
                if not r < phi0:  # a suspect is clear at the step's start
                    continue
                ref = locate_between(phi_at, phi0, phi1, r)
                got = locate(kind, pargs, cargs, k, phi0, phi1, r, q0, qd0, q1, qd1, dt)
                np.testing.assert_array_equal(np.array(got), np.array(ref))
                crossings += math.isfinite(ref[2])
    assert crossings > 0  # some segments cross r


def agree(setup: Setup, **overrides: Any) -> Any:
    """Both engines: the same status, message, events, log, located minima and metrics."""
    rc = setup.simulate(engine="compiled", **overrides)
    rr = setup.simulate(engine="reference", **overrides)
    assert (rc.simulator, rr.simulator) == ("compiled", "reference")
    assert (rc.status, rc.message) == (rr.status, rr.message)
    assert [e for _, e in rc.events] == [e for _, e in rr.events]
    np.testing.assert_allclose([t for t, _ in rc.events], [t for t, _ in rr.events],
                               rtol=RTOL, atol=0)
    for name in LOG_FIELDS:
        np.testing.assert_allclose(getattr(rc, name), getattr(rr, name), rtol=RTOL,
                                   atol=1e-300, err_msg=name)
    assert rc.located_min is not None and rr.located_min is not None
    np.testing.assert_allclose(rc.located_min, rr.located_min, rtol=RTOL, atol=0)
    mc, mr = compute_metrics(rc), compute_metrics(rr)
    assert mc.keys() == mr.keys()
    for key in mr:
        if key in UNTIMED:
            continue
        a, b = mc[key], mr[key]
        if isinstance(a, float) and isinstance(b, float) and not (a == b or (
                math.isnan(a) and math.isnan(b))):
            assert abs(a - b) <= RTOL * max(abs(a), abs(b)), key
        elif not isinstance(a, float):
            assert a == b, key
    assert len(rc.step_times_us) >= 1
    return rc


def grazing(gap: float, dt: float = 1e-3) -> Setup:
    """Two 1-link arms whose end effectors slide past each other ``gap`` [m] beyond ``r``.

    Bases ``2 + r + gap`` apart, both turning at 1 rad/s: the tips move in opposite
    directions along nearly parallel lines, so the distance stays within the screen's
    reach of ``r`` (the tangential speed) for some 30 samples at 1 ms.
    """
    return one_link_pair(name="grazing", dt=dt, duration=0.1, q0=(-0.05, math.pi - 0.05),
                         qd0=(1.0, 1.0), q_goal=(0.05, math.pi + 0.05),
                         base1=(2.1 + gap, 0.0))


def _suspect_samples(setup: Setup, res: Any) -> int:
    """Samples after which :func:`suspect_pairs` picks some pair (the reference's screen)."""
    sts = [setup.cell.state(q, qd) for q, qd in zip(res.q, res.qd, strict=True)]
    sp = [np.hypot(s.phidot, s.tangent @ s.qd) for s in sts]
    return sum(suspect_pairs(a.phi, va, b.phi, vb, setup.cell.r, res.dt).shape[0] > 0
               for a, va, b, vb in zip(sts[:-1], sp[:-1], sts[1:], sp[1:], strict=True))


@pytest.mark.parametrize("gap", [2e-4, -2e-4])
def test_the_screen_firing_at_many_samples(gap: float) -> None:
    """Located at every sample of the slide; with ``gap < 0`` the minimum crosses r
    between two samples (and the run goes on past it)."""
    setup = grazing(gap)
    rc = agree(setup, stop_on_collision=False)
    assert _suspect_samples(setup, rc) >= 20
    assert np.isfinite(rc.located_min).all()
    assert (rc.status == "collision") == (gap < 0)


def _pass_through_setup(geometry: str, stop: bool) -> tuple[Setup, dict[str, Any]]:
    """The head-on pass of ``test_engine.pass_through`` (its module loaded from its file)."""
    import importlib.util
    import pathlib

    spec = importlib.util.spec_from_file_location(
        "_test_engine", pathlib.Path(__file__).with_name("test_engine.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if geometry == "end-effector":
        setup = mod.pass_through(1e-3, duration=0.06)
    else:
        setup = mod.pass_through(1e-3, geometry=geometry, base=2.0, a0=-0.5)
    return setup, {"stop_on_collision": stop}


@pytest.mark.parametrize("geometry", ["end-effector", "capsules"])
@pytest.mark.parametrize("stop", [True, False])
def test_a_crossing_and_a_run_continued(geometry: str, stop: bool) -> None:
    setup, kw = _pass_through_setup(geometry, stop)
    rc = agree(setup, **kw)
    assert rc.status == "collision" and "between samples" in rc.message
    assert ("(run continued)" in rc.message) == (not stop)
    if not stop:  # the run went on past many samples inside r
        assert rc.t[-1] == pytest.approx(setup.scenario.duration)
        assert (rc.phi <= setup.cell.r).any(axis=1).sum() > 5
