"""The MuJoCo plant: the composed model against coavoid's own models (issue 5)."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from coavoid.arms.planar import PlanarArm  # noqa: E402
from coavoid.arms.urdf import UrdfArm, robot_names  # noqa: E402
from coavoid.cell import Cell, Pair  # noqa: E402
from coavoid.plant.mujoco_model import compose  # noqa: E402
from coavoid.scenarios import load_scenario  # noqa: E402
from coavoid.scenarios.build import Setup, build  # noqa: E402

DYN_TOL = 1e-10  # measured: 5e-15 (M), 2.5e-14 (G, C qd) on every arm below
FK_TOL = 1e-12   # measured: 8e-16


@functools.cache
def setup(name: str, kind: str | None = None) -> Setup:
    sc = load_scenario(name)
    if kind is not None:
        sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, kind=kind))
    return build(sc)


def mujoco_terms(model, jmap, q, qd):  # noqa: ANN001, ANN201
    """``(M, C qd + G, G, end effectors)`` of MuJoCo in coavoid's stacked order (uniform
    gravity: ``qfrc_bias`` holds the gravity term)."""
    data = mujoco.MjData(model)
    jmap.set_state(data, q)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    M = full[np.ix_(jmap.dof, jmap.dof)]
    G = data.qfrc_bias[jmap.dof].copy()
    ee = data.site_xpos[jmap.ee_site].copy()
    jmap.set_state(data, q, qd)
    mujoco.mj_forward(model, data)
    return M, data.qfrc_bias[jmap.dof].copy(), G, ee


def assert_same_dynamics(cell: Cell, rng: np.random.Generator, trials: int = 4) -> None:
    model, jmap = compose(cell)
    assert jmap.uniform_gravity
    for _ in range(trials):
        q = rng.uniform(-1.5, 1.5, cell.n_dof)
        qd = rng.uniform(-2.0, 2.0, cell.n_dof)
        M, bias, G, ee = mujoco_terms(model, jmap, q, qd)
        st = cell.state(q, qd)
        np.testing.assert_allclose(M, st.M, rtol=0, atol=DYN_TOL)
        np.testing.assert_allclose(G, st.G, rtol=0, atol=DYN_TOL)
        np.testing.assert_allclose(bias, st.h + st.G, rtol=0, atol=DYN_TOL)
        np.testing.assert_allclose(ee, cell.end_effectors(q), rtol=0, atol=FK_TOL)


# --- the model ------------------------------------------------------------------------------
def test_paper_arms_have_coavoids_dynamics() -> None:
    s = setup("paper-dual-2dof")
    model, jmap = compose(s.cell)
    np.testing.assert_array_equal(model.opt.gravity, [0.0, -9.81, 0.0])
    assert_same_dynamics(s.cell, np.random.default_rng(1))


def test_planar_arms_with_yaw_offsets_and_tilted_gravity() -> None:
    g = (1.5, -9.0)
    arms = [
        PlanarArm(lengths=[0.7, 0.5, 0.3], masses=[2.0, 1.2, 0.4], com=[0.2, 0.3, 0.25],
                  inertias=[0.3, 0.1, 0.02], base=[0.3, -0.4, 0.7], gravity=g, name="a"),
        PlanarArm(lengths=[1.0, 1.0], masses=[1.0, 1.0], com=[0.5, 0.5], inertias=[1.0, 1.0],
                  base=[-0.2, 0.5, -2.5], gravity=g, name="b"),
    ]
    cell = Cell(arms, [Pair(arm_i=0, arm_j=1, r=0.1, R=0.5, k_a=0.5, delta=0.1)])
    assert_same_dynamics(cell, np.random.default_rng(2))


def test_two_pandas_have_coavoids_dynamics() -> None:
    assert_same_dynamics(setup("two-pandas-crossing").cell, np.random.default_rng(3))


@pytest.mark.parametrize("robot", robot_names())
def test_every_shipped_robot_has_pinocchios_dynamics(robot: str) -> None:
    """MuJoCo's URDF import (inertias untouched, gripper joints removed at their locked
    values) against the reduced Pinocchio model, at a tilted base under tilted gravity."""
    arm = UrdfArm(source=robot, base=[0.1, -0.2, 0.3, 0.2, -0.3, 0.4],
                  gravity=[0.5, -0.3, -9.81])
    assert_same_dynamics(Cell([arm], []), np.random.default_rng(4))


def test_importer_warnings_are_kept_not_printed(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    _, jmap = compose(Cell([UrdfArm(source="double_pendulum")], []))
    assert any("equal lower and upper limits" in w for w in jmap.warnings)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_locked_joints_at_nonzero_values() -> None:
    """Fingers and jaws locked open: MuJoCo's bodies sit where Pinocchio locked them."""
    panda = UrdfArm(source="panda", name="p",
                    locked={"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.01})
    z1 = UrdfArm(source="z1", name="z", base=[1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                 locked={"jointGripper": -0.7})
    cell = Cell([panda, z1], [])
    rng = np.random.default_rng(5)
    assert_same_dynamics(cell, rng)
    # the finger boxes: MuJoCo's box centres against Pinocchio's placements
    import pinocchio as pin

    q = rng.uniform(-1.0, 1.0, cell.n_dof)
    model, jmap = compose(cell)
    data = mujoco.MjData(model)
    jmap.set_state(data, q)
    mujoco.mj_kinematics(model, data)
    gdata = panda.collision_model.createData()
    pin.updateGeometryPlacements(panda.model, panda.data, panda.collision_model, gdata,
                                 panda.configuration(q[:7]))
    boxes = [g for g in jmap.body_geoms[0][7] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    centres = data.geom_xpos[boxes]
    n_boxes = 0
    for k, obj in enumerate(panda.collision_model.geometryObjects):
        if type(obj.geometry).__name__ != "Box":
            continue
        n_boxes += 1
        where = gdata.oMg[k].translation
        assert np.min(np.linalg.norm(centres - where, axis=1)) < 1e-12, obj.name
    assert n_boxes == len(boxes) > 0


def test_link_without_inertial_has_no_mass(tmp_path: Path) -> None:
    """A URDF link with collision geometry but no <inertial>: massless in Pinocchio, and in
    MuJoCo too (inertiafromgeom = false), not 1000 kg/m^3 of box."""
    urdf = tmp_path / "two.urdf"
    urdf.write_text("""<?xml version="1.0"?>
<robot name="two">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.2 0 0"/><mass value="1.5"/>
      <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.025"/></inertial>
    <collision><origin xyz="0.2 0 0"/><geometry><box size="0.4 0.05 0.05"/></geometry></collision>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.15 0 0.01"/><mass value="0.8"/>
      <inertia ixx="0.004" ixy="0" ixz="0.0005" iyy="0.01" iyz="0" izz="0.012"/></inertial>
  </link>
  <link name="tool">
    <collision><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.2 0.2"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/>
    <dynamics damping="0.5" friction="0.2"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.4 0 0" rpy="0.3 0 0"/><axis xyz="0 1 0"/></joint>
  <joint name="fix" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0.3 0 0"/></joint>
</robot>
""")
    arm = UrdfArm(source=str(urdf), base=[0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    assert arm.n_dof == 2
    assert_same_dynamics(Cell([arm], []), np.random.default_rng(6))
    model, jmap = compose(Cell([arm], []))
    assert model.dof_damping.max() == 0.0 and model.dof_frictionloss.max() == 0.0
    assert not model.jnt_limited.any()
    limited, _ = compose(Cell([arm], []), joint_limits=True)
    assert limited.jnt_limited.tolist() == [1, 0]  # the continuous joint stays free


def test_joint_map_with_several_copies_of_one_robot() -> None:
    """Three Pandas, two of them with the same name: each stacked joint is its own arm's
    joint, and each arm's state drives its own end effector."""
    arms = [UrdfArm(source="panda", name="arm", base=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            UrdfArm(source="panda", name="arm", base=[1.2, 0.0, 0.0, 0.0, 0.0, 3.0]),
            UrdfArm(source="panda", name="solo", base=[0.6, 1.0, 0.2, 0.0, 0.1, -1.5])]
    cell = Cell(arms, [])
    model, jmap = compose(cell)
    assert jmap.prefixes == ("arm0/", "arm1/", "solo/")
    assert model.nv == 21
    for a, (arm, sl) in enumerate(zip(arms, cell.slices, strict=True)):
        names = [model.joint(int(j)).name for j in jmap.joint[sl]]
        assert names == [jmap.prefixes[a] + jn for jn in arm.joint_names]
    q = np.concatenate([np.full(7, 0.3), np.linspace(-1.0, 1.0, 7), -np.full(7, 0.5)])
    data = mujoco.MjData(model)
    jmap.set_state(data, q)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site_xpos[jmap.ee_site], cell.end_effectors(q), atol=FK_TOL)
    back, _ = jmap.get_state(data)
    np.testing.assert_array_equal(back, q)
    assert_same_dynamics(cell, np.random.default_rng(7), trials=2)


def test_per_arm_gravity_when_arms_disagree() -> None:
    """A planar arm (gravity in its plane) beside a Panda (gravity along -z): MuJoCo gets
    each arm's gravity as body forces and its accelerations equal coavoid's."""
    planar = PlanarArm(lengths=[0.5, 0.4], base=[2.0, 0.0], gravity=(0.0, -9.81), name="p")
    panda = UrdfArm(source="panda", name="u")
    cell = Cell([planar, panda], [])
    model, jmap = compose(cell)
    assert not jmap.uniform_gravity
    np.testing.assert_array_equal(model.opt.gravity, 0.0)
    rng = np.random.default_rng(8)
    data = mujoco.MjData(model)
    for _ in range(3):
        q, qd = rng.uniform(-1, 1, cell.n_dof), rng.uniform(-1, 1, cell.n_dof)
        tau = rng.uniform(-5, 5, cell.n_dof)
        jmap.set_state(data, q, qd)
        jmap.prepare(data)
        jmap.set_force(data, tau)
        mujoco.mj_forward(model, data)
        st = cell.state(q, qd)
        qdd = np.linalg.solve(st.M, tau - st.h - st.G)
        np.testing.assert_allclose(data.qacc[jmap.dof], qdd, rtol=0, atol=1e-9)


def test_self_collision_pairs_become_contact_pairs() -> None:
    base = setup("two-pandas-crossing").cell
    own = Pair(arm_i=1, arm_j=1, prim_i=2, prim_j=6, r=0.01, R=0.05, k_a=0.5, delta=0.1)
    cell = Cell(base.arms, [*base.pairs, own], base.capsules)
    model, jmap = compose(cell, self_collision=True)
    n1 = len(jmap.capsule_geoms[1][2]) * len(jmap.capsule_geoms[1][6])
    assert model.npair == n1 > 0
    for k in range(model.npair):
        g1, g2 = model.pair_geom1[k], model.pair_geom2[k]
        assert jmap.geom_arm[g1] == jmap.geom_arm[g2]
    plain, _ = compose(cell)
    assert plain.npair == 0
