"""UrdfArm: Pinocchio-backed arms read from URDF files."""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
import pytest

from conftest import central_fd

pin = pytest.importorskip("pinocchio")

from coavoid.errors import InputError  # noqa: E402
from coavoid.model.arms.planar import PlanarArm  # noqa: E402
from coavoid.model.arms.robots import ROBOTS, robot_names, robots_folder  # noqa: E402
from coavoid.model.arms.urdf import UrdfArm  # noqa: E402

EXPECTED_DOF = {"panda": 7, "ur5": 6, "ur3": 6, "xarm7": 7, "z1": 6, "so100": 5,
                "double_pendulum": 2}


@functools.cache
def arm(name: str) -> UrdfArm:
    return UrdfArm(source=name, name=name)


def random_q(a: UrdfArm, rng: np.random.Generator) -> np.ndarray:
    lo = np.where(np.isfinite(a.lower), a.lower, -np.pi)
    hi = np.where(np.isfinite(a.upper), a.upper, np.pi)
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    return lo + (hi - lo) * rng.uniform(0.05, 0.95, a.n_dof)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), written out independently of Pinocchio."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def floats(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "").split()])


# --- the double pendulum against the analytic planar arm ---------------------------------
PENDULUM = robots_folder() / ROBOTS["double_pendulum"].urdf


def pendulum_parameters(root: ET.Element, tip: float) -> dict:
    """PlanarArm parameters read off the pendulum URDF.

    Plane mapping: both joints turn about the world x axis, so the arm moves in the
    world (y, z) plane.  Planar coordinates are (u, v) = (world y, world z); a positive
    rotation about +x turns +y towards +z, i.e. counter-clockwise in (u, v), so the
    joint angles carry over unchanged.  At q = 0 the links point along +z (= +v), so the
    planar base yaw is pi/2; world gravity (0, 0, -9.81) is (0, -9.81) in the plane; the
    world x coordinate is constant (the joints' offsets along the axis).  In-plane link
    lengths and COM distances are the (y, z) parts of the joint origins and COM offsets,
    and the inertia about the rotation axis is ixx (the angular velocity is always along
    x, so the other inertia components never enter the planar dynamics).
    """
    links = {ln.get("name"): ln for ln in root.iter("link")}
    joints = {j.get("name"): j for j in root.iter("joint")}
    o1 = floats(joints["joint1"].find("origin").get("xyz"))
    o2 = floats(joints["joint2"].find("origin").get("xyz"))
    masses, com, inertias = [], [], []
    for name in ("link1", "link2"):
        inertial = links[name].find("inertial")
        c = floats(inertial.find("origin").get("xyz"))
        masses.append(float(inertial.find("mass").get("value")))
        com.append(math.hypot(c[1], c[2]))
        inertias.append(float(inertial.find("inertia").get("ixx")))
    return dict(lengths=[math.hypot(o2[1], o2[2]), tip], masses=masses, com=com,
                inertias=inertias, base=(o1[1], o1[2], math.pi / 2), gravity=(0.0, -9.81),
                x_axis=o1[0] + o2[0])


def planar_from_pendulum(root: ET.Element, tip: float) -> tuple[PlanarArm, float]:
    p = pendulum_parameters(root, tip)
    x = p.pop("x_axis")
    return PlanarArm(**p), x


