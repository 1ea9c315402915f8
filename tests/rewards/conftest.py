"""Canonical poses of each real model in PyBullet, built by setting the base and joint angles.

Poses are written in the state's root frame (+x to the robot's left, +y up the spine, +z out of the front; the
same for every model) and converted to PyBullet's base frame with the simulation's `body_frames[0]`. Joint angles
differ where the models' limits differ (`POSE_ANGLES`). Lying poses are settled for 1 s with zero torque, so they
rest as the robot really lies; the others are placed kinematically with their supports touching the ground.

The package keeps what the rewards see of these poses (`repro.rewards.canonical`: their names, what each is for,
their measured postures, which `repro ladder` reads); test_pose_semantics.py checks that table against the poses
built here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from repro.envs.simulation import Simulation, SimulationConfig
from repro.rewards.canonical import LOOK_ALIKES, MOVING_SPEED_FACTOR, STAGES
from repro.rewards.skills import CRAWL_SPEED, FOOT_BODIES, REWARD_VERSIONS, SEAT_BODIES, WALK_SPEED
from repro.robot.joints import JOINT_NAMES
from repro.robot.state import BODY_NAMES, RobotState, conjugate, multiply

PENETRATION = 0.001  # m; a placed pose sinks this far into the ground so its supports register contact
SETTLE_STEPS = 60  # control steps (1 s) a lying pose rests with zero torque
SIT_KNEES_UP_HIP_PITCH = 1.9  # rad; thighs forward and up (within both models' limits)

# Joint angles (rad) of the poses whose knees or ankles differ between the models. V2_7's knee bends to 2.16 rad;
# V3's to 1.22 (URDF limits), so V3 cannot squat deep or put its shins flat under vertical thighs: its crouch is a
# parallel squat (thighs level, knees at the limit, feet flat, so the shins lean back), and kneeling its thighs lean
# back until the shins are flat.
POSE_ANGLES = {
    "icub-v2_7": {
        "crouch": {"hip_pitch": 1.8, "knee": -2.1, "ankle_pitch": -0.3},  # feet flat: ankle = hip + knee
        "hands_and_knees": {"knee": -2.0, "ankle_pitch": 0.6, "thigh_back": 0.0},
        "kneeling_upright": {"knee": -np.pi / 2, "ankle_pitch": 0.6},
    },
    "icub-v3": {
        "crouch": {"hip_pitch": np.pi / 2, "knee": -1.22, "ankle_pitch": np.pi / 2 - 1.22},  # thighs level
        "hands_and_knees": {"knee": -1.22, "ankle_pitch": 0.78, "thigh_back": 0.45},  # shins flat, toes up
        "kneeling_upright": {"hip_pitch": -0.6, "knee": -1.22, "ankle_pitch": 0.78},  # thighs back: knees down
    },
}


def _quat(euler) -> tuple:
    return p.getQuaternionFromEuler(euler)


def _compose(a, b) -> tuple:
    """Rotation a after b."""
    return p.multiplyTransforms([0, 0, 0], a, [0, 0, 0], b)[1]


def _frame(left, up, front) -> tuple:
    """The root frame whose left, up (spine) and front axes point along the given world directions."""
    return tuple(Rotation.from_matrix(np.column_stack([left, up, front])).as_quat())


def _crossing(f, low: float, high: float, iterations: int = 25) -> float:
    """Where `f` goes from negative (at `low`) to positive (at `high`), by bisection."""
    for _ in range(iterations):
        middle = (low + high) / 2
        low, high = (middle, high) if f(middle) < 0 else (low, middle)
    return (low + high) / 2


X, Y, Z = np.eye(3)
FACING_X = _frame(Y, Z, X)  # standing, facing world +x, the robot's left on world +y
SUPINE_FRAME = _frame(Y, -X, Z)  # on the back, head toward -x
PRONE_FRAME = _frame(Y, X, -Z)  # face down, head toward +x
SIDE_FRAME = _frame(Z, -Y, X)  # facing +x, lying on its right side


@dataclass
class Pose:
    """A placed pose and the state read from it."""

    name: str
    position: np.ndarray
    orientation: np.ndarray
    joint_position: np.ndarray
    base_velocity: np.ndarray
    state: RobotState


class Poser:
    """Builds canonical poses on one simulation."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self.angles_of = POSE_ANGLES[sim.model.name]
        self.joint = {name: i for i, name in enumerate(JOINT_NAMES)}

    def base_orientation(self, root_frame) -> tuple:
        """PyBullet base orientation that puts the state's root frame at `root_frame`."""
        return tuple(multiply(np.array(root_frame), conjugate(self.sim.body_frames[0])))

    def angles(self, **both_sides) -> np.ndarray:
        """Joint angles: zero (clipped into limits) except `name=value` for l_/r_ name (or torso_/neck_ name)."""
        q = np.clip(np.zeros(len(JOINT_NAMES)), self.sim.lower, self.sim.upper)
        for name, value in both_sides.items():
            names = [name] if name.startswith(("torso", "neck")) else [f"l_{name}", f"r_{name}"]
            for joint in names:
                q[self.joint[joint]] = value
        outside = [JOINT_NAMES[i] for i in np.flatnonzero((q < self.sim.lower - 1e-9) | (q > self.sim.upper + 1e-9))]
        if outside:
            raise ValueError(f"pose outside joint limits at {outside}")
        return q

    def clearance(self, bodies=BODY_NAMES) -> dict[str, float]:
        """True distance (m) from each body's collision shape to the ground plane (negative: penetrating)."""
        ids = {name: i for name, i in zip(BODY_NAMES, [-1, *self.sim.link_ids], strict=True)}
        out = {}
        for body in bodies:
            points = p.getClosestPoints(
                self.sim.robot, self.sim.plane, 2.0, linkIndexA=ids[body], physicsClientId=self.sim.client
            )
            out[body] = min((pt[8] for pt in points), default=np.inf)
        return out

    def place(self, name, urdf_frame, q, base_velocity=(0.0, 0.0, 0.0)) -> Pose:
        """Put the pose on the ground (lowest point `PENETRATION` deep) with the given root velocity."""
        orientation = self.base_orientation(urdf_frame)
        self.sim.set_pose([0, 0, 1.0], orientation, q)
        height = 1.0 - min(self.clearance().values()) - PENETRATION
        position = np.array([0.0, 0.0, height])
        return self._read(name, position, orientation, q, base_velocity)

    def settle(self, name, urdf_frame, q) -> Pose:
        """Drop the pose from just above the ground and let it rest with zero torque."""
        orientation = self.base_orientation(urdf_frame)
        self.sim.set_pose([0, 0, 1.0], orientation, q)
        self.sim.set_pose([0, 0, 1.0 - min(self.clearance().values()) + 0.005], orientation, q)
        for _ in range(SETTLE_STEPS):
            self.sim.step(np.zeros(len(JOINT_NAMES)))
        s = self.sim.state()
        return Pose(name, s.base_position[0], s.base_orientation[0], s.joint_position[0], np.zeros(3), s)

    def _read(self, name, position, orientation, q, base_velocity) -> Pose:
        self.sim.set_pose(position, orientation, q, base_velocity=base_velocity)
        p.performCollisionDetection(physicsClientId=self.sim.client)  # contacts of the pose just set, not stale
        return Pose(name, position, np.array(orientation), q, np.asarray(base_velocity, float), self.sim.state())

    def hands_and_knees(self, base_velocity=(0.0, 0.0, 0.0)) -> Pose:
        """Thighs vertical (V3: leaning back), shins back, straight arms down; the back tilted until hands and
        knees both touch."""

        legs = self.angles_of["hands_and_knees"]

        def frame_and_angles(tilt):
            frame = _compose(_quat((0, -tilt, 0)), PRONE_FRAME)  # raise the head end by `tilt`
            hip = np.pi / 2 - tilt - legs["thigh_back"]
            q = self.angles(
                hip_pitch=hip, knee=legs["knee"], ankle_pitch=legs["ankle_pitch"], shoulder_pitch=-np.pi / 2 + tilt
            )
            return frame, q

        def gap(tilt):
            frame, q = frame_and_angles(tilt)
            self.sim.set_pose([0, 0, 1.0], self.base_orientation(frame), q)
            c = self.clearance(("l_hand", "r_hand", "l_lower_leg", "r_lower_leg"))
            return min(c["l_hand"], c["r_hand"]) - min(c["l_lower_leg"], c["r_lower_leg"])

        frame, q = frame_and_angles(_crossing(gap, 0.0, 1.0))  # rad; the hands are lower at 0 and higher at 1
        return self.place("crawling" if np.any(base_velocity) else "hands_and_knees", frame, q, base_velocity)

    def standing(self, base_velocity=(0.0, 0.0, 0.0)) -> Pose:
        return self.place("walking" if np.any(base_velocity) else "standing", FACING_X, self.angles(), base_velocity)

    def crouch(self) -> Pose:
        return self.place("crouch", FACING_X, self.angles(**self.angles_of["crouch"]))

    def sitting(self) -> Pose:
        """On the thighs with straight legs stretched forward, torso upright, arms forward."""
        return self.place("sitting", FACING_X, self.angles(hip_pitch=np.pi / 2, shoulder_pitch=-1.5))

    def sitting_knees_up(self) -> Pose:
        """On the seat with the knees up and the feet down: thighs forward and up, knees bent 2.0 rad (V3: its 1.22 rad
        limit), the torso reclined until the seat and the feet touch the ground together. Only the seat contact tells it
        from a squat."""
        knee = max(self.sim.lower[self.joint["l_knee"]], -2.0)
        ankle = self.joint["l_ankle_pitch"]
        feet_flat = np.clip(SIT_KNEES_UP_HIP_PITCH + knee, self.sim.lower[ankle], self.sim.upper[ankle])
        q = self.angles(hip_pitch=SIT_KNEES_UP_HIP_PITCH, knee=knee, ankle_pitch=feet_flat, shoulder_pitch=-1.0)

        def frame(recline):
            return _compose(_quat((0, -recline, 0)), FACING_X)

        def gap(recline):
            self.sim.set_pose([0, 0, 1.0], self.base_orientation(frame(recline)), q)
            c = self.clearance()
            return min(c[b] for b in SEAT_BODIES) - min(c[b] for b in FOOT_BODIES)

        # rad; upright the feet are lowest, reclined 1.4 rad the seat is
        return self.place("sitting_knees_up", frame(_crossing(lambda r: -gap(r), 0.0, 1.4)), q)

    def kneeling_upright(self) -> Pose:
        """On the knees, thighs and torso vertical, shins behind (flat on V2_7)."""
        return self.place("kneeling_upright", FACING_X, self.angles(**self.angles_of["kneeling_upright"]))

    def on_the_side(self) -> Pose:
        """Lying on its right side, placed (it would roll onto its back if let go)."""
        return self.place("on_the_side", SIDE_FRAME, self.angles())

    def supine(self) -> Pose:
        return self.settle("supine", SUPINE_FRAME, self.angles(shoulder_roll=0.3))

    def prone(self) -> Pose:
        return self.settle("prone", PRONE_FRAME, self.angles(shoulder_roll=0.3))


