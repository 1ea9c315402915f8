"""iCubs in their own PyBullet DIRECT clients: loading, torque control with a motor model, state readout.

`Simulation` is one robot's client. `step_robots` advances several of them one control step with one batched motor
model: the physics runs robot after robot (each client is separate), the numpy around it once for all robots.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
import pybullet as p
import pybullet_data

from repro.envs import joints as joint_table
from repro.envs.model import prepare
from repro.envs.state import BODY_NAMES, RobotState

# PyBullet's base frame is the root link's inertial frame, which in this model has +x to the robot's left, +y up the
# spine, +z to its front, each within ~18 deg (`test_root_frame_axes`): the identity orientation lies it on its back.
SUPINE_ORIENTATION = (0.0, 0.0, 0.0, 1.0)
START_CLEARANCE = 0.005  # m between the lowest collision shape and the ground when the start pose is placed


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


@dataclass(frozen=True)
class SimulationConfig:
    """Physics settings. The README's "Physics" section gives the evidence behind each default."""

    # 180 Hz, not 120: Bullet's joint limits act only once crossed, so a joint overshoots by about its speed x dt
    # (8 rad/s / 120 Hz = 0.067 rad); a resting robot also creeps more at 120 Hz (README, physics checks).
    physics_dt: float = 1.0 / 180.0  # s, one PyBullet step
    substeps: int = 3  # physics steps per control step (60 Hz control)
    self_collision: bool = True
    solver_iterations: int = 20  # 50 costs 1.2x for no visible difference (README, physics checks)
    solver_residual_threshold: float = 1e-5  # 1e-4 (the probe's) lets a resting robot creep
    urdf_joint_damping: bool = False  # keep the URDF's placeholder <dynamics damping="1.0"> (applied explicitly)
    friction_anchor: bool = True  # Bullet's friction anchors: resting contacts hold instead of creeping
    lateral_friction: float = 0.8
    start_pose_fraction: float = 0.5  # random start angles span this fraction of each joint's range
    settle_steps: int = 90  # control steps with zero torque after placing the robot on the ground
    render: bool = False  # load visual meshes (for rendering only)

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.substeps


