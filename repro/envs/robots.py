"""The robot models a run can choose (`--robot icub-v2_7`, `--robot icub-v3`), each with its own joint table.

Both models have the same 32 joint names (`repro.robot.joints.JOINT_NAMES`); every table here is in that order.
Their trees differ, so their bodies after `URDF_MERGE_FIXED_LINKS` and their root frames differ too (measured in
PyBullet at q = 0 with the identity base orientation; tests/envs/test_robots.py checks both).

V3 JOINT TABLE: every row is an estimate. The V3 URDF's efforts and velocities are placeholders (50000 / 120), and
no iCub 3 document gives a joint stall torque or speed. The icub-tech-iit page 'iCub 3 joints' names each joint's
motor and harmonic drive; the stall torque is the smaller of the drive's repeated-peak torque and what the motor
can push through the reduction, and the no-load speed is the motor's no-load speed over the reduction:

* MOOG OD 49.2 frameless motors (C2900576, L 24.7; C2900575, L 17.7): taken equal to the OD 49 MOOG motor of the
  iCub 2.5 legs, which gives 37 N m and 7.64 rad/s through 1:100 (robotology/community#256, the V2_7 leg values);
  the shorter C2900575 is scaled by length (26.5 N m at 1:100).
* MOOG C2900580 (OD 72.4, L 27.5): torque scaled by the active volume D^2 L, x2.4 (89 N m at 1:100); no-load speed
  by 1/sqrt(2.4) (4.9 rad/s), as if the gain were split evenly between torque constant and current.
* Harmonic drive repeated-peak torques at 1:100 (Harmonic Drive CSD series catalogue, values recalled, not checked
  here): CSD-17 37 N m, CSD-20 57 N m, CSD-25 110 N m; CSD-17-160 also 37 N m.
* Wrists and neck have the same DC drive trains as V2_7's (the V2_7 table already cites the iCub 3 page): V2_7's
  values are reused.

V3's legs are not V2_7's: larger motors at hip pitch, knee and ankle pitch, CSD-25 drives at knee and ankle pitch,
1:160 at ankle roll, a narrower knee range (-1.22..0.09 rad against -2.16..0.07), ankle pitch +-0.79 (V2_7 +-0.61),
and much heavier links (lower leg 5.1 kg against 1.5 kg). Its torso joint order is roll, pitch, yaw from the pelvis
(V2_7: pitch, roll, yaw).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from repro.robot.joints import FRICTION_FRACTION, JOINT_NAMES, JOINTS, Joint
from repro.robot.state import BODY_NAMES, FORCE_TORQUE_SENSORS

_ICUB3 = "icub-tech-iit documentation 'iCub 3 joints' (docs/icub3/icub3-joints.md)"
_SEA = "robotology/community#256 (iCub 2.5 leg motor, 37 N m / 7.64 rad/s at 1:100)"
_HD = "Harmonic Drive CSD repeated-peak torque (recalled catalogue value)"


def _v3(name: str, torque: float, speed: float, drive: str, basis: str) -> Joint:
    return Joint(name, torque, speed, f"{_ICUB3}: {drive}; {basis}", estimate=True)


_SMALL = f"motor-limited, {_SEA}"
_BIG = f"motor 37 N m x2.4 (volume D^2 L vs OD 49.2) capped by the drive, {_HD}; speed 7.64/sqrt(2.4) ({_SEA})"


def _v3_leg(side: str) -> list[Joint]:
    return [
        _v3(f"{side}_hip_pitch", 57.0, 4.9, "MOOG C2900580 + CSD-20-100", f"drive-limited 57 N m, {_BIG}"),
        _v3(f"{side}_hip_roll", 37.0, 7.64, "MOOG C2900576 + CSD-20-100", _SMALL),
        _v3(f"{side}_hip_yaw", 37.0, 7.64, "MOOG C2900576 + CSD-20-100", _SMALL),
        _v3(f"{side}_knee", 85.0, 4.9, "MOOG C2900580 + CSD-25-100", f"motor-limited 89 rounded down, {_BIG}"),
        _v3(f"{side}_ankle_pitch", 85.0, 4.9, "MOOG C2900580 + CSD-25-100", f"motor-limited 89 rounded down, {_BIG}"),
        _v3(
            f"{side}_ankle_roll",
            37.0,
            4.8,
            "MOOG C2900575 + CSD-17-160",
            f"motor 26.5 x 1.6 = 42 N m, drive-limited to 37 ({_HD}); speed 7.64 x 100/160 ({_SEA})",
        ),
    ]


def _v3_arm(side: str) -> list[Joint]:
    shoulder = "MOOG C2900576 + harmonic drive 1:100 (size not given)"
    wrist = {j.name: j for j in JOINTS}
    return [
        _v3(f"{side}_shoulder_pitch", 37.0, 7.64, shoulder, _SMALL),
        _v3(f"{side}_shoulder_roll", 37.0, 7.64, shoulder, _SMALL),
        _v3(f"{side}_shoulder_yaw", 37.0, 7.64, shoulder, _SMALL),
        _v3(f"{side}_elbow", 37.0, 7.64, shoulder, _SMALL),
    ] + [
        _v3(n, wrist[n].stall_torque, wrist[n].no_load_speed, drive, f"V2_7 value reused ({wrist[n].source})")
        for n, drive in (
            (f"{side}_wrist_prosup", "DC motor + harmonic drive 1:100"),
            (f"{side}_wrist_pitch", "DC motor, gearbox 1:159, cables 14/18.8 (coupled with yaw)"),
            (f"{side}_wrist_yaw", "DC motor, gearbox 1:159, cables 14/18.8 (coupled with pitch)"),
        )
    ]


def _v3_neck() -> list[Joint]:
    v2 = {j.name: j for j in JOINTS}
    coupled = "DC motor, belt 18/28, harmonic drive 1:100, cables 30.5/31.7 (pitch and roll coupled)"
    return [
        _v3(n, v2[n].stall_torque, v2[n].no_load_speed, drive, f"V2_7 value reused ({v2[n].source})")
        for n, drive in (
            ("neck_pitch", coupled),
            ("neck_roll", coupled),
            ("neck_yaw", "DC motor + harmonic drive 1:100"),
        )
    ]


V3_JOINTS: tuple[Joint, ...] = tuple(
    _v3_leg("l")
    + _v3_leg("r")
    + [
        _v3("torso_pitch", 37.0, 7.64, "waist pitch: MOOG C2900576 + CSD-20-100", _SMALL),
        _v3("torso_roll", 37.0, 7.64, "waist roll: MOOG C2900576 + CSD-20-100", _SMALL),
        _v3("torso_yaw", 37.0, 7.64, "upper-body yaw: MOOG C2900576 + harmonic drive 1:100", _SMALL),
    ]
    + _v3_neck()
    + _v3_arm("l")
    + _v3_arm("r")
)

# (axis index, sign) of the robot's left, up and front directions in a frame
Axes = tuple[tuple[int, int], tuple[int, int], tuple[int, int]]


@dataclass(frozen=True)
class Robot:
    """A robot model: its CLI name, the `icub-models` model, its joint table in `JOINT_NAMES` order, and how its
    bodies map onto the state's (V2_7-named) body slots.

    Body slot k >= 1 of `state.BODY_NAMES` is the body moved by joint k - 1 of `JOINT_NAMES` (the child link of
    that revolute joint), so rewards read the same slots on both models. `body_frames` re-expresses each slot's link
    frame in V2_7's link-frame convention (the reward reads the chest's +x left, +y up, +z front): a string of three
    signed native axes, canonical x then y then z ("+y+z+x": canonical x is the native +y); measured at q = 0 with
    both models' anatomical axes aligned, rounded to the nearest axis permutation (tests/envs/test_robot_choice.py).
    """

    name: str
    model: str
    joints: tuple[Joint, ...]
    mass: float  # kg, the sum of the URDF's <inertial> masses
    body_names: tuple[str, ...]  # the native body in each state.BODY_NAMES slot (after URDF_MERGE_FIXED_LINKS)
    root_axes: Axes  # left, up, front in PyBullet's base frame (the root inertial frame), within the stated angle
    urdf_axes: Axes  # left, up, front in the URDF root_link frame (exact): the state's root frame is built on it
    body_frames: tuple[str, ...]  # per body slot (root first; the root's frame comes from urdf_axes)
    # state.FORCE_TORQUE_SENSORS slot -> the URDF <sensor> names it reads (several: their wrenches summed)
    force_torque_sensors: tuple[tuple[str, ...], ...]

    def __post_init__(self) -> None:
        if tuple(j.name for j in self.joints) != JOINT_NAMES:
            raise ValueError(f"{self.name}: the joint table is not in JOINT_NAMES order")
        if len(self.body_names) != len(BODY_NAMES) or len(self.body_frames) != len(BODY_NAMES):
            raise ValueError(f"{self.name}: one body name and frame per state.BODY_NAMES slot")
        if len(self.force_torque_sensors) != len(FORCE_TORQUE_SENSORS):
            raise ValueError(f"{self.name}: one sensor group per state.FORCE_TORQUE_SENSORS slot")

    @cached_property
    def stall_torque(self) -> np.ndarray:
        """N m, in JOINT_NAMES order (the motor model's and the action scaling's table)."""
        return np.array([j.stall_torque for j in self.joints])

    @cached_property
    def no_load_speed(self) -> np.ndarray:
        """rad/s, in JOINT_NAMES order."""
        return np.array([j.no_load_speed for j in self.joints])

    @cached_property
    def friction_torque(self) -> np.ndarray:
        """N m: the drives' dry friction, the same fraction of stall torque as V2_7's (joints.FRICTION_FRACTION)."""
        return FRICTION_FRACTION * self.stall_torque

    @cached_property
    def back_emf_damping(self) -> np.ndarray:
        """N m s/rad: a DC motor's torque falls to zero at the no-load speed."""
        return self.stall_torque / self.no_load_speed

    @property
    def weight(self) -> float:
        """N, the robot's weight (the force scale of its F/T readings)."""
        return self.mass * GRAVITY


