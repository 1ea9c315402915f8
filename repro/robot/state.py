"""The robot state that rewards read: named arrays with a leading robot axis, in the world frame."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from repro.robot.joints import JOINT_NAMES

# The state's body slots, fixed and named as V2_7's bodies after PyBullet merges fixed links: the root, then the
# child link of each revolute joint in `JOINT_NAMES` order. Each robot model says which of its own bodies fills each
# slot (`repro.envs.robots.Robot.body_names`); rewards look bodies up by name through `RobotState.body`.
BODY_NAMES: tuple[str, ...] = (
    "root_link",
    "l_hip_1", "l_hip_2", "l_upper_leg", "l_lower_leg", "l_ankle_1", "l_ankle_2",
    "r_hip_1", "r_hip_2", "r_upper_leg", "r_lower_leg", "r_ankle_1", "r_ankle_2",
    "torso_1", "torso_2", "chest", "neck_1", "neck_2", "head",
    "l_shoulder_1", "l_shoulder_2", "l_shoulder_3", "l_elbow_1", "l_forearm", "l_wrist_1", "l_hand",
    "r_shoulder_1", "r_shoulder_2", "r_shoulder_3", "r_elbow_1", "r_forearm", "r_wrist_1", "r_hand",
)  # fmt: skip
# Axes of the state's root frame (`base_orientation`, body slot 0): +x left, +y up the spine, +z front, exactly (the
# URDF root_link frame with its axes renamed, `Robot.urdf_axes`), for every robot model. Its identity orientation
# lies the robot on its back. (PyBullet's base frame, the root inertial frame, is ~13 deg off it in V2_7.)
ROOT_LEFT_AXIS, ROOT_UP_AXIS, ROOT_FRONT_AXIS = 0, 1, 2
# The six-axis force/torque sensors, where the iCub has them (`repro.envs.simulation` says how they are read).
FORCE_TORQUE_SENSORS: tuple[str, ...] = ("l_leg", "r_leg", "l_foot", "r_foot", "l_arm", "r_arm")
BODY_INDEX = {name: i for i, name in enumerate(BODY_NAMES)}
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}


@dataclass(frozen=True)
class RobotState:
    """State of N robots. Positions in m, velocities in m/s and rad/s, quaternions (x, y, z, w); world frame.

    `body_*` arrays are (N, B, ...) over `BODY_NAMES` (index 0 is the root); `joint_*` arrays are (N, J) over
    `JOINT_NAMES`. `body_contact` is True where the body touches the ground. `time` is seconds into the episode.
    Body positions and orientations are the link frames (on the joints), expressed in V2_7's link-frame convention
    whatever the model (`repro.envs.robots.Robot.body_frames`); body velocities are those of the frame origins.
    `base_*` is the root: its centre of mass, and the root frame of `ROOT_LEFT_AXIS`... (body slot 0 is the same).
    `force_torque` (N, S, 6) over `FORCE_TORQUE_SENSORS`: force (N) then torque (N m) that the distal side (child
    link) exerts on the sensor's parent link, each in its sensor frame, whose world orientation is
    `sensor_orientation` (N, S, 4). Both default to zero wrenches and identity frames (states built by hand).
    Positions are in the robot's own cell of the world grid; `world_offset` (N, 3) is the cell's place in the world
    (world coordinates = position + offset; zero by default). Kept apart so that everything relative (rewards, the
    ego-centric observation) is bit for bit the same wherever the cell is. `robot` names the model all N robots are.
    """

    base_position: np.ndarray  # (N, 3)
    base_orientation: np.ndarray  # (N, 4)
    base_linear_velocity: np.ndarray  # (N, 3)
    base_angular_velocity: np.ndarray  # (N, 3)
    joint_position: np.ndarray  # (N, J) rad
    joint_velocity: np.ndarray  # (N, J) rad/s
    body_position: np.ndarray  # (N, B, 3)
    body_orientation: np.ndarray  # (N, B, 4)
    body_linear_velocity: np.ndarray  # (N, B, 3)
    body_angular_velocity: np.ndarray  # (N, B, 3)
    body_contact: np.ndarray  # (N, B) bool
    time: np.ndarray  # (N,) s
    force_torque: np.ndarray = field(default=None)  # (N, S, 6) N and N m, sensor frames
    sensor_orientation: np.ndarray = field(default=None)  # (N, S, 4) world orientation of each sensor frame
    world_offset: np.ndarray = field(default=None)  # (N, 3) m, the robot's grid cell: world = position + offset
    robot: str = "icub-v2_7"  # the robot model's name (`repro.envs.robots`): rewards read its body geometry

    def __post_init__(self) -> None:
        n, s = self.base_position.shape[0], len(FORCE_TORQUE_SENSORS)
        if self.force_torque is None:
            object.__setattr__(self, "force_torque", np.zeros((n, s, 6)))
        if self.sensor_orientation is None:
            object.__setattr__(self, "sensor_orientation", np.tile([0.0, 0.0, 0.0, 1.0], (n, s, 1)))
        if self.world_offset is None:
            object.__setattr__(self, "world_offset", np.zeros((n, 3)))

    @property
    def num_robots(self) -> int:
        return self.base_position.shape[0]

    def body(self, name: str) -> int:
        """Index of a body by name; unknown names raise with the valid ones."""
        try:
            return BODY_INDEX[name]
        except KeyError:
            raise KeyError(f"unknown body {name!r}; valid: {', '.join(BODY_NAMES)}") from None

    def joint(self, name: str) -> int:
        try:
            return JOINT_INDEX[name]
        except KeyError:
            raise KeyError(f"unknown joint {name!r}; valid: {', '.join(JOINT_NAMES)}") from None


# The per-robot array fields (all but the model's name).
ARRAY_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(RobotState) if f.name != "robot")


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross costs ~60 us a call on these small arrays; this ~10 us)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def rotate(quaternion: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Rotate `vector` (..., 3) by unit `quaternion` (..., 4), (x, y, z, w)."""
    q = quaternion[..., :3]
    w = quaternion[..., 3:4]
    t = 2.0 * cross(q, vector)
    return vector + w * t + cross(q, t)


def conjugate(quaternion: np.ndarray) -> np.ndarray:
    return quaternion * np.array([-1.0, -1.0, -1.0, 1.0])


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions (x, y, z, w)."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def body_axis(state: RobotState, body: str, axis: int) -> np.ndarray:
    """World direction (N, 3) of a body's local axis (0 = x, 1 = y, 2 = z)."""
    unit = np.zeros(3)
    unit[axis] = 1.0
    return rotate(state.body_orientation[:, state.body(body)], unit)