class Simulation:
    """A single robot on a plane. `step(torque_command)` runs `substeps` physics steps, re-sending the torque."""

    def __init__(self, config: SimulationConfig = SimulationConfig()):
        self.config = config
        model = prepare()
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=config.physics_dt,
            numSubSteps=0,
            numSolverIterations=config.solver_iterations,
            solverResidualThreshold=config.solver_residual_threshold,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        self.plane = p.loadURDF(str(pybullet_data.getDataPath()) + "/plane.urdf", physicsClientId=c)
        p.changeDynamics(self.plane, -1, lateralFriction=config.lateral_friction, physicsClientId=c)
        flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MERGE_FIXED_LINKS
        if config.self_collision:
            flags |= p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        urdf = model.render_urdf if config.render else model.train_urdf
        with _quiet_stdout():  # Bullet prints every merged link to the C stdout
            self.robot = p.loadURDF(str(urdf), [0, 0, 1], flags=flags, physicsClientId=c)

        by_name = {}
        link_names = {}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            link_names[info[12].decode()] = i
            if info[2] == p.JOINT_REVOLUTE:
                by_name[info[1].decode()] = (i, info[8], info[9])
        missing = set(joint_table.JOINT_NAMES) - set(by_name)
        if missing or len(by_name) != len(joint_table.JOINT_NAMES):
            raise RuntimeError(f"model joints do not match the joint table: missing {sorted(missing)}")
        self.joint_ids = [by_name[n][0] for n in joint_table.JOINT_NAMES]
        self._index_order = np.argsort(self.joint_ids)  # JOINT_NAMES order -> the multibody's degree-of-freedom order
        self._mass_matrix_column = np.argsort(self._index_order)
        self.lower = np.array([by_name[n][1] for n in joint_table.JOINT_NAMES])
        self.upper = np.array([by_name[n][2] for n in joint_table.JOINT_NAMES])
        self.link_ids = [link_names[n] for n in BODY_NAMES[1:]]
        self.body_of_link = np.zeros(p.getNumJoints(self.robot, physicsClientId=c) + 1, dtype=int)
        self.body_of_link[np.array(self.link_ids) + 1] = np.arange(1, len(BODY_NAMES))  # link -1 is the root
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            p.changeDynamics(self.robot, i, lateralFriction=config.lateral_friction, physicsClientId=c)
        # The default velocity motors stay on as dry joint friction (an implicit, stable constraint); the motor
        # torque is added on top in TORQUE_CONTROL.
        for joint, friction in zip(self.joint_ids, joint_table.FRICTION_TORQUE, strict=True):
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
        if config.self_collision:
            self._filter_resting_contacts()
        self._joint_state: tuple[np.ndarray, np.ndarray] | None = None  # (q, qd) as last read, None once stale
        with _quiet_stdout():  # Bullet warns about float-rounded joint axes when it builds its dynamics tree
            self.mass_matrix()
        self._fresh = p.saveState(physicsClientId=c)  # restored at every reset: no solver warm-start carries over
        self.time = 0.0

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

    def reset_supine(self, rng: np.random.Generator, strength: float = 1.0) -> None:
        """Lie the robot on its back with random joint angles inside limits, then let it settle.

        It settles with zero torque under the actuator `strength` of the episode's first step (the clamp
        coefficient), so that the episode starts at rest.
        """
        p.restoreState(self._fresh, physicsClientId=self.client)
        self._joint_state = None
        middle = (self.lower + self.upper) / 2
        half = (self.upper - self.lower) / 2 * self.config.start_pose_fraction
        orientation = SUPINE_ORIENTATION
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

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (rad) and speeds (rad/s) in JOINT_NAMES order; read once per physics step at most."""
        if self._joint_state is None:
            states = p.getJointStates(self.robot, self.joint_ids, physicsClientId=self.client)
            self._joint_state = (np.array([s[0] for s in states]), np.array([s[1] for s in states]))
        return self._joint_state

    def mass_matrix(self) -> np.ndarray:
        """The free-floating robot's mass matrix (6 + J, 6 + J): base coordinates first, joints in JOINT_NAMES order."""
        q = self.joint_state()[0][self._index_order]
        matrix = np.array(p.calculateMassMatrix(self.robot, q.tolist(), physicsClientId=self.client))
        order = np.concatenate([np.arange(6), 6 + self._mass_matrix_column])
        return matrix[np.ix_(order, order)]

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
        c = self.client
        base_pos, base_orn = p.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        base_lin, base_ang = p.getBaseVelocity(self.robot, physicsClientId=c)
        joint_position, joint_velocity = self.joint_state()
        links = p.getLinkStates(self.robot, self.link_ids, computeLinkVelocity=1, physicsClientId=c)
        position = np.array([base_pos] + [s[4] for s in links])
        orientation = np.array([base_orn] + [s[5] for s in links])
        linear = np.array([base_lin] + [s[6] for s in links])
        angular = np.array([base_ang] + [s[7] for s in links])
        contact = np.zeros(len(BODY_NAMES), dtype=bool)
        for cp in p.getContactPoints(self.robot, self.plane, physicsClientId=c):
            contact[self.body_of_link[cp[3] + 1]] = True
        return RobotState(
            base_position=np.array([base_pos]),
            base_orientation=np.array([base_orn]),
            base_linear_velocity=np.array([base_lin]),
            base_angular_velocity=np.array([base_ang]),
            joint_position=joint_position[None],
            joint_velocity=joint_velocity[None],
            body_position=position[None],
            body_orientation=orientation[None],
            body_linear_velocity=linear[None],
            body_angular_velocity=angular[None],
            body_contact=contact[None],
            time=np.array([self.time]),
        )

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


def _untimed(part: str):
    return contextlib.nullcontext()


def step_robots(sims: list[Simulation], torque_command: np.ndarray, strength: np.ndarray, timer=_untimed) -> np.ndarray:
    """Advance every simulation one control step under `torque_command` (k, J) N m through the motor model.

    `strength` (k,) in [0, 1] scales the whole actuator (the clamp coefficient): its torque and its back-EMF damping,
    so a weak robot still reaches the no-load speeds. The mass matrices are read once per control step, the joint
    states once per physics step (the first from the last state read). Returns the mean applied torque (k, J).
    """
    config = sims[0].config
    with timer("motor_model"):
        inverse_inertia = np.linalg.inv(np.stack([sim.mass_matrix() for sim in sims]))[:, 6:, 6:]  # joint block
        solve = joint_table.motor_solve(inverse_inertia, strength, config.physics_dt)
        lower, upper = np.stack([sim.lower for sim in sims]), np.stack([sim.upper for sim in sims])
    applied = np.zeros_like(torque_command)
    for _ in range(config.substeps):
        with timer("motor_model"):
            position, velocity = (np.stack(a) for a in zip(*(sim.joint_state() for sim in sims), strict=True))
            torque = joint_table.motor_torque(torque_command, velocity, solve, strength)
            torque = joint_table.limit_guard(torque, position, velocity, inverse_inertia, lower, upper,
                                             config.physics_dt, strength)  # fmt: skip
        with timer("physics"):
            for sim, tau in zip(sims, torque, strict=True):
                sim.apply_and_step(tau)
        applied += torque
    for sim in sims:
        sim.time += config.control_dt
    return applied / config.substeps
