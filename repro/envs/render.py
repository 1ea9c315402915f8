"""Headless rendering with PyBullet's CPU renderer (TinyRenderer): works with no display.

The scene is styled for reading a filmstrip: a plain light floor instead of the checkerboard, the robot in one
saturated colour, a light from above and in front with shadows; the camera follows the robot's root.
"""

from __future__ import annotations

import weakref

import numpy as np
import pybullet as p

from repro.envs.simulation import Simulation

CAMERA_DISTANCE = 1.6  # m
CAMERA_YAW = 50.0  # deg
CAMERA_PITCH = -20.0  # deg
FRAME_SIZE = (480, 360)  # px, width x height: limbs stay visible in a filmstrip frame
FLOOR_RGBA = (0.86, 0.86, 0.84, 1.0)
ROBOT_RGBA = (0.93, 0.45, 0.08, 1.0)  # orange: far from the floor's grey in hue and brightness
LIGHT_DIRECTION = (1.0, 0.5, 2.0)  # toward the light, world frame
_styled: weakref.WeakSet[Simulation] = weakref.WeakSet()  # simulations whose scene is already styled


def style_scene(sim: Simulation) -> None:
    """Colour the floor and the robot (once per simulation; visual only, the physics is untouched)."""
    if sim in _styled:
        return
    c = sim.client
    p.changeVisualShape(sim.plane, -1, rgbaColor=FLOOR_RGBA, textureUniqueId=-1, physicsClientId=c)
    for link in (-1, *sim.link_ids):
        p.changeVisualShape(sim.robot, link, rgbaColor=ROBOT_RGBA, physicsClientId=c)
    _styled.add(sim)


def render_frame(sim: Simulation, width: int = FRAME_SIZE[0], height: int = FRAME_SIZE[1]) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 of the robot, the camera following its root."""
    style_scene(sim)
    c = sim.client
    target, _ = p.getBasePositionAndOrientation(sim.robot, physicsClientId=c)
    view = p.computeViewMatrixFromYawPitchRoll(target, CAMERA_DISTANCE, CAMERA_YAW, CAMERA_PITCH, 0, 2)
    projection = p.computeProjectionMatrixFOV(60, width / height, 0.05, 20.0)
    image = p.getCameraImage(width, height, view, projection, renderer=p.ER_TINY_RENDERER, shadow=1,
                             lightDirection=LIGHT_DIRECTION, physicsClientId=c)[2]  # fmt: skip
    return np.asarray(image, dtype=np.uint8).reshape(height, width, 4)[..., :3]
