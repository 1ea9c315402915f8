"""Headless rendering with PyBullet's CPU renderer (TinyRenderer): works with no display."""

from __future__ import annotations

import numpy as np
import pybullet as p

from repro.envs.simulation import Simulation

CAMERA_DISTANCE = 1.6  # m
CAMERA_YAW = 50.0  # deg
CAMERA_PITCH = -20.0  # deg


def render_frame(sim: Simulation, width: int = 320, height: int = 240) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 of the robot, the camera following its root."""
    c = sim.client
    target, _ = p.getBasePositionAndOrientation(sim.robot, physicsClientId=c)
    view = p.computeViewMatrixFromYawPitchRoll(target, CAMERA_DISTANCE, CAMERA_YAW, CAMERA_PITCH, 0, 2)
    projection = p.computeProjectionMatrixFOV(60, width / height, 0.05, 20.0)
    image = p.getCameraImage(width, height, view, projection, renderer=p.ER_TINY_RENDERER, physicsClientId=c)[2]
    return np.asarray(image, dtype=np.uint8).reshape(height, width, 4)[..., :3]
