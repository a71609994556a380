"""The event-locating integrator's compiled right-hand side and log
(``coavoid.sim.adaptive_compiled``): the run of ``engine = "auto"`` is the reference's
(``engine = "reference"``, the Python evaluation) -- the same statuses, messages, events
and right-hand-side count, and the same logs -- on a run with a switch and on one that
slides on ``phidot = 0`` (the Filippov equivalent weight)."""

from __future__ import annotations

import numpy as np
import pytest

from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim import adaptive_compiled
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.simulate import RunLog

FIELDS = ("t", "q", "qd", "u", "u_o", "u_a", "u_eps", "phi", "phidot", "W", "V", "Vdot",
          "eps_amp")
TIMING = {"step_time_us", "step_time_p95_us", "wall_time_s"}


def _both(name: str, duration: float, **controller: float) -> tuple:
    scn = load_scenario(name).replace(integrator="adaptive", duration=duration,
                                      **({"controller": controller} if controller else {}))
    return build(scn).simulate(engine="auto"), build(scn).simulate(engine="reference")


@pytest.mark.parametrize(("name", "duration", "controller", "event"), [
    ("paper-dual-2dof", 0.3, {}, "switch:0:"),
    ("mirror-deadlock", 1.0, {"mu_eps": 0.0}, "switch:0:slide"),
])
def test_the_compiled_adaptive_run_is_the_reference(name: str, duration: float,
                                                    controller: dict, event: str) -> None:
    fast, ref = _both(name, duration, **controller)
    assert any(lab.startswith(event) for _, lab in ref.events)  # the case is exercised
    assert (fast.status, fast.message, fast.events) == (ref.status, ref.message, ref.events)
    assert fast.n_rhs == ref.n_rhs
    for field in FIELDS:
        a, b = getattr(fast, field), getattr(ref, field)
        assert a.shape == b.shape, field
        scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
        assert np.max(np.abs(a - b), initial=0.0) <= 1e-12 * scale, field
    m_f, m_r = compute_metrics(fast), compute_metrics(ref)
    for key in set(m_r) - TIMING:
        if isinstance(m_r[key], float):
            assert m_f[key] == pytest.approx(m_r[key], rel=1e-9, abs=1e-12), key
        else:
            assert m_f[key] == m_r[key], key
    assert fast.step_times_us.size >= 1


def test_it_applies_to_the_closed_form_laws_on_planar_cells_only() -> None:
    paper = load_scenario("paper-dual-2dof")
    setup = build(paper)
    assert adaptive_compiled.applies(setup.cell, setup.controller)
    qp = build(paper.replace(controller={"kind": "cbf-qp"}))
    assert not adaptive_compiled.applies(qp.cell, qp.controller)


def test_run_log_extend_appends_and_grows() -> None:
    log = RunLog(2, 1, 1, 1)
    fields = {"q": np.ones((3, 1)), "V": np.arange(3.0)}
    log.extend(np.array([0.0, 0.1, 0.2]), fields)
    log.extend(np.array([0.3]), {"q": np.zeros((1, 1)), "V": np.array([7.0])})
    out = log.arrays()
    assert log.k == 4 and out["t"].tolist() == [0.0, 0.1, 0.2, 0.3]
    assert out["V"].tolist() == [0.0, 1.0, 2.0, 7.0] and out["q"][:, 0].tolist() == [1, 1, 1, 0]
