"""iCubs in their own PyBullet DIRECT clients: loading, torque control with a motor model, state readout.

`Simulation` is one robot's client, of the model `SimulationConfig.robot` names (`repro.envs.robots`). `step_robots`
advances several of them one control step with one batched motor model, and `read_states` reads all their states
at once: the PyBullet calls run robot after robot (each client is separate), the numpy around them once for all.

Force/torque sensors. The iCub's six-axis sensors sit on fixed joints between two links (legs: hip_2 | hip_3, feet:
ankle_2 | foot, arms: shoulder_3 | upper_arm in V2_7, shoulder_2 | shoulder_3 in V3), and `URDF_MERGE_FIXED_LINKS`
folds the child link into the parent, so no PyBullet joint carries the sensor's wrench. It is rebuilt from the
reaction wrench of the revolute joint just above the sensor, whose child is the sensor's parent link P
(`enableJointForceTorqueSensor` on hip_roll, ankle_roll, shoulder_yaw (V2_7) or shoulder_roll (V3)), read in world
axes about the joint (`JOINT_FEEDBACK_IN_WORLD_SPACE | JOINT_FEEDBACK_IN_JOINT_FRAME`):

* that reaction is the wrench P's parent exerts on P and everything below it; P's own weight is removed (P's mass
  and centre of mass from the source URDF) to leave the wrench P exerts on the sensor's child side. P's inertial
  force (its mass x acceleration) is not removed: P is a small link (0.1-0.7 kg), so the error is a few percent of
  the robot's weight in violent motion and nothing at rest;
* Bullet leaves the joint's velocity motor (our dry friction) out of the reaction's axial torque, so its torque
  (`getJointState`'s applied motor torque) is added back; the joint-limit torque, when the joint sits on a limit, is
  not (PyBullet does not report it);
* the result is the wrench the child side exerts on the parent side (the URDF's `child_to_parent`), moved to the
  sensor's origin and expressed in its frame (the URDF's `<frame>`): force (N), then torque (N m). V3 declares its
  foot sensors `parent_to_child`; they are reported child-to-parent too, so a slot means the same on both models, and
  V3's front and rear foot sensors share the foot slot (their sum, in the front sensor's frame).

Checked against statics in tests/envs/test_force_torque.py: a hanging robot's sensors read the weight and moment of
what hangs below them, and a standing robot's feet read its weight.

World offset and heading. Each robot stands in its own client on its own infinite plane, so the grid offset a
robot has in the world (`offset`) is not put into the simulation but reported beside its state
(`RobotState.world_offset`) and added by the world-frame observation: translating a robot alone on a uniform plane
changes nothing physical, and keeping it out of the physics keeps every robot's physics bit for bit the same
wherever its cell is (PyBullet's contact computations would round differently at large coordinates). The heading is
physical: the start pose is yawed about the vertical (gravity and the plane are symmetric under it).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import time

import numpy as np
import pybullet as p
import pybullet_data

from repro.envs.model import force_torque_sensors, prepare
from repro.envs.physics import SimulationConfig
from repro.envs.robots import GRAVITY, Robot, get_robot
from repro.robot import joints as joint_table
from repro.robot.joints import JOINT_NAMES
from repro.robot.state import BODY_NAMES, RobotState, conjugate, cross, multiply, rotate

# V2_7's PyBullet base frame (its root inertial frame) has +x to the robot's left, +y up the spine, +z to its front,
# each within ~13 deg: the identity lies it on its back (kept for the naive baseline of `repro bench`). The
# simulation starts every model from its exact root frame instead (`Simulation.start_orientation`).
SUPINE_ORIENTATION = (0.0, 0.0, 0.0, 1.0)
START_CLEARANCE = 0.005  # m between the lowest collision shape and the ground when the start pose is placed
STARTS = ("supine", "prone", "random")  # random: supine or prone, even odds
_GRAVITY = np.array([0.0, 0.0, -GRAVITY])  # m/s^2


def _quaternion(matrix: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(matrix).as_quat()  # (x, y, z, w)


def _axes_matrix(axes) -> np.ndarray:
    """Rotation whose columns are the canonical (left, up, front) axes in a frame, from `Robot.*_axes`."""
    matrix = np.zeros((3, 3))
    for column, (axis, sign) in enumerate(axes):
        matrix[axis, column] = sign
    return matrix


def _frame_matrix(spec: str) -> np.ndarray:
    """Rotation whose columns are the canonical x, y, z in the native link frame, from a `Robot.body_frames` entry."""
    return _axes_matrix([("xyz".index(spec[i + 1]), 1 if spec[i] == "+" else -1) for i in (0, 2, 4)])


def _yaw(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


@contextlib.contextmanager
def _quiet_stdout():
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)



class Simulation:
    """A single robot on a plane. `step(torque_command)` runs `substeps` physics steps, re-sending the torque.

    `model` is the robot (`repro.envs.robots.Robot`): its joint table drives the motor model. `offset` (m, world) is
    the robot's place on the world grid, reported with its state (module docstring).
    """

    def __init__(self, config: SimulationConfig | None = None):
        self.config = config = config or SimulationConfig()
        self.model: Robot = get_robot(config.robot)
        prepared = prepare(robot=self.model.model)
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=config.physics_dt,
            numSubSteps=0,
            numSolverIterations=config.solver_iterations,
            solverResidualThreshold=config.solver_residual_threshold,
            deterministicOverlappingPairs=1,
            # joint reactions (the F/T sensors) in world axes, moments about the joint: a readout setting only
            jointFeedbackMode=p.JOINT_FEEDBACK_IN_WORLD_SPACE | p.JOINT_FEEDBACK_IN_JOINT_FRAME,
            physicsClientId=c,
        )
        self.plane = p.loadURDF(str(pybullet_data.getDataPath()) + "/plane.urdf", physicsClientId=c)
        p.changeDynamics(self.plane, -1, lateralFriction=config.lateral_friction, physicsClientId=c)
        flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MERGE_FIXED_LINKS
        if config.self_collision:
            flags |= p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        urdf = prepared.render_urdf if config.render else prepared.train_urdf
        with _quiet_stdout():  # Bullet prints every merged link to the C stdout
            self.robot = p.loadURDF(str(urdf), [0, 0, 1], flags=flags, physicsClientId=c)

        by_name = {}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            if info[2] == p.JOINT_REVOLUTE:
                by_name[info[1].decode()] = (i, info[8], info[9], info[12].decode(), info[13])
        missing = set(JOINT_NAMES) - set(by_name)
        if missing or len(by_name) != len(JOINT_NAMES):
            raise RuntimeError(f"model joints do not match the joint table: missing {sorted(missing)}")
        self.joint_ids = [by_name[n][0] for n in JOINT_NAMES]
        self._index_order = np.argsort(self.joint_ids)  # JOINT_NAMES order -> the multibody's degree-of-freedom order
        self._mass_matrix_column = np.argsort(self._index_order)
        self._mass_matrix_order = np.concatenate([np.arange(6), 6 + self._mass_matrix_column])
        self.lower = np.array([by_name[n][1] for n in JOINT_NAMES])
        self.upper = np.array([by_name[n][2] for n in JOINT_NAMES])
        # body slot k is the child link of joint k - 1 (its link index is the joint's): the same slots on every model
        children = tuple(by_name[n][3] for n in JOINT_NAMES)
        if children != self.model.body_names[1:]:
            raise RuntimeError(f"{self.model.name}: the joints move {children}, not the stated {self.model.body_names}")
        self.link_ids = list(self.joint_ids)
        self.body_of_link = np.zeros(p.getNumJoints(self.robot, physicsClientId=c) + 1, dtype=int)
        self.body_of_link[np.array(self.link_ids) + 1] = np.arange(1, len(BODY_NAMES))  # link -1 is the root
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            p.changeDynamics(self.robot, i, lateralFriction=config.lateral_friction, physicsClientId=c)
        # The default velocity motors stay on as dry joint friction (an implicit, stable constraint); the motor
        # torque is added on top in TORQUE_CONTROL.
        for joint, friction in zip(self.joint_ids, self.model.friction_torque, strict=True):
            p.setJointMotorControl2(
                self.robot, joint, p.VELOCITY_CONTROL, targetVelocity=0, force=friction, physicsClientId=c
            )
            if not config.urdf_joint_damping:  # the motor model's back-EMF is the joint's velocity damping
                p.changeDynamics(self.robot, joint, jointDamping=0.0, physicsClientId=c)
        p.changeDynamics(self.robot, -1, lateralFriction=config.lateral_friction, physicsClientId=c)
        if config.friction_anchor:
            for i in range(-1, p.getNumJoints(self.robot, physicsClientId=c)):
                p.changeDynamics(self.robot, i, frictionAnchor=1, physicsClientId=c)
            p.changeDynamics(self.plane, -1, frictionAnchor=1, physicsClientId=c)
        self._setup_frames()
        self._setup_force_torque(prepared.source_urdf, {n: np.array(by_name[n][4]) for n in JOINT_NAMES})
        if config.self_collision:
            self._filter_resting_contacts()
        self._joint_state: tuple[np.ndarray, np.ndarray] | None = None  # (q, qd) as last read, None once stale
        with _quiet_stdout():  # Bullet warns about float-rounded joint axes when it builds its dynamics tree
            self._mass_matrix_raw()
        self._fresh = p.saveState(physicsClientId=c)  # restored at every reset: no solver warm-start carries over
        self.time = 0.0
        self.offset = np.zeros(3)

    def _setup_frames(self) -> None:
        """Each body slot's rotation from its native link frame to the state's (V2_7) convention, (B, 4)."""
        inertial = p.getDynamicsInfo(self.robot, -1, physicsClientId=self.client)[4]  # root_link -> base frame
        root = multiply(conjugate(np.array(inertial)), _quaternion(_axes_matrix(self.model.urdf_axes)))
        links = [_quaternion(_frame_matrix(spec)) for spec in self.model.body_frames[1:]]
        self.body_frames = np.array([root, *links])
        self._links_native = all(spec == "+x+y+z" for spec in self.model.body_frames[1:])

    def _setup_force_torque(self, source_urdf, axes: dict[str, np.ndarray]) -> None:
        """Where each F/T slot's wrench is read (module docstring): arrays over state.FORCE_TORQUE_SENSORS."""
        sensors = {sensor.name: sensor for sensor in force_torque_sensors(source_urdf)}
        slot_of_body = {name: k for k, name in enumerate(self.model.body_names)}
        joint, mass, com, point, frame, axis = [], [], [], [], [], []
        for names in self.model.force_torque_sensors:
            group = [sensors[n] for n in names]
            first = group[0]
            if any(g.parent != first.parent for g in group):
                raise ValueError(f"{self.model.name}: the sensors {names} of one slot must share their parent link")
            k = slot_of_body[first.parent] - 1  # the joint whose child is the sensor's parent link
            joint.append(k)
            mass.append(first.parent_mass)
            com.append(first.parent_com)
            to_joint = (np.array(first.joint_xyz), np.array(p.getQuaternionFromEuler(first.joint_rpy)))
            sensor_rotation = np.array(p.getQuaternionFromEuler(first.rpy))
            point.append(to_joint[0] + rotate(to_joint[1], np.array(first.xyz)))
            frames = {"sensor": multiply(to_joint[1], sensor_rotation), "child": to_joint[1], "parent": _yaw(0.0)}
            frame.append(frames[first.frame])
            axis.append(axes[JOINT_NAMES[k]])
            p.enableJointForceTorqueSensor(self.robot, self.joint_ids[k], 1, physicsClientId=self.client)
        self.ft_joint = np.array(joint)  # JOINT_NAMES index of the joint above each sensor (its child: link P)
        self.ft_parent_mass = np.array(mass)  # kg, P's own mass
        self.ft_parent_com = np.array(com)  # m, P's centre of mass in P's link frame
        self.ft_point = np.array(point)  # m, the sensor origin in P's link frame
        self.ft_frame = np.array(frame)  # the sensor frame's orientation in P's link frame
        self.ft_axis = np.array(axis)  # the joint's axis in P's link frame
        self.ft_local = np.stack([self.ft_point, self.ft_parent_com, self.ft_axis], axis=1)  # (S, 3, 3)

    def start_orientation(self, prone: bool = False, heading: float = 0.0) -> np.ndarray:
        """PyBullet base orientation that lies the robot on its back (or front), its head toward world +y rotated
        by `heading` (rad) about the vertical; exact from the root frame (`Robot.urdf_axes`)."""
        root = _yaw(heading)
        if prone:  # roll half a turn about the spine
            root = multiply(root, np.array([0.0, 1.0, 0.0, 0.0]))
        return multiply(root, conjugate(self.body_frames[0]))

    @property
    def mass(self) -> float:
        c = self.client
        return sum(p.getDynamicsInfo(self.robot, i, physicsClientId=c)[0] for i in range(-1, len(self.link_ids)))

    def _filter_resting_contacts(self) -> None:
        """Disable self-collision between link pairs that already touch in the neutral pose (mesh overlap)."""
        c = self.client
        self.set_pose([0, 0, 1], [0, 0, 0, 1], np.clip(np.zeros(len(self.joint_ids)), self.lower, self.upper))
        p.performCollisionDetection(physicsClientId=c)
        for contact in p.getContactPoints(self.robot, self.robot, physicsClientId=c):
            p.setCollisionFilterPair(self.robot, self.robot, contact[3], contact[4], 0, physicsClientId=c)

    def set_pose(self, position, orientation, joint_position, base_velocity=(0, 0, 0), joint_velocity=None) -> None:
        """Teleport the robot (positions m, quaternion xyzw, angles rad), velocities zero unless given."""
        c = self.client
        self._joint_state = None
        p.resetBasePositionAndOrientation(self.robot, position, orientation, physicsClientId=c)
        p.resetBaseVelocity(self.robot, base_velocity, [0, 0, 0], physicsClientId=c)
        qd = np.zeros(len(self.joint_ids)) if joint_velocity is None else joint_velocity
        for j, q, v in zip(self.joint_ids, joint_position, qd, strict=True):
            p.resetJointState(self.robot, j, float(q), float(v), physicsClientId=c)

    def ground_clearance(self) -> float:
        """Distance (m) between the robot's collision shapes and the ground plane (negative if penetrating)."""
        c = self.client
        points = p.getClosestPoints(self.robot, self.plane, distance=2.0, physicsClientId=c)
        return min(cp[8] for cp in points) if points else 2.0

    def self_penetrating(self) -> bool:
        c = self.client
        p.performCollisionDetection(physicsClientId=c)
        return any(cp[8] < -0.005 for cp in p.getContactPoints(self.robot, self.robot, physicsClientId=c))

    def reset(self, rng: np.random.Generator, strength: float = 1.0, start: str = "supine",
              random_heading: bool = False) -> None:  # fmt: skip
        """Lie the robot down with random joint angles inside limits, then let it settle.

        `start` is "supine", "prone" or "random" (either, even odds, and always a random heading); the heading is
        uniform in [0, 2 pi) when `random_heading`. Both are drawn from `rng` before the joint angles. It settles
        with zero torque under the actuator `strength` of the episode's first step (the clamp coefficient), so that
        the episode starts at rest.
        """
        if start not in STARTS:
            raise ValueError(f"unknown start {start!r}; valid: {', '.join(STARTS)}")
        prone = start == "prone" or (start == "random" and rng.random() < 0.5)
        heading = rng.uniform(0.0, 2 * np.pi) if random_heading or start == "random" else 0.0
        p.restoreState(self._fresh, physicsClientId=self.client)
        self._joint_state = None
        middle = (self.lower + self.upper) / 2
        half = (self.upper - self.lower) / 2 * self.config.start_pose_fraction
        orientation = self.start_orientation(prone, heading)
        for _ in range(20):  # redraw poses whose limbs interpenetrate
            q = rng.uniform(middle - half, middle + half)
            self.set_pose([0, 0, 1], orientation, q)
            if not self.config.self_collision or not self.self_penetrating():
                break
        self.set_pose([0, 0, 1 - self.ground_clearance() + START_CLEARANCE], orientation, q)
        zero = np.zeros(len(self.joint_ids))
        for _ in range(self.config.settle_steps):
            self.step(zero, strength)
        self.time = 0.0

    def reset_supine(self, rng: np.random.Generator, strength: float = 1.0) -> None:
        """`reset` on the back with heading 0."""
        self.reset(rng, strength)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (rad) and speeds (rad/s) in JOINT_NAMES order; read once per physics step at most."""
        if self._joint_state is None:
            states = p.getJointStates(self.robot, self.joint_ids, physicsClientId=self.client)
            self._joint_state = (np.array([s[0] for s in states]), np.array([s[1] for s in states]))
        return self._joint_state

    def _mass_matrix_raw(self) -> np.ndarray:
        """The mass matrix in the multibody's degree-of-freedom order (fromiter: ~2x faster than np.array here)."""
        q = self.joint_state()[0][self._index_order]
        rows = p.calculateMassMatrix(self.robot, q.tolist(), physicsClientId=self.client)
        n = len(rows)
        return np.fromiter(itertools.chain.from_iterable(rows), np.float64, count=n * n).reshape(n, n)

    def apply_and_step(self, torque: np.ndarray) -> None:
        """One physics step with these joint torques (N m, JOINT_NAMES order); TORQUE_CONTROL lasts one step."""
        c = self.client
        p.setJointMotorControlArray(self.robot, self.joint_ids, p.TORQUE_CONTROL, forces=torque.tolist(),
                                    physicsClientId=c)  # fmt: skip
        p.stepSimulation(physicsClientId=c)
        self._joint_state = None

    def step(self, torque_command: np.ndarray, strength: float = 1.0) -> np.ndarray:
        """Advance one control step (see `step_robots`). Returns the mean applied torque (N m)."""
        return step_robots([self], torque_command[None], np.array([strength]))[0]

    def state(self) -> RobotState:
        """Read the robot state (one robot: leading axis of length 1)."""
        return read_states([self])

    def _read(self) -> tuple:
        """The raw PyBullet readout of `read_states` (world frame, native link frames, no offset)."""
        c = self.client
        base_pos, base_orn = p.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        base_lin, base_ang = p.getBaseVelocity(self.robot, physicsClientId=c)
        states = p.getJointStates(self.robot, self.joint_ids, physicsClientId=c)  # `read_states` caches q, qd
        reaction = [states[k][2] for k in self.ft_joint]
        friction = [states[k][3] for k in self.ft_joint]
        links = p.getLinkStates(self.robot, self.link_ids, computeLinkVelocity=1, physicsClientId=c)
        # one row per link: centre of mass, frame position, frame orientation, linear and angular velocity
        rows = itertools.chain.from_iterable(s[0] + s[4] + s[5] + s[6] + s[7] for s in links)
        link = np.fromiter(rows, np.float64, count=16 * len(links)).reshape(len(links), 16)
        contact = np.zeros(len(BODY_NAMES), dtype=bool)
        for cp in p.getContactPoints(self.robot, self.plane, physicsClientId=c):
            contact[self.body_of_link[cp[3] + 1]] = True
        return (
            base_pos, base_orn, base_lin, base_ang, [s[0] for s in states], [s[1] for s in states],
            link, contact, reaction, friction, self.time, self.offset,
        )  # fmt: skip

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None