def canonical_poses(poser: Poser) -> dict[str, Pose]:
    """Every stage of the developmental path by name (`canonical.STAGES`); the moving ones go forward (+x world) at
    `MOVING_SPEED_FACTOR` times the skill's target speed."""
    forward = np.array([1.0, 0.0, 0.0])
    poses = [
        poser.supine(),
        poser.prone(),
        poser.hands_and_knees(),
        poser.hands_and_knees(MOVING_SPEED_FACTOR * CRAWL_SPEED * forward),
        poser.crouch(),
        poser.standing(),
        poser.standing(MOVING_SPEED_FACTOR * WALK_SPEED * forward),
    ]
    built = {pose.name: pose for pose in poses}
    assert tuple(built) == STAGES, tuple(built)
    return built


def make_random_state(n: int, seed: int = 0) -> RobotState:
    """A random (not physical) state: arbitrary positions, unit quaternions, velocities and contacts."""
    rng = np.random.default_rng(seed)
    b, j = len(BODY_NAMES), len(JOINT_NAMES)

    def quaternions(*shape):
        q = rng.normal(size=(*shape, 4))
        return q / np.linalg.norm(q, axis=-1, keepdims=True)

    body_position = rng.uniform(-0.5, 0.5, (n, b, 3)) + [0, 0, 0.5]
    return RobotState(
        base_position=body_position[:, 0].copy(),
        base_orientation=quaternions(n),
        base_linear_velocity=rng.normal(size=(n, 3)),
        base_angular_velocity=rng.normal(size=(n, 3)),
        joint_position=rng.normal(size=(n, j)),
        joint_velocity=rng.normal(size=(n, j)),
        body_position=body_position,
        body_orientation=quaternions(n, b),
        body_linear_velocity=rng.normal(size=(n, b, 3)),
        body_angular_velocity=rng.normal(size=(n, b, 3)),
        body_contact=rng.random((n, b)) < 0.3,
        time=rng.uniform(0, 50, n),
    )


@pytest.fixture
def random_state():
    """`random_state(n, seed=0)`: a random (not physical) state of n robots."""
    return make_random_state


@pytest.fixture(scope="module", params=list(POSE_ANGLES))
def sim(request):
    """A simulation of each robot model (the pose tests run once per model)."""
    simulation = Simulation(SimulationConfig(robot=request.param))
    yield simulation
    simulation.close()


@pytest.fixture(scope="module")
def poser(sim):
    return Poser(sim)


@pytest.fixture(scope="module")
def poses(poser):
    return canonical_poses(poser)


@pytest.fixture(scope="module")
def look_alike_poses(poser):
    """Every look-alike of `canonical.LOOK_ALIKES` by name."""
    return {name: getattr(poser, name)() for name in LOOK_ALIKES}


@pytest.fixture(scope="module", params=list(REWARD_VERSIONS))
def version(request):
    """Each version of the skill rewards (the pose tests hold under every one)."""
    return request.param
