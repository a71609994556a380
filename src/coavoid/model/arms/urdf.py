"""Spatial serial arms read from URDF files, with Pinocchio doing the rigid-body work.

:class:`UrdfArm` implements :class:`coavoid.model.arms.base.Arm` (``mass_matrix``,
``coriolis_matrix``, ``gravity_vector``, ``dynamics``, ``end_effector``, ``point``,
``joint_positions``, ...) for a robot described by a URDF file.  The robots known by name
are in :mod:`coavoid.model.arms.robots`, the compiled serial kernels in
:mod:`coavoid.model.arms.serial_kernels`.

Model.  The URDF is parsed by ``pinocchio.buildModelsFromUrdf`` (kinematic model and
collision geometry).  The *arm* is the chain of revolute joints from the root to the
end-effector frame; every other joint (gripper fingers, jaws, a second branch) is locked
through ``pinocchio.buildReducedModel`` at its neutral value or at the value given in
``locked``.  The reduced model has exactly ``n_dof`` revolute joints, numbered 1..n from
the root, and its configuration is the vector of joint angles (continuous joints, which
Pinocchio stores as ``(cos, sin)`` pairs, are converted internally).

World frame.  ``base = [x, y, z, roll, pitch, yaw]`` is the placement of the robot's
root link in the world, with the URDF's rpy convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
It is applied inside the model: the placements of the joints, frames and collision
objects attached to the universe are premultiplied by it, so every position, Jacobian and
gravity vector below is in the world frame and ``gravity`` is the world gravity vector.

Bodies.  ``B = n_dof + 1`` bodies: body 0 is the part fixed to the base (its frame is
the base placement itself, its Jacobians are zero), body ``k`` (1..n) is the rigid body
moved by kept joint ``k``, with the joint frame as body frame.  Geometry attached to a
locked joint belongs to the kept body it is rigidly attached to.

Dynamics.  ``M(q) qdd + C(q, qd) qd + G(q) = tau`` with ``M`` from CRBA (symmetrised:
CRBA fills the upper triangle only), ``C`` the Christoffel Coriolis matrix of
``pinocchio.computeCoriolisMatrix`` (so ``Mdot - 2 C`` is skew-symmetric) and ``G`` from
``pinocchio.computeGeneralizedGravity``.  Rotor inertia (``armature``) and joint
friction/damping of the URDF are not modelled.

Joint limits.  ``lower`` / ``upper`` are the URDF limits; continuous joints have
``-inf`` / ``inf``.  A revolute joint whose URDF limits are degenerate (``lower >=
upper``, e.g. the ``0 0`` placeholders of the double pendulum) is treated as unlimited.
``effort_limit`` / ``velocity_limit`` are the reduced model's ``effortLimit`` /
``velocityLimit`` (the URDF's ``<limit effort velocity>``); a value of 0 or none (both
unspecified in URDF) is ``inf``.  The constructor's ``effort_limit`` / ``velocity_limit``
and :meth:`UrdfArm.with_limits` override them per joint.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ClassVar
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from coavoid.errors import InputError
from coavoid.model.arms.base import Kernel, joint_path, joint_vector, limit_vector
from coavoid.model.arms.paths import serial_gravity_path, serial_point_path
from coavoid.model.arms.robots import ROBOTS, RobotEntry, robot_names, robots_folder, share_folder
from coavoid.model.arms.serial_kernels import SerialChain, serial_frames, serial_point
from coavoid.model.geometry.shapes import shape_vertices

FloatArray = np.ndarray

__all__ = ["UrdfArm"]


def _vec(name: str, values: Sequence[float] | FloatArray, n: int) -> FloatArray:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {n} numbers, got {values!r}") from None
    if arr.shape[0] != n:
        raise InputError(f"{name}: expected {n} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: values must be finite")
    return arr


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _is_revolute(joint: Any) -> bool:
    short = joint.shortname()
    return bool(short.startswith("JointModelR") and joint.nv == 1)


def _frame_id(model: Any, name: str) -> int:
    """Id of the frame ``name``, the link (BODY) frame if several share the name."""
    fid = model.getFrameId(name, pin.FrameType.BODY)
    if fid < model.nframes:
        return int(fid)
    for i, frame in enumerate(model.frames):
        if frame.name == name:
            return i
    raise InputError(f"source: no frame {name!r} in the model")


def _is_continuous(joint: Any) -> bool:
    return bool(joint.nq == 2 and joint.nv == 1)


_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0)}


def _check_urdf_text(path: Path) -> None:
    """Refuse what the URDF parser would accept in silence or with noise only.

    A link mass that is not a finite number >= 0 (urdfdom drops an unparsable inertial
    with a message on stderr and goes on), and a link with two parent joints (a closed
    chain, which a URDF cannot describe).

    Raises:
        InputError: For the first such link, or a file that is not XML.
    """
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, OSError) as exc:
        raise InputError(f"source: cannot load URDF {str(path)!r}: not valid XML "
                         f"({' '.join(str(exc).split())})") from None
    for link in root.iter("link"):
        mass = link.find("inertial/mass")
        if mass is None:
            continue
        text = mass.get("value", "")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value >= 0.0):
            raise InputError(f"source: link {link.get('name')!r} of {path.name} has mass "
                             f"{text!r}; a mass must be a finite number >= 0 kg")
    parents: dict[str, str] = {}
    for joint in root.iter("joint"):
        child = joint.find("child")
        if child is None:
            continue
        name = child.get("link", "")
        if name in parents:
            raise InputError(f"source: link {name!r} of {path.name} has two parents (joints "
                             f"{parents[name]!r} and {joint.get('name')!r}); a URDF is a "
                             "tree")
        parents[name] = str(joint.get("name"))


@contextmanager
def _quiet_stderr() -> Iterator[list[str]]:
    """Send what C code writes to file descriptor 2 to a temporary file.

    urdfdom and Pinocchio print parser messages straight to fd 2, past ``sys.stderr``;
    the command line must keep its one-line contract.  Yields a list that holds the
    captured text once the block has ended.
    """
    fd = 2  # C code writes to fd 2, whatever Python's sys.stderr is
    sys.stderr.flush()
    try:
        saved = os.dup(fd)
    except OSError:  # pragma: no cover - no fd 2 at all
        yield []
        return
    captured: list[str] = []
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), fd)
        try:
            yield captured
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            captured.append(sink.read().decode("utf-8", "replace"))


def _first_error(noise: str) -> str:
    """Return the parser's first ``Error:`` message of ``noise`` on one line (or "")."""
    for line in noise.splitlines():
        line = line.strip()
        if line.startswith("Error:"):
            return " ".join(line[len("Error:"):].split())
    return ""


