"""Shared fixtures: scenario files written to a temporary folder, and a CLI runner.

The hypothesis profiles live in :mod:`hypothesis_profiles` (loaded here as a plugin).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from coavoid import Cell, Pair, PlanarArm
from coavoid.scenarios import builtin_scenarios

if TYPE_CHECKING:
    from coavoid.scenarios.build import Setup

pytest_plugins = ["hypothesis_profiles"]

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def paper_text() -> str:
    return builtin_scenarios()["paper-dual-2dof"].read_text()


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m coavoid.cli ARGS`` in a subprocess (as a user would)."""
    return subprocess.run([sys.executable, "-m", "coavoid.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def run_refused(args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """``coavoid run ARGS`` in-process must refuse: exit 2, one ``coavoid: error:`` line on
    stderr, no traceback, no metrics written.  Returns the message."""
    from coavoid.cli import main

    code = main(["run", *args, "--out", str(tmp_path / "out"), "--no-figures"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("coavoid: error:"), err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "metrics.json").exists()
    return err


def campaign_refused(text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """``coavoid campaign`` in-process on the spec ``text`` must refuse: exit 2, one
    ``coavoid: error:`` line on stderr, no traceback, no directory.  Returns the message."""
    from coavoid.cli import main

    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    code = main(["campaign", str(spec), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("coavoid: error:") and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    return err


def central_fd(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:  # noqa: ANN001
    """Central finite differences of ``f`` at ``x``; the last axis of the result is the
    coordinate index (a scalar ``f`` gives the gradient vector)."""
    cols = []
    for k in range(x.shape[0]):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A random rotation matrix (QR of a Gaussian matrix, signs fixed, det +1)."""
    Q, Rr = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(Rr))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def one_link_pair(*, name: str, dt: float, duration: float, q0: tuple[float, float],
                  qd0: tuple[float, float], q_goal: tuple[float, float],
                  base1: tuple[float, float], geometry: str = "end-effector",
                  integrator: str = "rk4", r: float = 0.1,
                  link_radius: float | None = 0.01) -> Setup:
    """Two 1-link planar arms (1 m, 1 kg) without avoidance (``kind = "none"``), arm 0 at
    the origin and arm 1 at ``base1``: the cells of the between-samples tests.  Each pair
    of values is (arm 0, arm 1)."""
    from coavoid.scenarios import loads_scenario
    from coavoid.scenarios.build import build

    arm = 'model = "planar"\nlinks = [1.0]\nmasses = [1.0]\ncom = [0.5]\ninertias = [0.1]\n'
    if link_radius is not None:
        arm += f"link_radius = {link_radius}\n"
    arms = "".join(f"""[[arms]]
{arm}base = [{b[0]}, {b[1]}]
q0 = [{q}]
qd0 = [{v}]
q_goal = [{g}]
""" for b, q, v, g in zip(((0.0, 0.0), base1), q0, qd0, q_goal, strict=True))
    return build(loads_scenario(f"""
name = "{name}"
duration = {duration}
dt = {dt}
integrator = "{integrator}"
[controller]
kind = "none"
kp = 1.0
kv = 0.01
mu_o = inf
[safety]
r = {r}
R = 0.3
geometry = "{geometry}"
{arms}"""))


def three_arm_meeting_cell() -> Cell:
    """Three planar 2-link arms whose hands meet near (2, 0).

    Arm ``a`` comes from the left, ``b`` from the right, ``c`` from above; at
    :data:`MEETING_Q` every hand pair lies within R (0.6 m) of the others and outside r
    (0.1 m).
    """
    arms = [PlanarArm(lengths=[1.0, 1.0], base=[0.0, 0.0, 0.0], name="a"),
            PlanarArm(lengths=[1.0, 1.0], base=[4.3, 0.0, np.pi], name="b"),
            PlanarArm(lengths=[1.0, 1.0], base=[2.15, 2.25, -np.pi / 2], name="c")]
    pairs = [Pair(arm_i=i, arm_j=j, r=0.1, R=0.6, k_a=0.5, delta=0.1)
             for i, j in ((0, 1), (0, 2), (1, 2))]
    return Cell(arms, pairs)


MEETING_Q = np.array([0.05, -0.1, -0.05, 0.1, 0.02, -0.04])
"""The stacked configuration of :func:`three_arm_meeting_cell` where the hands meet."""