def test_double_pendulum_equals_planar_arm(tmp_path: Path) -> None:
    # The shipped file puts the link COMs 2.2e-6 m and 1.9e-10 m off the line of the
    # link (its y components), which a PlanarArm cannot express (it moves G by ~6e-6).
    # For the 1e-9 comparison those two numbers are zeroed in a copy, and a tip link is
    # added 0.22 m along link 2 (the far end of its mesh) as the end effector; the
    # copy is loaded by path, so the tip is also found by the generic end-effector rule.
    tip = ROBOTS["double_pendulum"].ee_offset[2]
    root = ET.parse(PENDULUM).getroot()
    for name in ("link1", "link2"):
        origin = next(ln for ln in root.iter("link") if ln.get("name") == name).find(
            "inertial").find("origin")
        c = floats(origin.get("xyz"))
        origin.set("xyz", f"{float(c[0])!r} 0 {float(c[2])!r}")
    ET.SubElement(root, "link", name="tip")
    j = ET.SubElement(root, "joint", name="tip_joint", type="fixed")
    ET.SubElement(j, "origin", xyz=f"0 0 {tip!r}", rpy="0 0 0")
    ET.SubElement(j, "parent", link="link2")
    ET.SubElement(j, "child", link="tip")
    path = tmp_path / "pendulum_inline.urdf"
    ET.ElementTree(root).write(path)

    urdf = UrdfArm(source=str(path))
    assert urdf.n_dof == 2 and urdf.ee_frame_name == "tip"
    planar, x_axis = planar_from_pendulum(root, tip)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        qd = rng.uniform(-3, 3, 2)
        M, Cqd, G = urdf.dynamics(q, qd)
        Mp, Cqdp, Gp = planar.dynamics(q, qd)
        np.testing.assert_allclose(M, Mp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Cqd, Cqdp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(G, Gp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(urdf.coriolis_matrix(q, qd), planar.coriolis_matrix(q, qd),
                                   rtol=0, atol=1e-9)
        p, J = urdf.end_effector(q)
        pp, Jp = planar.end_effector(q)
        np.testing.assert_allclose(p, [x_axis, pp[0], pp[1]], rtol=0, atol=1e-9)
        np.testing.assert_allclose(J, np.vstack([np.zeros(2), Jp[:2]]), rtol=0, atol=1e-9)
        pts = urdf.joint_positions(q)
        np.testing.assert_allclose(pts[:, 1:], planar.joint_positions(q)[:, :2],
                                   rtol=0, atol=1e-9)


def test_shipped_double_pendulum_close_to_planar_arm() -> None:
    """The registered, unmodified file: M, C and the end effector still agree to 1e-9
    (the off-line COM components enter M only at ~1e-11); G moves by m1 g 2.2e-6."""
    urdf = arm("double_pendulum")
    planar, x_axis = planar_from_pendulum(ET.parse(PENDULUM).getroot(),
                                          ROBOTS["double_pendulum"].ee_offset[2])
    rng = np.random.default_rng(2)
    worst_g = 0.0
    for _ in range(10):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(urdf.mass_matrix(q), planar.mass_matrix(q), atol=1e-9)
        np.testing.assert_allclose(urdf.coriolis_matrix(q, qd),
                                   planar.coriolis_matrix(q, qd), atol=1e-9)
        p, _ = urdf.end_effector(q)
        pp, _ = planar.end_effector(q)
        np.testing.assert_allclose(p, [x_axis, pp[0], pp[1]], atol=1e-9)
        worst_g = max(worst_g, float(np.abs(urdf.gravity_vector(q)
                                            - planar.gravity_vector(q)).max()))
    assert worst_g < 1e-5


def test_continuous_joints_are_angles() -> None:
    """Continuous joints (cos/sin pairs inside Pinocchio) take plain angles here."""
    cont = UrdfArm(source=str(PENDULUM.with_name("double_pendulum_continuous.urdf")))
    rev = arm("double_pendulum")
    assert cont.n_dof == 2 and cont.model.nq == 4
    assert np.all(np.isinf(cont.lower)) and np.all(np.isinf(cont.upper))
    # the shipped revolute pendulum has degenerate 0..0 limits, read as "unlimited"
    assert np.all(np.isinf(rev.lower)) and np.all(np.isinf(rev.upper))
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = rng.uniform(-4, 4, 2), rng.uniform(-3, 3, 2)
        for a, b in zip(cont.dynamics(q, qd), rev.dynamics(q, qd), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)
        np.testing.assert_allclose(cont.joint_positions(q)[:2], rev.joint_positions(q)[:2],
                                   atol=1e-12)


# --- every shipped robot -----------------------------------------------------------------
def test_registry_names() -> None:
    assert set(EXPECTED_DOF) <= set(robot_names())
    assert robot_names() == sorted(ROBOTS)


@pytest.mark.parametrize("name", sorted(EXPECTED_DOF))
def test_robot_dynamics_and_kinematics(name: str) -> None:
    a = arm(name)
    n = EXPECTED_DOF[name]
    assert a.n_dof == n and len(a.joint_names) == n
    assert a.lower.shape == a.upper.shape == (n,)
    assert np.all(a.lower < a.upper)
    fresh = a.model.createData()
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(3):
        q = random_q(a, rng)
        qd = rng.uniform(-1.5, 1.5, n)
        M, Cqd, G = a.dynamics(q, qd)
        C = a.coriolis_matrix(q, qd)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        np.testing.assert_allclose(Cqd, C @ qd, atol=1e-12)
        np.testing.assert_allclose(M, a.mass_matrix(q), atol=0)
        np.testing.assert_allclose(G, a.gravity_vector(q), atol=0)
        scale = max(1.0, float(np.abs(M).max()))

        # Mdot along qd by central differences; Mdot - 2C is skew-symmetric
        h = 1e-6
        Mdot = (a.mass_matrix(q + h * qd) - a.mass_matrix(q - h * qd)) / (2 * h)
        S = Mdot - 2 * C
        np.testing.assert_allclose(S, -S.T, atol=1e-7 * scale)
        # dM/dq (exact, from C) against finite differences
        np.testing.assert_allclose(a.mass_matrix_derivative(q),
                                   central_fd(a.mass_matrix, q), atol=1e-7 * scale)

        # G = dU/dq with U from Pinocchio's potential energy
        assert a.model.nq == n
        dU = central_fd(lambda x: pin.computePotentialEnergy(a.model, fresh, x), q)
        np.testing.assert_allclose(G, dU, atol=1e-6 * max(1.0, float(np.abs(G).max())))

        # end-effector Jacobian
        p, J = a.end_effector(q)
        np.testing.assert_allclose(J, central_fd(lambda x: a.end_effector(x)[0], q),
                                   atol=1e-7)
        np.testing.assert_allclose(a.joint_positions(q)[-1], p, atol=1e-12)

        # point() on every body, and link_frames consistent with it
        R, o, Jv, Jw = a.link_frames(q)
        assert R.shape == (n + 1, 3, 3) and Jv.shape == Jw.shape == (n + 1, 3, n)
        np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3),
                                   R.shape), atol=1e-12)
        np.testing.assert_allclose(o[1:], a.joint_positions(q)[:-1], atol=1e-12)
        for body in range(n + 1):
            local = rng.uniform(-0.1, 0.1, 3)
            pb, Jb = a.point(q, body, local)
            np.testing.assert_allclose(pb, R[body] @ local + o[body], atol=1e-12)
            np.testing.assert_allclose(Jb, central_fd(lambda x, b=body, lp=local:
                                                       a.point(x, b, lp)[0], q), atol=1e-7)
            # angular Jacobian: rotating body frame, dR/dq_k = skew(Jw_k) R
            for k in range(n):
                e = np.zeros(n)
                e[k] = h
                dR = (a.link_frames(q + e)[0][body] - a.link_frames(q - e)[0][body]) / (2 * h)
                w = Jw[body][:, k]
                skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
                np.testing.assert_allclose(dR, skew @ R[body], atol=1e-7)
        assert not Jv[0].any() and not Jw[0].any()


