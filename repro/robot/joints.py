"""The iCub joint table: limits from the URDF, stall torques and no-load speeds from iCub hardware documentation.

Leg values are the URDF's own `effort` and `velocity` (they are real). The URDF gives every torso, neck and arm joint
a placeholder effort and velocity of 50000, so those come from the table below, with a source per row.

ESTIMATES: the upper-body stall torques and all upper-body no-load speeds are estimates (marked `estimate=True`).
iCub documentation gives the drive train of each joint (motor type, harmonic-drive ratio), not a joint stall torque;
the values are the repeated-peak torque of the harmonic drive the documentation names (the element that limits the
joint), rounded down, and the no-load speed is the motor's no-load speed divided by the reduction. A user with
measured values for their robot should change this table and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Joint:
    """One actuated joint. Limits are filled from the URDF when the robot is loaded."""

    name: str
    stall_torque: float  # N m, torque at zero speed and full command
    no_load_speed: float  # rad/s, speed at which the available torque falls to zero
    source: str
    estimate: bool


_LEG = "URDF iCubGazeboV2_7 <limit effort velocity> (legs carry real values)"
_ARM = (
    "icub-tech-iit documentation 'iCub 3 joints': brushless motor + harmonic drive 1/100 (CSD-17 class, repeated "
    "peak ~40 N m at the shoulder; CSD-14 class ~18 N m at the elbow); speed = motor ~8000 rpm / 100"
)
_WRIST = "icub-tech-iit documentation: wrist DC motors with 1/100 drive and cable stage; iCub wrist payload class"
_TORSO = "Hinojosa, Tsagarakis, Caldwell, 'Performance assessment of a 3 DOF differential based waist joint for iCub'"
_NECK = "icub-tech-iit documentation 'iCub 3 joints', head: DC motor, harmonic drive 1/100, cable stage ~1"


def _leg(name: str, torque: float, speed: float) -> Joint:
    return Joint(name, torque, speed, _LEG, estimate=False)


def _est(name: str, torque: float, speed: float, source: str) -> Joint:
    return Joint(name, torque, speed, source, estimate=True)


def _arm(side: str) -> list[Joint]:
    return [
        _est(f"{side}_shoulder_pitch", 40.0, 8.0, _ARM),
        _est(f"{side}_shoulder_roll", 40.0, 8.0, _ARM),
        _est(f"{side}_shoulder_yaw", 20.0, 8.0, _ARM),
        _est(f"{side}_elbow", 18.0, 8.0, _ARM),
        _est(f"{side}_wrist_prosup", 4.0, 8.0, _WRIST),
        _est(f"{side}_wrist_pitch", 3.0, 8.0, _WRIST),
        _est(f"{side}_wrist_yaw", 3.0, 8.0, _WRIST),
    ]


def _leg_chain(side: str) -> list[Joint]:
    return [
        _leg(f"{side}_hip_pitch", 55.5, 5.1),
        _leg(f"{side}_hip_roll", 37.0, 7.64),
        _leg(f"{side}_hip_yaw", 37.0, 7.64),
        _leg(f"{side}_knee", 37.0, 7.64),
        _leg(f"{side}_ankle_pitch", 37.0, 7.64),
        _leg(f"{side}_ankle_roll", 37.0, 7.64),
    ]


JOINTS: tuple[Joint, ...] = tuple(
    _leg_chain("l")
    + _leg_chain("r")
    + [
        _est("torso_pitch", 40.0, 6.0, _TORSO),
        _est("torso_roll", 40.0, 6.0, _TORSO),
        _est("torso_yaw", 20.0, 6.0, _TORSO),
        _est("neck_pitch", 10.0, 8.0, _NECK),
        _est("neck_roll", 10.0, 8.0, _NECK),
        _est("neck_yaw", 6.0, 8.0, _NECK),
    ]
    + _arm("l")
    + _arm("r")
)
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
STALL_TORQUE = np.array([j.stall_torque for j in JOINTS])  # N m, in JOINT_NAMES order
# Estimate: dry friction of the harmonic drives as a fraction of stall torque. It holds a relaxed limb under its own
# weight, as the real (barely backdrivable) drives do; without it a zero-torque robot creeps over the ground.
FRICTION_FRACTION = 0.05
FRICTION_TORQUE = FRICTION_FRACTION * STALL_TORQUE  # N m
NO_LOAD_SPEED = np.array([j.no_load_speed for j in JOINTS])  # rad/s


BACK_EMF_DAMPING = STALL_TORQUE / NO_LOAD_SPEED  # N m s/rad: a DC motor's torque falls to zero at no-load speed


# The motor functions take each robot's table as (J,) or (k, J) arrays (`repro.envs.robots.Robot`); the defaults are
# V2_7's table above.


def motor_solve(
    inverse_inertia: np.ndarray, strength: np.ndarray, dt: float, back_emf_damping: np.ndarray = BACK_EMF_DAMPING
) -> np.ndarray:
    """The implicit motor solve (k, J, J) of `motor_torque`, from the joint blocks (k, J, J) of M^-1.

    The back-EMF damping is integrated implicitly over `dt` with the joint block of M^-1 (1/(kg m^2)): light distal
    links have B dt M^-1 > 2, where the explicit law diverges, and coupled joints (hips and torso on a light pelvis)
    chatter unless the coupling is in the solve. One inverse per control step serves all its physics steps.
    """
    damping = (dt * np.asarray(strength, float))[:, None] * back_emf_damping
    return np.linalg.inv(np.eye(inverse_inertia.shape[-1]) + damping[:, :, None] * inverse_inertia)


def motor_torque(
    command: np.ndarray,
    joint_velocity: np.ndarray,
    solve: np.ndarray,
    strength: np.ndarray,
    stall_torque: np.ndarray = STALL_TORQUE,
    back_emf_damping: np.ndarray = BACK_EMF_DAMPING,
) -> np.ndarray:
    """Torque (k, J) a DC motor delivers for a torque `command` (k, J) N m at `joint_velocity` (k, J) rad/s.

    The DC motor law tau = command - s B qd, with back-EMF damping B = stall / no_load_speed per joint scaled by
    the actuator's strength s (the clamp): full torque at rest, none in the direction of motion at the no-load
    speed, braking above it, never beyond +-s stall. `solve` is `motor_solve`'s implicit integration of s B.
    """
    strength = np.asarray(strength, float)[:, None]
    rhs = command - strength * back_emf_damping * joint_velocity
    torque = np.einsum("kij,kj->ki", solve, rhs)
    limit = strength * stall_torque
    return np.clip(torque, -limit, limit)


def limit_guard(
    torque, position, velocity, inverse_inertia, lower, upper, dt: float, strength, stall_torque=STALL_TORQUE,
    margin: float = 0.0, end_stop: bool = False,
) -> np.ndarray:
    """Motor torques (k, J) that brake joints about to cross a limit within the next physics step of `dt` s.

    Bullet's joint limits act only once a joint has crossed them, so a fast joint overshoots by about its speed x dt.
    This predicts each joint's next position from the torques alone (M^-1 tau, without gravity or contacts) and, where
    it lies beyond a limit, changes that joint's torque so that it would stop at the limit: a controller's joint-limit
    guard. Positions rad, speeds rad/s, limits (k, J).

    `margin` (rad) moves the stop inside the limit, so that what the prediction misses (an impact, gravity) has that
    much room before the hard limit; a joint already inside the margin may move away from its limit, not toward it.
    Without `end_stop` the braking stays within the motor's +-strength x stall; with it the braking is the joint's
    mechanical end-stop, unbounded and independent of the clamp (a limp infant's joints have end-stops too).
    """
    next_velocity = velocity + dt * np.einsum("kij,kj->ki", inverse_inertia, torque)
    slowest = np.minimum((lower + margin - position) / dt, 0.0) if margin else (lower - position) / dt
    fastest = np.maximum((upper - margin - position) / dt, 0.0) if margin else (upper - position) / dt
    if not end_stop:
        allowed = np.clip(next_velocity, slowest, fastest)
        correction = (allowed - next_velocity) / (dt * np.einsum("kii->ki", inverse_inertia))
        limit = np.asarray(strength, float)[:, None] * stall_torque
        return np.clip(torque + correction, -limit, limit)
    # An end-stop's torque on one joint moves its neighbours through M^-1 (hip and torso on a light pelvis): solve
    # for the stops together, adding a joint that the others' stops push past its own (at most a few rounds).
    active = np.zeros(torque.shape, dtype=bool)
    for _ in range(4):
        active |= (next_velocity < slowest - 1e-9) | (next_velocity > fastest + 1e-9)
        if not active.any():
            return torque
        target = np.where(active, np.clip(next_velocity, slowest, fastest), next_velocity)
        # M^-1 restricted to the active joints (identity elsewhere): dt M^-1_AA x_A = target_A - next_A
        system = np.where(active[:, :, None] & active[:, None, :], dt * inverse_inertia, 0.0)
        system[:, np.arange(torque.shape[1]), np.arange(torque.shape[1])] += ~active
        correction = np.linalg.solve(system, (target - next_velocity)[..., None])[..., 0] * active
        torque = torque + correction
        next_velocity = velocity + dt * np.einsum("kij,kj->ki", inverse_inertia, torque)
    return torque
