"""The detour supervisor's bookkeeping in the controller states persists between samples.

Besides its goal switches (labelled events) the supervisor changes ``z`` without an event:
an arm's "reached its goal once" flag, the stall timer it resets after a stall that found
no remedy, an arm's stage and record.  Every simulator writes such a change back, so the
next sample's supervisor sees it (they once kept only labelled changes: the flag was never
set, priority yielding ranked every arm as not yet arrived, and the compiled engine, whose
trigger then stayed True, returned to Python at nearly every sample).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from coavoid import CooperativeController
from coavoid.control.base import supervisor_changed
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.metrics import compute_metrics


def _recording(monkeypatch: pytest.MonkeyPatch) -> list[tuple[float, Any, Any, list[str]]]:
    calls: list[tuple[float, Any, Any, list[str]]] = []
    original = CooperativeController.supervise

    def record(self: CooperativeController, t: float, st: Any, out: Any, z: Any) -> Any:
        z_in = np.array(z, copy=True)
        z_new, labels = original(self, t, st, out, z)
        calls.append((t, z_in, np.array(z_new, copy=True), list(labels)))
        return z_new, labels

    monkeypatch.setattr(CooperativeController, "supervise", record)
    return calls


def _setup() -> Any:
    sc = load_scenario("mirror-deadlock")
    return build(sc.replace(duration=4.0, controller=dict(detour_mode="escalate",
                                                          detour_step=0.5)))


def test_supervisor_changed() -> None:
    z = np.zeros(3)
    assert not supervisor_changed(z, z)
    assert not supervisor_changed(z, z.copy())
    assert supervisor_changed(z, np.array([0.0, 1.0, 0.0]))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_change_without_an_event_reaches_the_next_sample(monkeypatch: pytest.MonkeyPatch,
                                                          engine: str) -> None:
    setup = _setup()
    calls = _recording(monkeypatch)
    res = setup.simulate(engine=engine)
    assert res.simulator == engine
    # safe and arrived; the built-in is `uncertified` on 1 ms RK4 (the 2-cycle of its
    # stall, docs/math.md), which is not what this test is about
    assert res.status in ("ok", "uncertified"), res.message
    assert compute_metrics(res)["convergence_time"] is not None
    quiet = [i for i, (_, z_in, z_out, labels) in enumerate(calls)
             if not labels and supervisor_changed(z_in, z_out)]
    assert quiet, "the run never changed z without an event (nothing to check)"
    for i in quiet:
        if i + 1 < len(calls):
            _, z_out = calls[i][0], calls[i][2]
            z_next = calls[i + 1][1]
            # the supervisor's own slots are piecewise constant between samples: the next
            # call sees them as they were written (the stall timers and filters evolve)
            ctrl = setup.controller
            for a, s in enumerate(ctrl.cell.slices):
                m = s.stop - s.start
                zb = ctrl._zb(a)
                np.testing.assert_array_equal(z_next[zb + m + 1:zb + 2 * m + 6],
                                              z_out[zb + m + 1:zb + 2 * m + 6])
    if engine == "compiled":  # the trigger lets the loop run on once the flag is set
        assert len(calls) < 0.05 * res.t.shape[0], len(calls)
