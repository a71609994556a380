"""The fixed-step RK4 converges to the event-located solution at its order (issue 13 item 13).

A tolerance wider than the error it bounds proves nothing; the ratio of the errors at two
steps, one half the other, is 2^p for a method of order p once the step is small enough,
and no other error behaves so.  Measured here on the paper example's first 40 ms, before
the avoidance engages (phi > R: the closed-loop right-hand side is smooth there; at the
switch phi = R its derivative jumps, and RK4 is not of order 4 across it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build

WINDOW = 0.04  # s; the avoidance engages at 0.044 s
STEPS = (2.5e-4, 1.25e-4, 6.25e-5)  # each half the one before


@pytest.fixture(scope="module")
def smooth_window():  # noqa: ANN201
    return build(dataclasses.replace(load_scenario("paper-dual-2dof"), duration=WINDOW))


def test_rk4_error_against_the_event_located_solution_shrinks_at_fourth_order(
        smooth_window) -> None:  # noqa: ANN001
    # Radau at rtol 1e-10: its own error (measured 7e-14 rad against rtol 1e-12) is far
    # below the smallest RK4 error measured here (1.4e-9 rad)
    ref = smooth_window.simulate(integrator="adaptive", rtol=1e-10, atol=1e-12)
    assert ref.status == "ok"
    errors = []
    for dt in STEPS:
        run = smooth_window.simulate(dt=dt)
        assert run.status == "ok"
        assert not np.any(run.u_a), "the window must end before the avoidance engages"
        every = round(ref.t[1] / dt)
        q = run.q[::every]
        assert q.shape == ref.q.shape
        np.testing.assert_allclose(run.t[::every], ref.t, atol=1e-12)
        errors.append(float(np.abs(q - ref.q).max()))
    assert errors[-1] > 1e-11  # still well above the reference's error
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:], strict=False)]
    # measured 4.22 and 4.11 (the coarsest step is not quite asymptotic yet)
    for p in orders:
        assert 3.6 < p < 4.4, (errors, orders)
