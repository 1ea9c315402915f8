"""Observations built from the robot state: ego-centric (the paper's) or world-frame (the no-ego ablation), plus CPG."""

from __future__ import annotations

import numpy as np

from repro.envs.joints import JOINT_NAMES
from repro.envs.state import BODY_NAMES, RobotState, conjugate, multiply, rotate

CPG_FREQUENCIES = np.array([0.5, 0.75, 1.25, 1.75, 2.75, 3.25, 4.25, 4.75])  # Hz: the first 8 primes / 4 (paper)
GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])

_LINKS = len(BODY_NAMES) - 1  # every body but the root
_JOINTS = len(JOINT_NAMES)
OBSERVATION_FIELDS: tuple[tuple[str, int], ...] = (
    ("link_position", _LINKS * 3),  # ego: relative to the root, in the root frame; world: world coordinates
    ("link_orientation", _LINKS * 4),  # quaternion (x, y, z, w), w >= 0; ego: relative to the root
    ("link_linear_velocity", _LINKS * 3),  # ego: minus the root's, in the root frame
    ("link_angular_velocity", _LINKS * 3),
    ("root_linear_velocity", 3),  # ego: in the root frame (what an on-board sensor measures)
    ("root_angular_velocity", 3),
    ("gravity", 3),  # unit gravity direction in the root frame (the IMU), in both variants
    ("joint_position", _JOINTS),
    ("joint_velocity", _JOINTS),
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


def cpg_signals(time: np.ndarray | float) -> np.ndarray:
    """The 16 coprime-sine CPG signals at `time` seconds: shape (..., 16)."""
    phase = 2.0 * np.pi * np.asarray(time, dtype=np.float64)[..., None] * CPG_FREQUENCIES
    return np.concatenate([np.sin(phase), np.sin(phase - np.pi)], axis=-1)


def _canonical(quaternion: np.ndarray) -> np.ndarray:
    return np.where(quaternion[..., 3:4] < 0, -quaternion, quaternion)


def build_observation(state: RobotState, ego_centric: bool, cpg: bool) -> np.ndarray:
    """Observation (N, OBSERVATION_SIZE) float32 for every robot in `state`."""
    root_inverse = conjugate(state.base_orientation)[:, None]  # (N, 1, 4)
    position = state.body_position[:, 1:]
    orientation = state.body_orientation[:, 1:]
    linear = state.body_linear_velocity[:, 1:]
    angular = state.body_angular_velocity[:, 1:]
    root_linear = state.base_linear_velocity
    root_angular = state.base_angular_velocity
    if ego_centric:
        position = rotate(root_inverse, position - state.base_position[:, None])
        orientation = multiply(np.broadcast_to(root_inverse, orientation.shape), orientation)
        linear = rotate(root_inverse, linear - root_linear[:, None])
        angular = rotate(root_inverse, angular - root_angular[:, None])
        root_linear = rotate(root_inverse[:, 0], root_linear)
        root_angular = rotate(root_inverse[:, 0], root_angular)
    gravity = rotate(root_inverse[:, 0], np.broadcast_to(GRAVITY_DIRECTION, root_linear.shape))
    signals = cpg_signals(state.time)
    if not cpg:
        signals = np.zeros_like(signals)
    n = state.num_robots
    parts = [
        position.reshape(n, -1),
        _canonical(orientation).reshape(n, -1),
        linear.reshape(n, -1),
        angular.reshape(n, -1),
        root_linear,
        root_angular,
        gravity,
        state.joint_position,
        state.joint_velocity,
        signals,
    ]
    return np.concatenate(parts, axis=1).astype(np.float32)
