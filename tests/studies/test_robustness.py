"""The robustness settings of the MuJoCo plant (``[plant]``, issue 5): validation, the
direction in which each one moves a run, ``coavoid run --plant mujoco`` and the contact
counts of the built-in scenarios, and ``coavoid robustness``.

Runs are short (0.3 to 4 s simulated) on the paper's planar arms unless a test says
otherwise; the long built-in scenarios are cut short where stated.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from coavoid.cli import main
from coavoid.output.files import run_metrics
from coavoid.plant import mujoco_sim
from coavoid.scenarios import (
    GRAVITY_COMPENSATIONS,
    MUJOCO_INTEGRATORS,
    PlantSpec,
    Scenario,
    builtin_scenarios,
    load_scenario,
    parse_scenario,
)
from coavoid.scenarios.build import build
from coavoid.sim.metrics import SPEC_KEYS, compute_metrics
from coavoid.sim.simulate import SimulationResult

PAPER = "paper-dual-2dof"


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario(PAPER)


def mujoco(s: Scenario, duration: float, controller: dict | None = None,
           **plant: object) -> SimulationResult:
    """``s`` on the MuJoCo plant with the ``[plant]`` keys ``plant``."""
    return build(s.replace(duration=duration, controller=controller or {},
                           plant={"engine": "mujoco", **plant})).run()


def soft(s: Scenario) -> Scenario:
    """The paper's arms under gains 100x softer (stiffness kp^2 = 100, kv = 20), where a
    disturbance of a few N m moves them visibly."""
    return s.replace(controller={"kp": 10.0, "kv": 20.0})


def v_rise(res: SimulationResult) -> float:
    """Total rise of the logged V (the energy a disturbance injected, plus integration
    error): sum of its positive increments."""
    dV = np.diff(res.V)
    return float(dV[dV > 0].sum())


def deviation(a: SimulationResult, b: SimulationResult) -> float:
    k = min(a.t.shape[0], b.t.shape[0])
    return float(np.abs(a.q[:k] - b.q[:k]).max())


# --- validation -------------------------------------------------------------------------

BAD = [
    ("engine", '"ode"', "plant.engine"),
    ("integrator", '"leapfrog"', "plant.integrator"),
    ("gravity_compensation", '"sometimes"', "plant.gravity_compensation"),
    ("continue_after_collision", "-1.0", "plant.continue_after_collision"),
    ("mass_factor", "0.0", "plant.mass_factor"),
    ("mass_factor", "[1.0]", "plant.mass_factor"),
    ("mass_factor", "[1.0, -2.0]", "plant.mass_factor"),
    ("mass_factor", "nan", "plant.mass_factor"),
    ("inertia_factor", '"big"', "plant.inertia_factor"),
    ("inertia_factor", "inf", "plant.inertia_factor"),
    ("disturbance", "-1.0", "plant.disturbance"),
    ("disturbance_tau", "0.0", "plant.disturbance_tau"),
    ("disturbance_freq", "0.0", "plant.disturbance_freq"),
    ("torque_limit", "0.0", "plant.torque_limit"),
    ("torque_limit", "[10.0, 10.0, 10.0]", "plant.torque_limit"),
    ("noise_q", "-0.1", "plant.noise_q"),
    ("noise_qd", "inf", "plant.noise_qd"),
    ("noise_seed", "-1", "plant.noise_seed"),
    ("noise_seed", "1.5", "plant.noise_seed"),
    ("delay_periods", "-1", "plant.delay_periods"),
    ("delay_periods", "0.5", "plant.delay_periods"),
    ("delay_periods", "true", "plant.delay_periods"),
    ("mass_fator", "1.2", "plant.mass_fator"),  # a typo gets a suggestion
]


@pytest.mark.parametrize("key,value,field", BAD, ids=[f"{k}={v}" for k, v, _ in BAD])
def test_bad_settings_are_refused_in_one_line(key: str, value: str, field: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    plant = [] if key == "engine" else ["--plant", "mujoco"]  # --plant would override it
    code = main(["validate", PAPER, *plant, "--set", f"plant.{key}={value}"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("coavoid: error:"), err
    assert field in err and "Traceback" not in err, err
    if key == "mass_fator":
        assert "did you mean 'mass_factor'" in err


def test_settings_need_the_mujoco_plant(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", PAPER, "--out", str(tmp_path), "--no-figures",
                 "--set", "plant.noise_q=0.001"])
    err = capsys.readouterr().err
    assert code == 2 and "plant.noise_q" in err and "--plant mujoco" in err, err
    assert not (tmp_path / "metrics.json").exists()
    # an adaptive integrator cannot drive MuJoCo's fixed step
    code = main(["validate", PAPER, "--plant", "mujoco", "--set", 'integrator="adaptive"'])
    assert code == 2 and "integrator" in capsys.readouterr().err
    code = main(["validate", PAPER, "--plant", "mujoco", "--set", "plant.noise_q=0.001",
                 "--set", "plant.torque_limit=[50.0, inf]"])
    assert code == 0, capsys.readouterr().err


def test_plant_table_round_trips_and_matches_the_plant_module(paper: Scenario) -> None:
    s = paper.replace(plant={"engine": "mujoco", "mass_factor": (1.2, 0.8),
                             "torque_limit": math.inf, "disturbance": 3.0,
                             "continue_after_collision": math.inf, "delay_periods": 2})
    data = json.loads(json.dumps(s.to_dict()))
    assert data["plant"]["torque_limit"] == "inf"
    assert parse_scenario(data, source=s.source) == s
    assert s.plant.per_arm("mass_factor", 2) == (1.2, 0.8)
    assert s.plant.per_arm("inertia_factor", 2) == (1.0, 1.0)
    assert PlantSpec().changed() == ()
    assert MUJOCO_INTEGRATORS == tuple(mujoco_sim.MUJOCO_INTEGRATORS)
    assert GRAVITY_COMPENSATIONS == mujoco_sim.GRAVITY_COMPENSATIONS


# --- each setting moves the run in the expected direction --------------------------------

def test_model_errors(paper: Scenario) -> None:
    nominal = mujoco(paper, 1.0)
    same = mujoco(paper, 1.0, mass_factor=1.0, inertia_factor=[1.0, 1.0])
    for name in ("q", "qd", "u", "V", "plant_phi", "plant_torque"):
        assert np.array_equal(getattr(nominal, name), getattr(same, name)), name
    # the controller's model is off, MuJoCo keeps the truth
    setup = build(paper.replace(plant={"engine": "mujoco", "mass_factor": [1.5, 0.5]}))
    q = setup.q0
    for a, f in enumerate((1.5, 0.5)):
        np.testing.assert_allclose(setup.cell.arms[a].gravity_vector(q[2 * a:2 * a + 2]),
                                   f * setup.true_cell.arms[a].gravity_vector(q[2 * a:2 * a + 2]),
                                   rtol=1e-13)
    heavy = mujoco(paper, 1.0, mass_factor=2.0)
    err = compute_metrics(nominal)["final_error"], compute_metrics(heavy)["final_error"]
    assert err[1] > 10 * err[0] and err[1] > 5e-4
    # wrong gravity compensation: at rest the plant needs tau = G (true), the law sends
    # u_o + f G with u_o = -kp^2 e (eq. 11 reading, inside mu_o), so the steady error is
    # e = q - q_goal = (f - 1) G(q) / kp^2.  What is left of the transient at 1 s is the
    # nominal run's distance from its goal (same gains, same start): it bounds the gap
    # (measured: gap 4.24e-5 rad = the nominal's 4.24e-5; offset up to 1.2e-3 rad; at 2 s
    # both are 1.9e-9)
    residual = float(np.abs(nominal.q[-1] - setup.controller.q_goal).max())
    for f, run in ((2.0, heavy), (0.5, mujoco(paper, 1.0, mass_factor=0.5))):
        qf = run.q[-1]
        G = np.concatenate([arm.gravity_vector(qf[2 * a:2 * a + 2])
                            for a, arm in enumerate(setup.true_cell.arms)])
        kp = np.repeat([g.k_p for g in setup.controller.gains], 2)
        offset = (f - 1.0) * G / kp ** 2
        assert np.abs(offset).max() > 10 * residual
        np.testing.assert_allclose(qf - setup.controller.q_goal, offset, rtol=0,
                                   atol=1.5 * residual)
    # the law uses M only in its certificate: an inertia error leaves the motion alone
    inertia = mujoco(paper, 1.0, inertia_factor=3.0)
    assert np.array_equal(inertia.q, nominal.q) and np.array_equal(inertia.u, nominal.u)
    assert not np.allclose(inertia.V, nominal.V)


def test_disturbance_grows_its_effect_and_the_robust_term_cuts_it(paper: Scenario) -> None:
    s = soft(paper)
    clean = mujoco(s, 4.0)
    small = mujoco(s, 4.0, disturbance=3.0)
    large = mujoco(s, 4.0, disturbance=20.0)
    assert 0 < deviation(small, clean) < deviation(large, clean)
    errs = [compute_metrics(r)["final_error"] for r in (clean, small, large)]
    assert errs[0] < errs[1] < errs[2]
    assert v_rise(clean) < v_rise(small) < v_rise(large)
    # d(t) as documented: A exp(-t/tau) sin(2 pi f t + 2 pi j/n), bounded by A
    d = mujoco_sim.Disturbance(amplitude=2.0, tau=0.5, freq=3.0)
    t = 0.37
    np.testing.assert_allclose(d(t, 4), 2.0 * math.exp(-t / 0.5)
                               * np.sin(2 * math.pi * (3.0 * t + np.arange(4) / 4)))
    # the robust term rho >= |d_i| = A sqrt(2) keeps the disturbance from feeding V
    A = 20.0
    robust = mujoco(s, 4.0, controller={"rho": A * math.sqrt(2.0)}, disturbance=A)
    assert v_rise(robust) < 0.2 * v_rise(large)
    assert compute_metrics(robust)["final_error"] < compute_metrics(large)["final_error"]


def test_torque_limit_saturates_and_slows(paper: Scenario) -> None:
    nominal = mujoco(paper, 0.6)
    limited = mujoco(paper, 0.6, torque_limit=300.0)
    m = run_metrics(limited)
    assert m["plant_max_torque"] <= 300.0 + 1e-9 < m["max_torque"]
    assert m["plant_saturation_fraction"] > 0 == run_metrics(nominal)["plant_saturation_fraction"]
    assert np.all(np.abs(limited.plant_torque) <= 300.0 + 1e-9)
    assert np.any(limited.plant_saturated)
    # slower: farther from the goal at every moment of the first 0.3 s after the start
    e_n = np.linalg.norm(nominal.q - nominal.controller.q_goal, axis=1)
    e_l = np.linalg.norm(limited.q - limited.controller.q_goal, axis=1)
    assert np.all(e_l[20:300] > e_n[20:300])
    # below the gravity torque (12 N m at the start) the arms cannot be held up at all
    weak = run_metrics(mujoco(paper, 1.0, torque_limit=5.0))
    assert weak["final_error"] > 0.5 and not weak["converged"]


def test_noise_is_seeded(paper: Scenario) -> None:
    clean = mujoco(paper, 0.3)
    a = mujoco(paper, 0.3, noise_q=1e-3, noise_qd=1e-2, noise_seed=7)
    b = mujoco(paper, 0.3, noise_q=1e-3, noise_qd=1e-2, noise_seed=7)
    c = mujoco(paper, 0.3, noise_q=1e-3, noise_qd=1e-2, noise_seed=8)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u)
    assert not np.array_equal(a.q, c.q)
    assert deviation(a, clean) > 0
    # the log keeps the true state: its phi is the cell's phi of the logged q
    st = a.cell.state(a.q[100], a.qd[100])
    np.testing.assert_allclose(a.phi[100], st.phi, rtol=0, atol=1e-15)
    # a noisier state moves the run farther from the noiseless one
    big = mujoco(paper, 0.3, noise_q=1e-2, noise_qd=1e-1, noise_seed=7)
    assert deviation(big, clean) > deviation(a, clean)
    # 0.03 rad of noise puts the measured end effectors inside r (the true ones stay
    # 0.04 m outside): the law is undefined there, and the run says so
    worst = mujoco(paper, 0.3, noise_q=0.03)
    assert worst.status == "diverged" and "measured" in worst.message, worst.message
    assert np.all(worst.phi > worst.cell.r)


def test_delay_is_whole_periods(paper: Scenario) -> None:
    s = soft(paper).replace(control_period=0.002)
    res = {k: mujoco(s, 0.4, delay_periods=k) for k in (0, 1, 3)}
    assert 0 < deviation(res[1], res[0]) < deviation(res[3], res[0])
    # the torque acting at sample i is the one commanded k periods (2k samples) earlier;
    # before the first arrives, only gravity compensation acts (u = 0)
    r3 = res[3]
    G = np.array([np.concatenate([arm.gravity_vector(q[sl]) for arm, sl in
                                  zip(r3.cell.arms, r3.cell.slices, strict=True)])
                  for q in r3.q])
    applied_u = r3.plant_torque - G
    np.testing.assert_allclose(applied_u[:6], 0.0, atol=1e-9)
    np.testing.assert_allclose(applied_u[6:200], r3.u[0:194], rtol=0, atol=1e-9)
    # the paper's k_v = 1000 is at the edge at a 1 ms hold: one period of delay is too much
    m = run_metrics(mujoco(paper, 0.5, delay_periods=1))
    assert m["status"] == "diverged" and "delay of 1 control periods" in m["message"]


# --- the command line -------------------------------------------------------------------

def test_run_plant_mujoco_writes_plant_metrics(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", PAPER, "--plant", "mujoco", "--out", str(out), "--no-figures",
                 "--set", "duration=0.5"]) == 0
    text = capsys.readouterr().out
    assert "mujoco" in text and "MuJoCo: 0 inter-arm contacts" in text
    m = json.loads((out / "metrics.json").read_text())
    for key in SPEC_KEYS:
        assert key in m
    assert m["plant"] == "mujoco" and m["plant_contacts"] == 0
    assert m["plant_min_distance"] == pytest.approx(m["min_distance"], abs=1e-12)
    with (out / "trajectory.csv").open() as fh:
        header = next(csv.reader(fh))
    assert "plant_phi_arm0-arm1" in header and "plant_contacts" in header
    assert "plant_torque_arm0_1" in header
    # the default plant stays coavoid's own, without plant keys
    out2 = tmp_path / "ref"
    assert main(["run", PAPER, "--out", str(out2), "--no-figures",
                 "--set", "duration=0.2"]) == 0
    assert "plant_contacts" not in json.loads((out2 / "metrics.json").read_text())


SAFE = {  # built-in scenario: simulated seconds (the long ones cut short, past their
    #       closest approach: mirror 0.09 s, Pandas 3.14 s, three arms 0.44 s, four arms
    #       6.63 s on MuJoCo)
    "paper-dual-2dof": 8.0, "remark1-goals-inside": 8.0, "mirror-deadlock": 3.0,
    "two-pandas-crossing": 4.0, "three-arms-mixed": 2.0, "four-planar-3link": 8.0,
    "two-pandas-limits": 36.0,  # the bounded law: closest at 35.2 s
    "paper-limits": 16.0,  # the bounded law: converged at 15.0 s
    "three-arms-limits": 21.0,  # the bounded law: MuJoCo's closest at 20.4 s
}


STALLED_AT_THE_CUT = {  # measured on MuJoCo: no 5 % progress over the last second there
    # the detour supervisor at work, the hands no closer to their goals than at 0.35 s
    # (1.67 rad off, every pair beyond R at 4 s)
    "two-pandas-crossing",
    # the bounded law's arms sliding past each other, 1.79 rad off, no closer than at
    # 5.6 s (links 7 and 6 at 0.147 m, R = 0.2 m); it converges at 63 s
    "two-pandas-limits",
    # the Panda waits while the parked UR5 yields: 1.45 rad off, no closer than at 14.9 s,
    # no pair within R at 21 s; it converges at 81.5 s
    "three-arms-limits",
}


ADAPTIVE = {"paper-limits"}  # built on coavoid's adaptive integrator; MuJoCo steps at dt


def test_every_builtin_is_covered() -> None:
    assert set(SAFE) == set(builtin_scenarios())


@pytest.mark.parametrize("name", sorted(SAFE))
def test_cooperative_never_touches_on_mujoco(name: str, tmp_path: Path) -> None:
    extra = ["--set", "integrator=rk4"] if name in ADAPTIVE else []
    assert main(["run", name, "--plant", "mujoco", "--out", str(tmp_path), "--no-figures",
                 "--set", f"duration={SAFE[name]}", *extra]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == ("stalled" if name in STALLED_AT_THE_CUT else "ok"), m["message"]
    assert m["plant_contacts"] == 0 and not m["collided"]
    assert m["plant_min_distance"] > 0


COLLIDE = ("paper-dual-2dof", "mirror-deadlock", "two-pandas-crossing", "three-arms-mixed",
           "four-planar-3link")


@pytest.mark.parametrize("name", COLLIDE)
def test_none_makes_contact_on_mujoco(name: str, tmp_path: Path) -> None:
    """Without avoidance the arms meet.  The controller's phi <= r ends a run before
    capsules or meshes touch (r is a margin), so the run continues 0.5 s past it."""
    assert main(["run", name, "--plant", "mujoco", "--controller", "none", "--out",
                 str(tmp_path), "--no-figures", "--set", "duration=1.0",
                 "--set", "plant.continue_after_collision=0.5"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "collision" and m["collided"], m["message"]
    assert "run continued" in m["message"]
    assert m["plant_contacts"] > 0 and m["plant_first_contact"] is not None


def test_robustness_quick(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rob"
    assert main(["robustness", "--out", str(out), "--quick", "--quiet",
                 "--scenarios", PAPER]) == 0
    report = (out / "robustness.md").read_text()
    assert "| setting | values | safe up to | first not safe" in report
    assert (out / f"robustness_{PAPER}.png").stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    keys = {t["sweep"] for t in summary["thresholds"]}
    assert {"mass_factor > 1", "inertia_factor < 1", "disturbance, rho = 0",
            "disturbance, rho = A sqrt(m)", "torque_limit", "noise_q", "noise_qd",
            "delay_periods"} <= keys
    delay = next(t for t in summary["thresholds"] if t["sweep"] == "delay_periods")
    assert delay["first_unconverged"] == 3 and delay["first_unconverged_reason"] == "diverged"
    assert delay["first_unsafe"] == 3 and "diverged at" in delay["first_unsafe_reason"]
    with (out / "robustness.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 + sum(len(t["values"]) for t in summary["thresholds"])
    capsys.readouterr()
    assert main(["robustness", "--out", str(out), "--scenarios", "nope"]) == 2
    assert "nope" in capsys.readouterr().err


def test_a_stalled_run_is_safe_and_says_why_it_did_not_converge() -> None:
    from coavoid.studies.robustness import _verdicts

    m = {"plant_contacts": 0, "collided": False, "status": "stalled", "converged": False,
         "final_error": 0.404, "t_end": 3.0}
    assert _verdicts(m) == (None, "stalled at 0.404 rad")
    # a run that stopped early is not shown safe: stalled is a finished run, not that
    assert _verdicts({**m, "status": "diverged"})[0] == "diverged at 3 s, no contact before"