class StepTimer:
    """Seconds spent in each named part of the step, summed (`repro bench` reads them; off by default)."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.seconds: dict[str, float] = {}
        self.steps = 0

    @contextlib.contextmanager
    def __call__(self, part: str):
        start = time.perf_counter()
        yield
        self.seconds[part] = self.seconds.get(part, 0.0) + time.perf_counter() - start

    def milliseconds_per_step(self) -> dict[str, float]:
        return {part: 1e3 * s / max(self.steps, 1) for part, s in self.seconds.items()}


def untimed(part: str):
    return contextlib.nullcontext()


def step_robots(sims: list[Simulation], torque_command: np.ndarray, strength: np.ndarray, timer=untimed) -> np.ndarray:
    """Advance every simulation one control step under `torque_command` (k, J) N m through the motor model.

    `strength` (k,) in [0, 1] scales the whole actuator (the clamp coefficient): its torque and its back-EMF damping,
    so a weak robot still reaches the no-load speeds. The mass matrices are read once per control step, the joint
    states once per physics step (the first from the last state read). Returns the mean applied torque (k, J).
    """
    config, model = sims[0].config, _one_model(sims)
    stall, damping = model.stall_torque, model.back_emf_damping
    with timer("motor_model"):
        order = sims[0]._mass_matrix_order  # one model: one order, applied to all robots at once
        raw = np.stack([sim._mass_matrix_raw() for sim in sims])
        inverse_inertia = np.linalg.inv(raw[:, order][:, :, order])[:, 6:, 6:]  # joint block
        solve = joint_table.motor_solve(inverse_inertia, strength, config.physics_dt, damping)
        lower, upper = np.stack([sim.lower for sim in sims]), np.stack([sim.upper for sim in sims])
    applied = np.zeros_like(torque_command)
    for _ in range(config.substeps):
        with timer("motor_model"):
            position, velocity = (np.stack(a) for a in zip(*(sim.joint_state() for sim in sims), strict=True))
            torque = joint_table.motor_torque(torque_command, velocity, solve, strength, stall, damping)
            torque = joint_table.limit_guard(torque, position, velocity, inverse_inertia, lower, upper,
                                             config.physics_dt, strength, stall, config.limit_margin,
                                             config.end_stop)  # fmt: skip
        with timer("physics"):
            for sim, tau in zip(sims, torque, strict=True):
                sim.apply_and_step(tau)
        applied += torque
    for sim in sims:
        sim.time += config.control_dt
    return applied / config.substeps


_LINK_COLUMNS = ((0, 3), (3, 6), (6, 10), (10, 13), (13, 16))  # `Simulation._read`'s link rows


def _one_model(sims: list[Simulation]) -> Robot:
    model = sims[0].model
    if any(sim.model is not model for sim in sims):
        raise ValueError("robots of one batch must be the same model")
    return model


def read_states(sims: list[Simulation]) -> RobotState:
    """The state of every simulation, one robot per row: PyBullet calls robot after robot, the rest one numpy pass.

    Link velocities are moved from the links' centres of mass (where PyBullet gives them) to their frame origins
    (where `body_position` is), link orientations re-expressed in the state's convention (`Robot.body_frames`), the
    F/T wrenches rebuilt (module docstring); the world offsets ride along (`RobotState.world_offset`).
    """
    first = sims[0]
    _one_model(sims)
    raw = [np.array(a, dtype=np.float64) for a in zip(*(sim._read() for sim in sims), strict=True)]
    base_pos, base_orn, base_lin, base_ang, q, qd, link, contact, reaction, friction, time, offset = raw
    link_com, link_pos, link_orn, link_lin, link_ang = (link[..., a:b] for a, b in _LINK_COLUMNS)
    for sim, position, velocity in zip(sims, q, qd, strict=True):
        sim._joint_state = (position, velocity)  # the next step's first motor-model read
    link_lin = link_lin + cross(link_ang, link_pos - link_com)  # velocity of the frame origin
    native = np.concatenate([base_orn[:, None], link_orn], axis=1)
    if first._links_native:  # V2_7: only the root frame is renamed
        orientation = native.copy()
        orientation[:, 0] = multiply(native[:, 0], first.body_frames[0])
    else:
        orientation = multiply(native, first.body_frames)
    force_torque, sensor_orientation = _force_torque(first, link_orn, reaction, friction)
    return RobotState(
        base_position=base_pos,
        base_orientation=orientation[:, 0].copy(),
        base_linear_velocity=base_lin,
        base_angular_velocity=base_ang,
        joint_position=q,
        joint_velocity=qd,
        body_position=np.concatenate([base_pos[:, None], link_pos], axis=1),
        body_orientation=orientation,
        body_linear_velocity=np.concatenate([base_lin[:, None], link_lin], axis=1),
        body_angular_velocity=np.concatenate([base_ang[:, None], link_ang], axis=1),
        body_contact=contact.astype(bool),
        time=time,
        force_torque=force_torque,
        sensor_orientation=sensor_orientation,
        world_offset=offset,
        robot=first.model.name,
    )


def _force_torque(sim: Simulation, link_orn, reaction, friction) -> tuple[np.ndarray, np.ndarray]:
    """F/T wrenches (k, S, 6) in their sensor frames and the frames' world orientations (k, S, 4).

    The joint above each sensor sits at the origin of P's link frame, so lever arms are taken from there."""
    rotation = link_orn[:, sim.ft_joint]
    force, moment = reaction[..., :3], reaction[..., 3:]  # P's parent on P and below, about the joint, world axes
    # one rotation for the sensor origin, P's centre of mass and the joint axis (P frame -> world)
    point, com, axis = np.moveaxis(rotate(rotation[:, :, None], sim.ft_local), 2, 0)
    moment = moment + friction[..., None] * axis  # the velocity motor's axial torque, left out by Bullet
    weight = sim.ft_parent_mass[:, None] * _GRAVITY  # (S, 3)
    # P in equilibrium under its parent, its weight and the sensor's child side: what P exerts on the child side,
    # about the sensor (at `point`, relative to P's origin); the child side exerts the opposite on P
    on_child = force + weight
    on_child_moment = moment - cross(point, force) + cross(com - point, weight)
    frame = multiply(rotation, np.broadcast_to(sim.ft_frame, rotation.shape))
    local = rotate(conjugate(frame)[:, :, None], -np.stack([on_child, on_child_moment], axis=2))
    wrench = local.reshape(*local.shape[:2], 6)
    return wrench, frame
