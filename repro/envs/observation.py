"""Observations built from the robot state: ego-centric (the paper's) or world-frame (the no-ego ablation), plus CPG.

Ego-centric (paper, "Ego-centric representation"): link poses relative to the root, in the root frame; link
velocities relative to the root's rigid motion, v_link - v_root - w_root x (p_link - p_root), in the root frame (a
robot spinning rigidly has zero relative velocities); root velocities and gravity in the root frame (an IMU); F/T
readings in their sensor frames. The root's own pose is its origin: zero position, identity orientation.

World frame (no-ego): every pose and velocity in world coordinates, the root's world position (its grid offset
included) and orientation too, F/T wrenches in world axes; gravity is then the constant world direction. The layout
is the same in both, and for every robot model.
"""

from __future__ import annotations

import numpy as np

from repro.envs.robots import DEFAULT_ROBOT, get_robot
from repro.robot.joints import JOINT_NAMES
from repro.robot.state import BODY_NAMES, FORCE_TORQUE_SENSORS, RobotState, conjugate, cross, multiply, rotate

CPG_FREQUENCIES = np.array([0.5, 0.75, 1.25, 1.75, 2.75, 3.25, 4.25, 4.75])  # Hz: the first 8 primes / 4 (paper)
GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])
# F/T scaling to order 1: forces over the robot's weight, torques over its weight times this lever arm. A standing
# robot's foot reads ~0.5 per foot; 0.1 m is about a foot's half-length, so its ankle torques are order 1 too.
TORQUE_ARM = 0.1  # m

_LINKS = len(BODY_NAMES) - 1  # every body but the root
_JOINTS = len(JOINT_NAMES)
OBSERVATION_FIELDS: tuple[tuple[str, int], ...] = (
    ("link_position", _LINKS * 3),  # ego: relative to the root, in the root frame; world: world coordinates
    ("link_orientation", _LINKS * 4),  # quaternion (x, y, z, w), w >= 0; ego: relative to the root
    ("link_linear_velocity", _LINKS * 3),  # ego: minus the root's rigid motion at the link, in the root frame
    ("link_angular_velocity", _LINKS * 3),  # ego: minus the root's, in the root frame
    ("root_position", 3),  # world: the root's world position; ego: zeros (the origin), z its height if root_height
    ("root_orientation", 4),  # world: the root frame's world orientation (w >= 0); ego: the identity
    ("root_linear_velocity", 3),  # ego: in the root frame (what an on-board sensor measures)
    ("root_angular_velocity", 3),
    ("gravity", 3),  # unit gravity direction: in the root frame (ego, the IMU); world: the constant (0, 0, -1)
    ("joint_position", _JOINTS),
    ("joint_velocity", _JOINTS),
    # per sensor of FORCE_TORQUE_SENSORS: force / weight (3), torque / (weight x TORQUE_ARM) (3); ego: sensor frame
    ("force_torque", len(FORCE_TORQUE_SENSORS) * 6),
    ("cpg", 2 * len(CPG_FREQUENCIES)),  # sin(2 pi f t) then sin(2 pi f t - pi); zeros when CPG is off
)


def _structure() -> dict[str, slice]:
    structure, start = {}, 0
    for name, size in OBSERVATION_FIELDS:
        structure[name] = slice(start, start + size)
        start += size
    return structure


OBSERVATION_STRUCTURE: dict[str, slice] = _structure()
OBSERVATION_SIZE = sum(size for _, size in OBSERVATION_FIELDS)
_DEFAULT_WEIGHT = get_robot(DEFAULT_ROBOT).weight


def cpg_signals(time: np.ndarray | float) -> np.ndarray:
    """The 16 coprime-sine CPG signals at `time` seconds: shape (..., 16)."""
    phase = 2.0 * np.pi * np.asarray(time, dtype=np.float64)[..., None] * CPG_FREQUENCIES
    return np.concatenate([np.sin(phase), np.sin(phase - np.pi)], axis=-1)


def _canonical(quaternion: np.ndarray) -> np.ndarray:
    return np.where(quaternion[..., 3:4] < 0, -quaternion, quaternion)


def build_observation(state: RobotState, ego_centric: bool, cpg: bool, weight=_DEFAULT_WEIGHT,
                      root_height: bool = False) -> np.ndarray:
    """Observation (N, OBSERVATION_SIZE) float32 for every robot in `state`; `weight` (N) scales the F/T readings.
    `root_height` keeps the root's height above the floor in the ego-centric root_position (the world frame has it).
    """
    n = state.num_robots
    root_inverse = conjugate(state.base_orientation)[:, None]  # (N, 1, 4)
    position = state.body_position[:, 1:]
    orientation = state.body_orientation[:, 1:]
    linear = state.body_linear_velocity[:, 1:]
    angular = state.body_angular_velocity[:, 1:]
    root_position = state.base_position
    root_orientation = state.base_orientation
    root_linear = state.base_linear_velocity
    root_angular = state.base_angular_velocity
    force = state.force_torque[..., :3]
    torque = state.force_torque[..., 3:]
    if ego_centric:
        offset = position - root_position[:, None]
        position = rotate(root_inverse, offset)
        orientation = multiply(np.broadcast_to(root_inverse, orientation.shape), orientation)
        linear = rotate(root_inverse, linear - root_linear[:, None] - cross(root_angular[:, None], offset))
        angular = rotate(root_inverse, angular - root_angular[:, None])
        root_linear = rotate(root_inverse[:, 0], root_linear)
        root_angular = rotate(root_inverse[:, 0], root_angular)
        gravity = rotate(root_inverse[:, 0], np.broadcast_to(GRAVITY_DIRECTION, root_linear.shape))
        root_position = np.zeros_like(root_position)
        if root_height:
            root_position[:, 2] = state.base_position[:, 2]
        root_orientation = np.broadcast_to([0.0, 0.0, 0.0, 1.0], root_orientation.shape)
    else:
        position = position + state.world_offset[:, None]
        root_position = root_position + state.world_offset
        gravity = np.broadcast_to(GRAVITY_DIRECTION, root_linear.shape)
        force = rotate(state.sensor_orientation, force)
        torque = rotate(state.sensor_orientation, torque)
    scale = np.broadcast_to(np.asarray(weight, dtype=np.float64), (n,))[:, None, None]
    wrench = np.concatenate([force / scale, torque / (scale * TORQUE_ARM)], axis=-1)
    signals = cpg_signals(state.time)
    if not cpg:
        signals = np.zeros_like(signals)
    parts = [
        position.reshape(n, -1),
        _canonical(orientation).reshape(n, -1),
        linear.reshape(n, -1),
        angular.reshape(n, -1),
        root_position,
        _canonical(root_orientation),
        root_linear,
        root_angular,
        gravity,
        state.joint_position,
        state.joint_velocity,
        wrench.reshape(n, -1),
        signals,
    ]
    return np.concatenate(parts, axis=1).astype(np.float32)