GRAVITY = 9.81  # m/s^2, as the simulation sets it


def _chain(side: str, *links: str) -> tuple[str, ...]:
    return tuple(f"{side}_{link}" for link in links)


_LEG = ("hip_1", "hip_2", "upper_leg", "lower_leg", "ankle_1", "ankle_2")
_SENSORS_V2_7 = (("l_leg_ft",), ("r_leg_ft",), ("l_foot_ft",), ("r_foot_ft",), ("l_arm_ft",), ("r_arm_ft",))
V2_7 = Robot(
    name="icub-v2_7",
    model="iCubGazeboV2_7",
    joints=JOINTS,
    mass=33.0617,
    body_names=BODY_NAMES,
    root_axes=((0, 1), (1, 1), (2, 1)),  # +x left, +y up the spine, +z front (within ~13 deg)
    urdf_axes=((1, -1), (2, 1), (0, -1)),  # root_link: +x back, +y right, +z up
    body_frames=("+x+y+z",) * len(BODY_NAMES),
    force_torque_sensors=_SENSORS_V2_7,
)
_ARM_V3 = ("+y+z+x",) + ("-z+y+x",) * 6, ("-y-z+x",) + ("+z-y+x",) * 6  # left, right
V3 = Robot(
    name="icub-v3",
    model="iCubGazeboV3",
    joints=V3_JOINTS,
    mass=52.4671,
    # neck_1 is fixed to the chest, and the arm F/T joint fixes shoulder_3 to shoulder_2: both merge away. The
    # torso joints run roll, pitch, yaw from the pelvis, so torso_pitch (slot torso_1) moves V3's torso_2.
    body_names=("root_link",)
    + _chain("l", *_LEG)
    + _chain("r", *_LEG)
    + ("torso_2", "torso_1", "chest", "neck_2", "neck_3", "head")
    + _chain("l", "shoulder_1", "shoulder_2", "upper_arm", "elbow_1", "forearm", "wrist_1", "hand")
    + _chain("r", "shoulder_1", "shoulder_2", "upper_arm", "elbow_1", "forearm", "wrist_1", "hand"),
    root_axes=((0, -1), (2, 1), (1, 1)),  # +x right, +y front, +z up (within ~3 deg): identity stands it upright
    urdf_axes=((1, 1), (2, 1), (0, 1)),  # root_link: +x front, +y left, +z up
    # every V3 link frame is x front, y left, z up at q = 0; V2_7's upper-body frames are x left, y up, z front
    body_frames=("+x+y+z",) * 13 + ("+y+z+x",) * 6 + _ARM_V3[0] + _ARM_V3[1],
    # the foot slot is the whole foot: V3's front and rear foot sensors summed
    force_torque_sensors=(
        ("l_leg_ft",),
        ("r_leg_ft",),
        ("l_foot_front_ft", "l_foot_rear_ft"),
        ("r_foot_front_ft", "r_foot_rear_ft"),
        ("l_arm_ft",),
        ("r_arm_ft",),
    ),
)
ROBOTS: dict[str, Robot] = {robot.name: robot for robot in (V2_7, V3)}
DEFAULT_ROBOT = V2_7.name


def get_robot(name: str) -> Robot:
    """The robot called `name` on the command line; unknown names raise with the valid ones."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise KeyError(f"unknown robot {name!r}; valid: {', '.join(ROBOTS)}") from None