def _each_sample(qs: FloatArray, fn: Callable[[FloatArray], FloatArray], width: int
                 ) -> FloatArray:
    """Return ``fn(q)`` (``width`` values) for each row ``q`` of ``qs``, stacked."""
    out = np.empty((qs.shape[0], width))
    for k in range(qs.shape[0]):
        out[k] = fn(qs[k])
    return out


class UrdfArm:
    """A serial arm of revolute joints read from a URDF file (see the module docstring).

    For a file that is not a shipped robot the end effector is the link frame reached
    through the most revolute joints (ties: fewest other movable joints, then the last in
    the file), and the arm is the revolute joints on the way to it.  All arguments are
    keyword-only.

    Args:
        source: A shipped robot name (see
            :func:`~coavoid.model.arms.robots.robot_names`; an optional ``urdf:`` prefix
            is accepted) or the path of a URDF file (``~`` expanded).
        base: Placement of the root link in the world, ``[x, y, z, roll, pitch, yaw]``
            [m, rad] (rpy as in URDF: ``R = Rz(yaw) Ry(pitch) Rx(roll)``).
        name: The arm's name (labels, file names), non-empty.
        gravity: The world gravity vector [m/s^2], 3 values.
        locked: Joint names mapped to the values at which they are locked [rad or m]
            (any joint of the file may be locked, arm joints included).
        effort_limit: Override of the URDF's effort limits [N m]: one value or one per
            kept joint, each > 0 (``inf``: none); ``None`` keeps the file's.
        velocity_limit: Override of its velocity limits [rad/s], the same forms.

    Attributes:
        name: The arm's name.
        base: The base placement, shape ``(6,)`` [m, rad].
        gravity: The world gravity vector, shape ``(3,)`` [m/s^2].
        source: The ``source`` argument as given.
        robot: The shipped robot's name, ``None`` for another file.
        urdf_path: The resolved URDF file.
        n_dof: Number of kept (arm) joints ``n``.
        joint_names: Names of the kept joints, root first.
        lower: Lower joint limits, shape ``(n,)`` [rad] (``-inf`` where unlimited).
        upper: Upper joint limits, shape ``(n,)`` [rad] (``inf`` where unlimited).
        effort_limit: Joint torque limits, shape ``(n,)`` [N m] (``inf`` where none).
        velocity_limit: Joint speed limits, shape ``(n,)`` [rad/s] (``inf`` where none).
        locked: Every locked joint of the file and its value.
        ee_frame_name: Name of the URDF frame the end effector is attached to.
        ee_offset: The end-effector point in that frame, shape ``(3,)`` [m].
        base_placement: The base placement as a ``pinocchio.SE3``.
        model: The reduced Pinocchio model (base placement applied).
        data: Its Pinocchio data.
        collision_model: The Pinocchio collision model of the reduced model.

    Raises:
        InputError: If ``name``, ``base``, ``gravity``, ``locked`` or a limit is
            malformed, the robot or file is unknown or cannot be loaded, or Pinocchio is
            missing.
    """

    #: a URDF arm is spatial: drawn in 3-D, with its own collision geometry
    planar: ClassVar[bool] = False

    def __init__(
        self,
        *,
        source: str,
        base: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        name: str = "arm",
        gravity: Sequence[float] = (0.0, 0.0, -9.81),
        locked: Mapping[str, float] | None = None,
        effort_limit: float | Sequence[float] | None = None,
        velocity_limit: float | Sequence[float] | None = None,
    ) -> None:
        if not isinstance(name, str) or not name:
            raise InputError("name: expected a non-empty string")
        self.name = name
        self.base = _vec("base", base, 6)
        self.gravity = _vec("gravity", gravity, 3)
        if locked is not None and not isinstance(locked, Mapping):
            raise InputError("locked: expected a mapping of joint names to values")
        user_locked = dict(locked or {})

        urdf_path, entry, robot = self._resolve(source)
        self.source = source
        self.robot = robot
        self.urdf_path = urdf_path
        share = share_folder()
        dirs = [str(share)] + [str(p) for p in list(urdf_path.parents)[:3]]
        _check_urdf_text(urdf_path)
        with _quiet_stderr() as noise:
            try:
                # collision geometry only: the visual meshes took 1-1.5 s per arm to load
                full, geom = pin.buildModelsFromUrdf(
                    str(urdf_path), package_dirs=dirs,
                    geometry_types=pin.GeometryType.COLLISION)
                failure = None
            except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on bad files
                failure = " ".join(str(exc).split())
        if failure is not None:
            detail = _first_error("".join(noise))
            raise InputError(f"source: cannot load URDF {str(urdf_path)!r}: {failure}"
                             + (f" ({detail})" if detail else ""))

        ee_frame, kept = self._choose_chain(full, entry, user_locked)
        self._reduce(full, geom, kept, entry, user_locked)
        self._check_masses()
        self._add_end_effector(ee_frame, entry)
        self._place_base()
        self.data = self.model.createData()
        self._check_serial()
        # Some Pinocchio bindings return the CRBA result already symmetrised; check once
        # (at a generic configuration) instead of copying the triangle on every call.
        self._tril = np.tril_indices(self.n_dof, -1)
        self._support_mask = np.tri(self.n_dof + 1, self.n_dof, -1)[:, None, :]
        self._crba_symmetric = False
        rng = np.random.default_rng(0)
        probe = np.array(pin.crba(self.model, self.data,
                                  self.configuration(rng.uniform(-1.0, 1.0, self.n_dof))))
        self._crba_symmetric = bool(np.array_equal(probe, probe.T))
        self._setup_fast_kinematics()
        self._set_limits(effort_limit, velocity_limit)

    def _set_limits(self, effort: object, velocity: object) -> None:
        """Set the effort and velocity limits: the file's, or the overrides given."""
        if effort is not None:
            self.effort_limit = limit_vector(effort, self.n_dof, self.name, "effort_limit")
        if velocity is not None:
            self.velocity_limit = limit_vector(velocity, self.n_dof, self.name,
                                               "velocity_limit")

    def _setup_fast_kinematics(self) -> None:
        """Set the end-effector body and point and the compiled serial chain.

        The :class:`SerialChain` of the compiled kinematics and dynamics is built when the
        reduced model is a plain serial chain of revolute joints
        (``compiled_kernel = "serial"``; else ``None`` and Pinocchio is used).
        """
        frame = self.model.frames[self._ee]
        #: the end-effector point: body ``ee_body``, ``ee_local`` in that body's frame
        self.ee_body = int(frame.parentJoint)
        self.ee_local = np.array(frame.placement.translation, dtype=float)
        #: the fused cell kernel serving this arm (see :mod:`coavoid.model.arms.base`)
        self.compiled_kernel: Kernel | None = None
        #: parameters of the compiled serial kernels (``None`` unless ``compiled_kernel``)
        self.serial_chain: SerialChain | None = None
        if not self._plain:
            return
        placements = np.empty((self.n_dof, 4, 4))
        axes = np.empty((self.n_dof, 3))
        for k in range(1, self.n_dof + 1):
            if self.model.parents[k] != k - 1:
                return
            jm = self.model.joints[k]
            name = jm.shortname()
            if name in _AXES:
                axes[k - 1] = _AXES[name]
            elif name == "JointModelRevoluteUnaligned":
                axes[k - 1] = np.asarray(jm.extract().axis, dtype=float)
            else:
                return
            placements[k - 1] = self.model.jointPlacements[k].homogeneous
        inert = [self.model.inertias[k] for k in range(1, self.n_dof + 1)]
        self.serial_chain = SerialChain(
            placements=placements, axes=axes,
            base=np.array(self.base_placement.homogeneous, dtype=float),
            masses=np.array([float(i.mass) for i in inert]),
            levers=np.array([np.asarray(i.lever, dtype=float) for i in inert]),
            inertias=np.array([np.asarray(i.inertia, dtype=float) for i in inert]))
        self.compiled_kernel = "serial"

    # --- construction ---------------------------------------------------------------
    def _check_masses(self) -> None:
        """Refuse a moving body without mass (its joint's row of ``M`` could vanish)."""
        model = self.model
        for k in range(1, model.njoints):
            mass = float(model.inertias[k].mass)
            if not mass > 0.0:
                links = [f.name for f in model.frames
                         if int(f.parentJoint) == k and f.type == pin.FrameType.BODY]
                link = f"link {links[0]!r}, " if links else ""
                raise InputError(f"source: the body moved by joint {model.names[k]!r} ({link}"
                                 f"with every link fixed to it) has mass {mass:g} in "
                                 f"{self.urdf_path.name}; a moving body needs a mass > 0")

    @staticmethod
    def _resolve(source: str) -> tuple[Path, RobotEntry | None, str | None]:
        if not isinstance(source, str) or not source:
            raise InputError("source: expected a robot name or a URDF path")
        key = source[5:] if source.startswith("urdf:") else source
        folder = robots_folder()
        if key in ROBOTS:
            path = folder / ROBOTS[key].urdf
            if not path.is_file():
                raise InputError(f"source: URDF of {key!r} not found at {str(path)!r}; "
                                 "is example-robot-data installed?")
            return path, ROBOTS[key], key
        path = Path(os.path.expanduser(key))
        if path.is_file():
            resolved = path.resolve()
            for robot, entry in ROBOTS.items():  # a shipped file given by its path
                if (folder / entry.urdf).resolve() == resolved:
                    return resolved, entry, robot
            return resolved, None, None
        if path.is_dir():
            raise InputError(f"source: {key!r} is a directory, not a URDF file")
        if path.exists():
            raise InputError(f"source: {key!r} is not a regular file (a device, pipe or "
                             "socket), not a URDF file")
        looks_like_path = (os.sep in key or key.lower().endswith((".urdf", ".xml"))
                           or (os.altsep is not None and os.altsep in key))
        if looks_like_path:
            raise InputError(f"source: URDF file {key!r} does not exist")
        raise InputError(f"source: unknown robot {key!r} and no such file; valid names: "
                         + ", ".join(robot_names()))

    @staticmethod
    def _support(model: Any, joint: int) -> list[int]:
        chain = []
        while joint != 0:
            chain.append(joint)
            joint = model.parents[joint]
        return chain[::-1]

    def _choose_chain(
        self, full: Any, entry: RobotEntry | None, user_locked: dict[str, float]
    ) -> tuple[str, list[int]]:
        """The end-effector frame name and the kept joint ids of the full model."""
        names = list(full.names)
        for jn in user_locked:
            if jn not in names[1:]:
                raise InputError(f"locked: no joint {jn!r} in {self.urdf_path.name}")
        frames = full.frames
        if entry is not None:
            ee = entry.ee_frame
            if not full.existFrame(ee):
                raise InputError(f"source: frame {ee!r} missing from {self.urdf_path.name}")
            fid = _frame_id(full, ee)
        else:
            best: tuple[int, int, int] | None = None
            fid = 0
            for i, fr in enumerate(frames):
                if fr.type != pin.FrameType.BODY:
                    continue
                support = self._support(full, fr.parentJoint)
                rev = sum(1 for j in support if _is_revolute(full.joints[j]))
                key = (rev, rev - len(support), i)
                if best is None or key > best:
                    best, fid = key, i
            ee = frames[fid].name
        support = self._support(full, frames[fid].parentJoint)
        if entry is not None and entry.joints is not None:
            kept = []
            for jn in entry.joints:
                if jn not in names or names.index(jn) not in support:
                    raise InputError(f"source: joint {jn!r} is not on the chain to {ee!r}")
                kept.append(names.index(jn))
        else:
            kept = [j for j in support if _is_revolute(full.joints[j])]
        kept = [j for j in kept if names[j] not in user_locked]
        for j in kept:
            if not _is_revolute(full.joints[j]):
                raise InputError(f"source: joint {names[j]!r} is not revolute")
        if not kept:
            raise InputError(f"source: no revolute joint left on the chain to {ee!r}")
        return ee, sorted(kept)

    def _reduce(
        self, full: Any, geom: Any, kept: list[int], entry: RobotEntry | None,
        user_locked: dict[str, float],
    ) -> None:
        q_ref = pin.neutral(full)
        values = dict(entry.locked) if entry is not None else {}
        values.update(user_locked)
        names = list(full.names)
        to_lock = [j for j in range(1, full.njoints) if j not in kept]
        for j in to_lock:
            jn = names[j]
            if jn not in values:
                continue
            joint = full.joints[j]
            try:
                value = float(values[jn])
            except (TypeError, ValueError):
                raise InputError(f"locked.{jn}: expected a number") from None
            if not math.isfinite(value):
                raise InputError(f"locked.{jn}: value must be finite")
            if joint.nv != 1:
                raise InputError(f"locked.{jn}: only 1-DOF joints can be locked at a value")
            iq = joint.idx_q
            if _is_continuous(joint):
                q_ref[iq:iq + 2] = (math.cos(value), math.sin(value))
            else:
                lo = full.lowerPositionLimit[iq]
                hi = full.upperPositionLimit[iq]
                if lo < hi and not lo - 1e-12 <= value <= hi + 1e-12:
                    raise InputError(f"locked.{jn}: {value} outside the joint limits "
                                     f"[{lo}, {hi}]")
                q_ref[iq] = value
        self.locked = {names[j]: float(q_ref[full.joints[j].idx_q])
                       for j in to_lock if full.joints[j].nq == 1}
        if to_lock:
            # buildReducedModel looks the frame of a locked joint up by name alone and
            # fails when a link shares that name (so100: joint and link "gripper"), so
            # such frames are renamed while reducing and renamed back afterwards.
            lock_names = {names[j] for j in to_lock}
            renamed: dict[str, str] = {}
            for i, frame in enumerate(full.frames):
                if frame.name in lock_names and frame.type != pin.FrameType.JOINT:
                    tmp = f"{frame.name}@coavoid{i}"
                    renamed[tmp] = frame.name
                    full.frames[i].name = tmp
            model, cmodel = pin.buildReducedModel(full, geom, to_lock, q_ref)
            for i, frame in enumerate(model.frames):
                if frame.name in renamed:
                    model.frames[i].name = renamed[frame.name]
        else:
            model, cmodel = full, geom
        self.model = model
        self.collision_model = cmodel
        n = model.njoints - 1
        self.n_dof = n
        self.joint_names = tuple(model.names[1:])
        lower = np.full(n, -np.inf)
        upper = np.full(n, np.inf)
        self._continuous = np.zeros(n, dtype=bool)
        for k in range(n):
            joint = model.joints[k + 1]
            if _is_continuous(joint):
                self._continuous[k] = True
                continue
            lo = float(model.lowerPositionLimit[joint.idx_q])
            hi = float(model.upperPositionLimit[joint.idx_q])
            if lo < hi:
                lower[k], upper[k] = lo, hi
        self.lower, self.upper = lower, upper
        idx_v = [model.joints[k + 1].idx_v for k in range(n)]

        def unspecified_is_inf(values: Any) -> FloatArray:
            arr = np.array([float(values[i]) for i in idx_v])
            return np.where(arr > 0.0, arr, np.inf)  # 0 (or nothing) in URDF: no limit

        self.effort_limit = unspecified_is_inf(model.effortLimit)
        self.velocity_limit = unspecified_is_inf(model.velocityLimit)
        self._idx_q = np.array([model.joints[k + 1].idx_q for k in range(n)], dtype=int)
        self._plain = model.nq == n and not self._continuous.any()

    def _add_end_effector(self, ee: str, entry: RobotEntry | None) -> None:
        model = self.model
        fid = _frame_id(model, ee)
        frame = model.frames[fid]
        offset = np.asarray(entry.ee_offset if entry is not None else (0.0, 0.0, 0.0), float)
        placement = frame.placement * pin.SE3(np.eye(3), offset)
        self.ee_frame_name = ee
        self.ee_offset = offset
        self._ee = model.addFrame(pin.Frame("coavoid_end_effector", frame.parentJoint, fid,
                                            placement, pin.FrameType.OP_FRAME))

    def _place_base(self) -> None:
        x, y, z, roll, pitch, yaw = self.base
        self.base_placement = pin.SE3(pin.rpy.rpyToMatrix(roll, pitch, yaw),
                                      np.array([x, y, z]))
        T = self.base_placement
        model = self.model
        for j in range(1, model.njoints):
            if model.parents[j] == 0:
                model.jointPlacements[j] = T * model.jointPlacements[j]
        for i in range(model.nframes):
            if model.frames[i].parentJoint == 0:
                model.frames[i].placement = T * model.frames[i].placement
        for g in self.collision_model.geometryObjects:
            if g.parentJoint == 0:
                g.placement = T * g.placement
        model.gravity = pin.Motion(self.gravity, np.zeros(3))

    def _check_serial(self) -> None:
        for j in range(1, self.model.njoints):
            if self.model.parents[j] != j - 1:  # pragma: no cover - guaranteed by the rule
                raise InputError("source: the kept joints do not form a serial chain")

    def __repr__(self) -> str:
        return (f"UrdfArm(source={self.source!r}, name={self.name!r}, n_dof={self.n_dof}, "
                f"end_effector={self.ee_frame_name!r})")

    # --- helpers ----------------------------------------------------------------------
    def _q(self, q: FloatArray, name: str = "q") -> FloatArray:
        return joint_vector(q, self.n_dof, self.name, name)

    def configuration(self, q: FloatArray) -> FloatArray:
        """Return the Pinocchio configuration of the reduced model for the angles ``q``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            The configuration, shape ``(model.nq,)``: ``q`` itself, except that a
                continuous joint is stored as its ``(cos, sin)`` pair.

        Raises:
            InputError: If ``q`` has the wrong shape or a non-finite value.
        """
        q = self._q(q)
        if self._plain:
            return np.ascontiguousarray(q)
        out = np.empty(self.model.nq)
        for k in range(self.n_dof):
            i = self._idx_q[k]
            if self._continuous[k]:
                out[i], out[i + 1] = math.cos(q[k]), math.sin(q[k])
            else:
                out[i] = q[k]
        return out

    def _kinematics(self, q: FloatArray) -> None:
        pin.computeJointJacobians(self.model, self.data, self.configuration(q))

    # --- kinematics -------------------------------------------------------------------
    def end_effector(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return the world position and linear Jacobian of the end effector.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``(p, J)``: the position ``(3,)`` [m] and the linear Jacobian ``(3, n)``
                [m/rad], world-aligned.

        Raises:
            InputError: If ``q`` has the wrong shape or a non-finite value.
        """
        ch = self.serial_chain
        if ch is not None:
            return serial_point(self._q(q), ch.placements, ch.axes, ch.base, self.ee_body,
                                self.ee_local)
        self._kinematics(q)
        pin.updateFramePlacement(self.model, self.data, self._ee)
        J = pin.getFrameJacobian(self.model, self.data, self._ee,
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return self.data.oMf[self._ee].translation.copy(), np.array(J[:3])

    def end_effector_path(self, q_path: FloatArray) -> FloatArray:
        """Return the end-effector position at every sample of a joint path.

        Vectorised over the samples for a plain revolute chain
        (:func:`~coavoid.model.arms.paths.serial_point_path`); one Pinocchio forward
        kinematics per sample otherwise.

        Args:
            q_path: Joint angles [rad], shape ``(T, n)``.

        Returns:
            The positions of :meth:`end_effector`, ``(T, 3)`` [m].

        Raises:
            InputError: If ``q_path`` has the wrong shape.
        """
        qs = joint_path(q_path, self.n_dof, self.name)
        ch = self.serial_chain
        if ch is not None:
            return serial_point_path(qs, ch.placements, ch.axes, ch.base, self.ee_body,
                                     self.ee_local)
        return _each_sample(qs, lambda q: self.end_effector(q)[0], 3)

    def joint_positions(self, q: FloatArray) -> FloatArray:
        """Return the world origins of the kept joints and, last, the end effector.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            The positions, shape ``(n + 1, 3)`` [m].
        """
        pin.forwardKinematics(self.model, self.data, self.configuration(q))
        pin.updateFramePlacement(self.model, self.data, self._ee)
        pts = np.empty((self.n_dof + 1, 3))
        for k in range(self.n_dof):
            pts[k] = self.data.oMi[k + 1].translation
        pts[-1] = self.data.oMf[self._ee].translation
        return pts

    def link_frames(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return the frames and world-aligned Jacobians of the ``B = n + 1`` bodies.

        Body 0 is the base (frame = base placement, zero Jacobians); body ``k`` has the
        frame of kept joint ``k``; ``Jv`` is the linear Jacobian of its origin and ``Jw``
        its angular Jacobian, both in world axes.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``(R, o, Jv, Jw)``: shapes ``(B, 3, 3)``, ``(B, 3)`` [m], ``(B, 3, n)``
                [m/rad] and ``(B, 3, n)``.
        """
        ch = self.serial_chain
        if ch is not None:
            return serial_frames(self._q(q), ch.placements, ch.axes, ch.base)
        self._kinematics(q)
        n, B = self.n_dof, self.n_dof + 1
        H = np.empty((B, 4, 4))
        H[0] = self.base_placement.homogeneous
        oMi = self.data.oMi
        for k in range(1, B):
            H[k] = oMi[k].homogeneous
        R = H[:, :3, :3].copy()
        o = H[:, :3, 3].copy()
        # data.J holds the joint axes as world-frame twists (linear part at the world
        # origin); the velocity of body k's origin o_k is v + w x o_k, from the joints
        # that support body k (joints 1..k of the serial chain: columns 0..k-1).
        J = self.data.J
        wx, wy, wz = J[3][None, :], J[4][None, :], J[5][None, :]
        ox, oy, oz = o[:, 0:1], o[:, 1:2], o[:, 2:3]
        mask = self._support_mask                      # (B, 1, n), 1 where j < k
        Jw = mask * J[None, 3:]
        Jv = np.empty((B, 3, n))
        Jv[:, 0] = J[0] + wy * oz - wz * oy            # lin + w x o_k
        Jv[:, 1] = J[1] + wz * ox - wx * oz
        Jv[:, 2] = J[2] + wx * oy - wy * ox
        Jv *= mask
        return R, o, Jv, Jw

    def point(self, q: FloatArray, body: int, local_point: Sequence[float] | FloatArray
              ) -> tuple[FloatArray, FloatArray]:
        """Return the world position and linear Jacobian of a point fixed to ``body``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].
            body: Body index, 0 (the base) to ``n``.
            local_point: The point in that body's frame, 3 values [m].

        Returns:
            ``(p, J)``: the position ``(3,)`` [m] and the linear Jacobian ``(3, n)``
                [m/rad] (zero for body 0).

        Raises:
            InputError: If ``body`` is not an index in ``0..n``, or ``local_point`` or
                ``q`` is malformed.
        """
        if not (isinstance(body, int | np.integer) and 0 <= body <= self.n_dof):
            raise InputError(f"body: expected an index in 0..{self.n_dof}, got {body!r}")
        x = _vec("local_point", local_point, 3)
        if body == 0:
            self._q(q)
            T = self.base_placement
            return T.rotation @ x + T.translation, np.zeros((3, self.n_dof))
        self._kinematics(q)
        H = self.data.oMi[int(body)].homogeneous
        p = H[:3, :3] @ x + H[:3, 3]
        J = pin.getJointJacobian(self.model, self.data, int(body),
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return p, J[:3] - _skew(p - H[:3, 3]) @ J[3:]

    # --- dynamics ---------------------------------------------------------------------
    def _mass(self, qp: FloatArray) -> FloatArray:
        M = np.array(pin.crba(self.model, self.data, qp))
        if not self._crba_symmetric:  # the C++ algorithm fills the upper triangle only
            M[self._tril] = M.T[self._tril]
        return M

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Return the joint-space inertia matrix ``M(q)`` (CRBA, symmetrised).

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``M``, shape ``(n, n)`` [kg m^2], symmetric.
        """
        return self._mass(self.configuration(q))

    def coriolis_matrix(self, q: FloatArray, qd: FloatArray) -> FloatArray:
        """Return the Christoffel Coriolis matrix ``C(q, qd)``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].
            qd: Joint velocities, shape ``(n,)`` [rad/s].

        Returns:
            ``C``, shape ``(n, n)`` [kg m^2/s]; ``Mdot - 2 C`` is skew-symmetric.
        """
        qp, v = self.configuration(q), self._q(qd, "qd")
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, qp, v))

    def gravity_vector(self, q: FloatArray) -> FloatArray:
        """Return the gravity torques ``G(q) = dU/dq`` for the world gravity vector.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``G``, shape ``(n,)`` [N m].
        """
        return np.array(pin.computeGeneralizedGravity(self.model, self.data,
                                                      self.configuration(q)))

    def gravity_path(self, q_path: FloatArray) -> FloatArray:
        """Return the gravity torques at every sample of a joint path.

        Vectorised over the samples for a plain revolute chain
        (:func:`~coavoid.model.arms.paths.serial_gravity_path`); one Pinocchio call per
        sample otherwise.

        Args:
            q_path: Joint angles [rad], shape ``(T, n)``.

        Returns:
            The rows of :meth:`gravity_vector`, ``(T, n)`` [N m].

        Raises:
            InputError: If ``q_path`` has the wrong shape.
        """
        qs = joint_path(q_path, self.n_dof, self.name)
        ch = self.serial_chain
        if ch is not None:
            return serial_gravity_path(qs, ch.placements, ch.axes, ch.base, ch.masses,
                                       ch.levers, self.gravity)
        return _each_sample(qs, self.gravity_vector, self.n_dof)

    def with_limits(self, *, effort: float | Sequence[float] | FloatArray | None = None,
                    velocity: float | Sequence[float] | FloatArray | None = None
                    ) -> UrdfArm:
        """Return a copy with other effort and velocity limits.

        The copy shares the (read-only) Pinocchio model and has its own data.

        Args:
            effort: The copy's :attr:`effort_limit` [N m]: one value or one per joint,
                each > 0 (``inf``: none); ``None`` keeps this arm's.
            velocity: The copy's :attr:`velocity_limit` [rad/s], the same forms.

        Returns:
            The copy.

        Raises:
            InputError: A limit is not > 0 or the list has the wrong length.
        """
        other = copy.copy(self)
        other.data = self.model.createData()
        other._set_limits(self.effort_limit if effort is None else effort,
                          self.velocity_limit if velocity is None else velocity)
        return other

    def dynamics(self, q: FloatArray, qd: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return ``(M(q), C(q, qd) qd, G(q))`` in one call.

        ``C qd`` is Pinocchio's nonlinear effects minus ``G``: the same vector as the
        Christoffel ``C`` times ``qd``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].
            qd: Joint velocities, shape ``(n,)`` [rad/s].

        Returns:
            ``(M, Cqd, G)``: ``(n, n)`` [kg m^2], ``(n,)`` [N m] and ``(n,)`` [N m].
        """
        qp, v = self.configuration(q), self._q(qd, "qd")
        M = self._mass(qp)
        G = np.array(pin.computeGeneralizedGravity(self.model, self.data, qp))
        # C(q, qd) qd = nle(q, qd) - G(q): the same vector as the Christoffel C times qd
        Cqd = np.array(pin.nonLinearEffects(self.model, self.data, qp, v)) - G
        return M, Cqd, G

    def mass_matrix_derivative(self, q: FloatArray) -> FloatArray:
        """Return ``dM/dq``, with ``dM[i, j, k] = dM_ij / dq_k``.

        Exact: for the Christoffel matrix ``Mdot = C + C^T`` and ``C`` is linear in
        ``qd``, so ``dM/dq_k = C(q, e_k) + C(q, e_k)^T``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``dM``, shape ``(n, n, n)`` [kg m^2/rad].
        """
        qp = self.configuration(q)
        n = self.n_dof
        dM = np.empty((n, n, n))
        e = np.zeros(n)
        for k in range(n):
            e[:] = 0.0
            e[k] = 1.0
            C = np.array(pin.computeCoriolisMatrix(self.model, self.data, qp, e))
            dM[:, :, k] = C + C.T
        return dM

    def scaled(self, *, mass_factor: float = 1.0, inertia_factor: float = 1.0) -> UrdfArm:
        """Return a copy with scaled body masses and inertias.

        Body masses are multiplied by ``mass_factor`` and rotational inertias about the
        centres of mass by ``inertia_factor`` (kinematics, centres of mass and collision
        geometry kept; the bodies of locked joints are already merged into their
        parents): a controller's model with mass and inertia errors.  The copy has its
        own Pinocchio model and data; ``urdf_path`` still names the true file.

        Args:
            mass_factor: Factor on every body mass [1], finite and > 0.
            inertia_factor: Factor on every rotational inertia [1], finite and > 0.

        Returns:
            The scaled arm.

        Raises:
            InputError: If a factor is not finite or not > 0.
        """
        if not (mass_factor > 0 and inertia_factor > 0 and math.isfinite(mass_factor)
                and math.isfinite(inertia_factor)):
            raise InputError("mass_factor and inertia_factor must be finite and > 0")
        other = copy.copy(self)
        model = pin.Model(self.model)
        for k in range(1, model.njoints):
            inertia = model.inertias[k]
            model.inertias[k] = pin.Inertia(mass_factor * float(inertia.mass),
                                            np.array(inertia.lever, dtype=float),
                                            inertia_factor * np.array(inertia.inertia,
                                                                      dtype=float))
        other.model = model
        other.data = model.createData()
        other._setup_fast_kinematics()
        return other

    def potential_energy(self, q: FloatArray) -> float:
        """Return the gravitational potential energy ``U(q)``, with ``G = dU/dq``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``U`` [J].
        """
        return float(pin.computePotentialEnergy(self.model, self.data, self.configuration(q)))

    # --- geometry ---------------------------------------------------------------------
    def body_name(self, body: int) -> str:
        """Return the URDF link that names body ``body`` (reports, pair labels).

        Body 0 is named by the root link, body ``k`` by the first link that kept joint
        ``k`` moves (links rigidly attached further on, across locked joints, belong to
        the same body).

        Args:
            body: Body index, 0 (the base) to ``n``.

        Returns:
            The link's name, ``body<k>`` if no link frame belongs to the body.
        """
        for frame in self.model.frames:
            if frame.type == pin.FrameType.BODY and int(frame.parentJoint) == int(body):
                return str(frame.name)
        return f"body{body}"

    def collision_vertices(self) -> list[tuple[int, FloatArray, str]]:
        """Return ``(body, vertices, name)`` for every collision object of the arm.

        ``body`` is the body index (0..n, see :meth:`link_frames`) and the vertices are
        expressed in that body's frame (geometry placement and URDF mesh scale applied;
        Pinocchio bakes the scale into the loaded mesh).  Meshes give their (deduplicated)
        vertices and boxes their corners; spheres, cylinders, capsules and cones are a
        **sampled approximation**: points on the surface whose hull is slightly inscribed
        in the true shape (see :func:`~coavoid.model.geometry.shapes.shape_vertices`).
        Links without collision geometry in the URDF contribute nothing.

        Returns:
            One ``(body, vertices, name)`` per collision object: the body index, the
                vertices ``(k, 3)`` [m] in that body's frame and the object's name.

        Raises:
            InputError: If a collision shape has no vertex set (see
                :func:`~coavoid.model.geometry.shapes.shape_vertices`).
        """
        out: list[tuple[int, FloatArray, str]] = []
        T0inv = self.base_placement.inverse()
        for g in self.collision_model.geometryObjects:
            verts = shape_vertices(g.geometry, g.name)
            body = int(g.parentJoint)
            placement = T0inv * g.placement if body == 0 else g.placement
            local = verts @ placement.rotation.T + placement.translation
            out.append((body, local, g.name))
        return out