def test_panda_limits_match_urdf() -> None:
    a = arm("panda")
    assert np.all(np.isfinite(a.lower)) and np.all(np.isfinite(a.upper))
    root = ET.parse(robots_folder() / ROBOTS["panda"].urdf).getroot()
    limits = {j.get("name"): j.find("limit") for j in root.iter("joint")
              if j.find("limit") is not None}
    for k, jn in enumerate(a.joint_names):
        assert a.lower[k] == pytest.approx(float(limits[jn].get("lower")), abs=1e-12)
        assert a.upper[k] == pytest.approx(float(limits[jn].get("upper")), abs=1e-12)
    assert a.upper[a.joint_names.index("panda_joint4")] == pytest.approx(-0.0698)
    assert a.joint_names == tuple(f"panda_joint{k}" for k in range(1, 8))
    assert a.ee_frame_name == "panda_hand_tcp"


@pytest.mark.parametrize("name", sorted(EXPECTED_DOF))
def test_effort_and_velocity_limits_are_the_urdf_s(name: str) -> None:
    """Read off the file's ``<limit effort velocity>`` of each kept joint (0 or none: inf)."""
    a = arm(name)
    root = ET.parse(robots_folder() / ROBOTS[name].urdf).getroot()
    # the robot's own joints (a <transmission> names joints too)
    limits = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    for k, jn in enumerate(a.joint_names):
        lim = limits[jn]
        for key, got in (("effort", a.effort_limit[k]), ("velocity", a.velocity_limit[k])):
            value = float(lim.get(key, 0.0)) if lim is not None else 0.0
            assert got == (value if value > 0 else math.inf), (name, jn, key)


def test_panda_and_ur5_limits_by_value() -> None:
    panda, ur5 = arm("panda"), arm("ur5")
    np.testing.assert_array_equal(panda.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(panda.velocity_limit, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(ur5.effort_limit, [150, 150, 150, 28, 28, 28])
    assert np.all(np.isinf(arm("double_pendulum").effort_limit))  # its URDF gives 0


def test_limit_overrides_at_construction_and_on_a_copy() -> None:
    a = UrdfArm(source="panda", effort_limit=50.0, velocity_limit=[1, 1, 1, 1, 2, 2, math.inf])
    np.testing.assert_array_equal(a.effort_limit, np.full(7, 50.0))
    np.testing.assert_array_equal(a.velocity_limit, [1, 1, 1, 1, 2, 2, math.inf])
    b = a.with_limits(effort=[80.0] * 7)
    np.testing.assert_array_equal(b.effort_limit, np.full(7, 80.0))
    np.testing.assert_array_equal(b.velocity_limit, a.velocity_limit)
    np.testing.assert_array_equal(a.effort_limit, np.full(7, 50.0))  # the original kept
    assert b.data is not a.data and b.velocity_limit is not a.velocity_limit
    q = np.full(7, 0.3)
    np.testing.assert_array_equal(b.gravity_vector(q), a.gravity_vector(q))
    np.testing.assert_array_equal(a.scaled(mass_factor=2.0).effort_limit, a.effort_limit)
    for bad in (0.0, -1.0, math.nan, [1.0] * 6, "x"):
        with pytest.raises(InputError, match="effort_limit"):
            UrdfArm(source="panda", effort_limit=bad)  # type: ignore[arg-type]


# --- base placement ----------------------------------------------------------------------
def test_base_placement_moves_everything() -> None:
    base = (0.4, -1.2, 0.3, 0.2, -0.35, 2.1)
    Rb, tb = rpy_matrix(*base[3:]), np.array(base[:3])
    g = np.array([0.0, 0.0, -9.81])
    moved = UrdfArm(source="panda", base=base, gravity=g)
    still = arm("panda")
    still_g = UrdfArm(source="panda", gravity=Rb.T @ g)   # world gravity in base axes
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, qd = random_q(still, rng), rng.uniform(-1, 1, 7)
        p, J = moved.end_effector(q)
        p0, J0 = still.end_effector(q)
        np.testing.assert_allclose(p, Rb @ p0 + tb, atol=1e-12)
        np.testing.assert_allclose(J, Rb @ J0, atol=1e-12)
        np.testing.assert_allclose(moved.joint_positions(q),
                                   still.joint_positions(q) @ Rb.T + tb, atol=1e-12)
        np.testing.assert_allclose(moved.gravity_vector(q), still_g.gravity_vector(q),
                                   atol=1e-10)
        assert np.abs(moved.gravity_vector(q) - still.gravity_vector(q)).max() > 1e-2
        np.testing.assert_allclose(moved.mass_matrix(q), still.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(moved.coriolis_matrix(q, qd),
                                   still.coriolis_matrix(q, qd), atol=1e-12)
        R, o, _, Jw = moved.link_frames(q)
        R0, o0, _, Jw0 = still.link_frames(q)
        np.testing.assert_allclose(R, Rb @ R0, atol=1e-12)
        np.testing.assert_allclose(o, o0 @ Rb.T + tb, atol=1e-12)
        np.testing.assert_allclose(Jw, Rb @ Jw0, atol=1e-12)
    pb, Jb = moved.point(np.zeros(7), 0, [0.1, 0.0, 0.0])
    np.testing.assert_allclose(pb, Rb @ [0.1, 0.0, 0.0] + tb, atol=1e-12)
    assert not Jb.any()


# --- collision vertices ------------------------------------------------------------------
def test_panda_collision_vertices() -> None:
    base = (0.5, 0.2, 0.1, 0.0, 0.0, 0.7)
    a = UrdfArm(source="panda", base=base)
    items = a.collision_vertices()
    bodies = {b for b, _, _ in items}
    assert bodies == set(range(a.n_dof + 1))
    for _body, verts, name in items:
        assert verts.ndim == 2 and verts.shape[1] == 3 and verts.shape[0] >= 8, name
        assert np.all(np.isfinite(verts)), name
        assert np.linalg.norm(verts, axis=1).max() < 0.5, name
    # vertices in body frames, mapped by link_frames, equal Pinocchio's own world
    # placement of each geometry object
    q = random_q(a, np.random.default_rng(6))
    R, o, _, _ = a.link_frames(q)
    gdata = a.collision_model.createData()
    pin.updateGeometryPlacements(a.model, a.model.createData(), a.collision_model, gdata, q)
    for gid, (body, verts, name) in enumerate(items):
        geom = a.collision_model.geometryObjects[gid]
        assert geom.name == name
        if type(geom.geometry).__name__.startswith("BVH"):
            own = np.asarray(geom.geometry.vertices())
        else:
            own = np.asarray(geom.geometry.halfSide) * np.array(
                [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        oMg = gdata.oMg[gid]
        world_own = np.unique(own @ oMg.rotation.T + oMg.translation, axis=0)
        world_ours = np.unique(verts @ R[body].T + o[body], axis=0)
        assert world_ours.shape == world_own.shape
        np.testing.assert_allclose(np.sort(world_ours, axis=0), np.sort(world_own, axis=0),
                                   atol=1e-12)
    # body-frame vertices do not depend on the base, while the world placement that
    # Pinocchio computes for the base's own geometry moves with it
    still = arm("panda")
    for (b1, v1, n1), (b0, v0, n0) in zip(items, still.collision_vertices(), strict=True):
        assert (b1, n1) == (b0, n0)
        np.testing.assert_allclose(v1, v0, atol=1e-12)
    gd0 = still.collision_model.createData()
    pin.updateGeometryPlacements(still.model, still.model.createData(),
                                 still.collision_model, gd0, q)
    Rb, tb = rpy_matrix(*base[3:]), np.array(base[:3])
    np.testing.assert_allclose(gdata.oMg[0].translation,
                               Rb @ gd0.oMg[0].translation + tb, atol=1e-12)
    # the fingers (locked prismatic joints) are part of the last body
    assert {b for b, _, n in items if "finger" in n} == {7}


def test_primitive_shapes_sampled_on_surface() -> None:
    items = arm("z1").collision_vertices()     # z1 collision geometry: cylinders + meshes
    a = arm("z1")
    cylinders = [g for g in a.collision_model.geometryObjects
                 if type(g.geometry).__name__ == "Cylinder"]
    assert cylinders
    by_name = {n: (b, v) for b, v, n in items}
    for g in cylinders:
        body, verts = by_name[g.name]
        local = (verts - g.placement.translation) @ g.placement.rotation  # back to shape frame
        r, h = g.geometry.radius, g.geometry.halfLength
        np.testing.assert_allclose(np.hypot(local[:, 0], local[:, 1]), r, atol=1e-12)
        np.testing.assert_allclose(np.abs(local[:, 2]), h, atol=1e-12)
    from coavoid.model.geometry.shapes import shape_vertices
    coal = pytest.importorskip("coal")
    s = shape_vertices(coal.Sphere(0.3))
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 0.3, atol=1e-12)
    cap = shape_vertices(coal.Capsule(0.1, 0.4))   # radius 0.1, half length 0.2
    axis_gap = np.abs(cap[:, 2]) - 0.2
    dist = np.where(axis_gap > 0, np.hypot(np.hypot(cap[:, 0], cap[:, 1]), axis_gap),
                    np.hypot(cap[:, 0], cap[:, 1]))
    np.testing.assert_allclose(dist, 0.1, atol=1e-12)
    assert cap[:, 2].max() == pytest.approx(0.3)
    box = shape_vertices(coal.Box(0.2, 0.4, 0.6))
    np.testing.assert_allclose(np.abs(box), np.broadcast_to([0.1, 0.2, 0.3], (8, 3)))


def test_scaled_mesh(tmp_path: Path) -> None:
    text = PENDULUM.read_text().replace('link2.stl" />', 'link2.stl" scale="2 3 4" />', 2)
    path = tmp_path / "scaled.urdf"
    path.write_text(text)
    scaled = {n: v for _, v, n in UrdfArm(source=str(path)).collision_vertices()}
    plain = {n: v for _, v, n in arm("double_pendulum").collision_vertices()}
    v2, v1 = scaled["link2_0"], plain["link2_0"]
    assert v2.shape == v1.shape
    np.testing.assert_allclose(np.sort(v2, axis=0), np.sort(v1 * [2, 3, 4], axis=0),
                               atol=1e-9)
    np.testing.assert_allclose(scaled["link1_0"], plain["link1_0"])


# --- locking -----------------------------------------------------------------------------
def test_locking_an_arm_joint() -> None:
    a6 = UrdfArm(source="panda", locked={"panda_joint7": 0.3})
    assert a6.n_dof == 6 and "panda_joint7" not in a6.joint_names
    q = random_q(a6, np.random.default_rng(7))
    q7 = np.append(q, 0.3)
    np.testing.assert_allclose(a6.end_effector(q)[0], arm("panda").end_effector(q7)[0],
                               atol=1e-12)
    np.testing.assert_allclose(a6.gravity_vector(q), arm("panda").gravity_vector(q7)[:6],
                               atol=1e-10)
    assert len(a6.collision_vertices()) == len(arm("panda").collision_vertices())


# --- refusals ----------------------------------------------------------------------------
def test_unknown_robot_lists_names() -> None:
    with pytest.raises(InputError) as err:
        UrdfArm(source="pandaa")
    msg = str(err.value)
    assert "\n" not in msg and "pandaa" in msg
    for name in EXPECTED_DOF:
        assert name in msg


def test_missing_urdf_path(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "robot.urdf"
    with pytest.raises(InputError, match="does not exist") as err:
        UrdfArm(source=str(missing))
    assert str(missing) in str(err.value)


def test_broken_urdf_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(InputError, match="cannot load URDF"):
        UrdfArm(source=str(path))


@pytest.mark.parametrize("q", [np.zeros(6), np.zeros(8), np.zeros((7, 1)),
                               np.array([0, 0, 0, np.nan, 0, 0, 0.0]),
                               np.array([0, 0, np.inf, 0, 0, 0, 0.0])])
def test_bad_q(q: np.ndarray) -> None:
    a = arm("panda")
    calls = [lambda: a.mass_matrix(q), lambda: a.gravity_vector(q),
             lambda: a.end_effector(q), lambda: a.joint_positions(q),
             lambda: a.link_frames(q), lambda: a.point(q, 2, [0, 0, 0]),
             lambda: a.mass_matrix_derivative(q),
             lambda: a.dynamics(q, np.zeros(7)), lambda: a.dynamics(np.zeros(7), q),
             lambda: a.coriolis_matrix(np.zeros(7), q)]
    for call in calls:
        with pytest.raises(InputError):
            call()


@pytest.mark.parametrize("kwargs, match", [
    ({"base": (0, 0, 0)}, "base"),
    ({"base": (0, 0, 0, 0, 0, float("nan"))}, "base"),
    ({"gravity": (0, -9.81)}, "gravity"),
    ({"locked": {"no_such_joint": 0.0}}, "no_such_joint"),
    ({"locked": {"panda_finger_joint1": 0.5}}, "outside the joint limits"),
    ({"locked": {f"panda_joint{k}": 0.0 for k in range(1, 8)}}, "no revolute joint"),
])
def test_bad_construction(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        UrdfArm(source="panda", **kwargs)


def test_bad_body_index() -> None:
    a = arm("ur5")
    with pytest.raises(InputError):
        a.point(np.zeros(6), 7, [0, 0, 0])
    with pytest.raises(InputError):
        a.point(np.zeros(6), -1, [0, 0, 0])


def test_mass_matrix_symmetrised_when_binding_fills_one_triangle() -> None:
    a = UrdfArm(source="ur5")
    q = random_q(a, np.random.default_rng(8))
    expected = a.mass_matrix(q)
    a._crba_symmetric = False          # the path taken when CRBA fills the upper part only
    np.testing.assert_array_equal(a.mass_matrix(q), expected)


@pytest.mark.parametrize("name", sorted(EXPECTED_DOF))
def test_compiled_serial_dynamics_equal_pinocchio(name: str) -> None:
    """The compiled Jacobian-based M, C qd and G (used by fused cell kernels) equal
    Pinocchio's CRBA and RNEA on every shipped robot, with a tilted base."""
    from coavoid.model.arms.serial_kernels import serial_dynamics

    arm = UrdfArm(source=name, base=[0.1, -0.2, 0.3, 0.2, -0.1, 0.4])
    ch = arm.serial_chain
    if ch is None:
        pytest.skip("not a plain revolute chain")
    assert arm.compiled_kernel == "serial"
    rng = np.random.default_rng(7)
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    for _ in range(10):
        q = rng.uniform(lo, hi)
        qd = rng.normal(scale=2.0, size=arm.n_dof)
        M, h, G = arm.dynamics(q, qd)
        M2, h2, G2 = serial_dynamics(q, qd, ch.placements, ch.axes, ch.base, ch.masses,
                                     ch.levers, ch.inertias, arm.gravity)
        np.testing.assert_allclose(M2, M, rtol=0, atol=1e-12 * np.abs(M).max())
        np.testing.assert_allclose(h2, h, rtol=0, atol=1e-11 * max(np.abs(h).max(), 1.0))
        np.testing.assert_allclose(G2, G, rtol=0, atol=1e-12 * max(np.abs(G).max(), 1.0))
