"""Checks that a physics setting is fit for training: the evidence behind `SimulationConfig`'s defaults.

Each check plays the real env and returns numbers; tests run short versions with the same thresholds and the
README's evidence table comes from `python -m repro.envs.physics_checks` (full lengths, every candidate setting).

* resting drift: the root's displacement over 50 s of zero action at full actuator strength, once the robot has come
  to rest (numerical creep; also reported from the start pose, where a limb may still slump; with the clamp near 0
  the robot is limp and its limbs really do slump a while);
* random torques: episodes of uniform random actions at full torque (no clamp): blow-ups or non-finite states,
  joint speeds as a multiple of each joint's no-load speed (p99.9 and max), joint-limit overshoot (rad);
* scripted motions: open-loop joint-target scripts (a roll-over and a sit-up) played through a PD law on the
  action, as a user's hand-written controller would; the fraction of start poses in which the motion succeeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass

import numpy as np

from repro.envs.icub_env import EnvConfig, ICubDevelopEnv
from repro.envs.physics import PHYSICS, SimulationConfig
from repro.envs.robots import DEFAULT_ROBOT, ROBOTS
from repro.robot.joints import JOINT_NAMES
from repro.robot.state import body_axis

CONTROL_HZ = 60
MAX_DRIFT = 0.01  # m over 50 s of rest
MAX_SPEED_P999 = 1.3  # x no-load speed
MAX_OVERSHOOT = 0.05  # rad beyond a joint limit
DRIFT_SEEDS = 10  # start poses of the resting check
REST_WAIT = 20.0  # s at most for a start pose to come to rest
REST_JOINT_SPEED = 0.01  # rad/s: at rest below this ...
REST_BODY_SPEED = 0.002  # m/s ... and this, for REST_STEPS control steps in a row
REST_STEPS = 30


def _zero_reward(state):
    return np.zeros(state.num_robots)


def _env(simulation: SimulationConfig, clamp: bool, steps: int) -> ICubDevelopEnv:
    config = EnvConfig(episode_steps=steps, clamp=clamp, stagnation_steps=None, simulation=simulation, blowup_speed=1e9)
    return ICubDevelopEnv(config, reward=_zero_reward)


def resting_drift(simulation: SimulationConfig, seconds: float = 50.0, seed: int = 0, clamp: bool = False,
                  from_rest: bool = True) -> float:  # fmt: skip
    """Root displacement (m) over `seconds` of zero action.

    From the settled start pose, or (`from_rest`) from the moment the robot has come to rest: a start pose can leave
    a limb that its dry friction cannot hold, which then slumps slowly against the motors' damping; that is real
    motion, not the numerical creep this checks.
    """
    steps = int(seconds * CONTROL_HZ)
    env = _env(simulation, clamp, steps + int(REST_WAIT * CONTROL_HZ) + 1)
    env.reset(seed=seed)
    zero = np.zeros(len(JOINT_NAMES))
    still = 0
    for _ in range(int(REST_WAIT * CONTROL_HZ) if from_rest else 0):
        state = env.state
        moving = np.abs(state.joint_velocity).max() > REST_JOINT_SPEED
        moving |= np.linalg.norm(state.body_linear_velocity[0], axis=-1).max() > REST_BODY_SPEED
        still = 0 if moving else still + 1
        if still >= REST_STEPS:
            break
        env.step(zero)
    start = env.state.base_position[0].copy()
    for _ in range(steps):
        env.step(zero)
    drift = float(np.linalg.norm(env.state.base_position[0] - start))
    env.close()
    return drift


@dataclass
class RandomTorqueReport:
    episodes: int
    steps: int
    blowups: int  # episodes with a non-finite state or a speed above 50 m/s or rad/s
    speed_p999: float  # x no-load speed, over every joint and step
    speed_max: float
    overshoot_max: float  # rad beyond the nearest joint limit


def random_torques(simulation: SimulationConfig, episodes: int = 50, steps: int = 600, seed: int = 0):
    """Episodes of uniform random actions at full torque: blow-ups, joint speeds and limit overshoot."""
    env = _env(simulation, clamp=False, steps=steps + 1)
    rng = np.random.default_rng(seed)
    blowups, speeds, overshoot = 0, [], 0.0
    no_load = env.sim.model.no_load_speed
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        lower, upper = env.sim.lower, env.sim.upper
        for _ in range(steps):
            env.step(rng.uniform(-1.0, 1.0, len(JOINT_NAMES)))
            state = env.state
            finite = all(np.all(np.isfinite(a)) for a in (state.body_position, state.joint_velocity))
            if not finite or np.abs(state.joint_velocity).max() > 50 or np.abs(state.body_linear_velocity).max() > 50:
                blowups += 1
                break
            q = state.joint_position[0]
            speeds.append(np.abs(state.joint_velocity[0]) / no_load)
            overshoot = max(overshoot, float(np.max(np.maximum(q - upper, lower - q))))
    env.close()
    speeds = np.concatenate(speeds)
    return RandomTorqueReport(episodes, steps, blowups, float(np.quantile(speeds, 0.999)), float(speeds.max()),
                              overshoot)  # fmt: skip


def speeds_reached(simulation: SimulationConfig) -> np.ndarray:
    """Top speed of each joint driven alone at full command from its lower limit (x its table no-load speed).

    Without gravity, floating, without self-collision (limbs hitting each other would whip a joint): what the
    actuator model lets a joint reach before its range ends.
    """
    import pybullet as p

    env = _env(dataclasses.replace(simulation, self_collision=False), clamp=False, steps=10**6)
    env.reset(seed=0)
    sim = env.sim
    p.setGravity(0, 0, 0, physicsClientId=sim.client)
    reached = np.zeros(len(JOINT_NAMES))
    for j in range(len(JOINT_NAMES)):
        q = np.clip(np.zeros(len(JOINT_NAMES)), sim.lower, sim.upper)
        q[j] = sim.lower[j] + 0.02
        sim.set_pose([0, 0, 2], [0, 0, 0, 1], q)
        action = np.zeros(len(JOINT_NAMES))
        action[j] = 1.0
        for _ in range(60):
            env.step(action)
            position, velocity = sim.joint_state()
            reached[j] = max(reached[j], velocity[j])
            if position[j] > sim.upper[j] - 0.05:
                break
    env.close()
    return reached / sim.model.no_load_speed


# Scripted motions: (seconds from the start, {joint: target angle rad}); unnamed joints hold 0 (clipped into
# limits). Targets change at each key time; a PD law on the action tracks them. Both were found by a cross-entropy
# search over joint targets scored on the old and the new physics together (3 start poses each), and are checked
# on 16 other start poses. Roll-over: a three-quarter roll, ending with the chest ~20 deg past facing sideways.
ROLL_OVER_SCRIPT = (
    (
        0.0,
        {"l_hip_pitch": -0.28, "l_hip_roll": 1.89, "l_hip_yaw": -0.44, "l_knee": -1.83, "r_hip_pitch": 0.09,
         "r_hip_roll": 0.99, "r_hip_yaw": 0.02, "r_knee": -1.72, "torso_pitch": 0.18, "torso_roll": -0.48,
         "torso_yaw": -0.14, "l_shoulder_pitch": -1.04, "l_shoulder_roll": 0.5, "l_shoulder_yaw": -0.32,
         "r_shoulder_pitch": -0.46, "r_shoulder_roll": 1.15, "r_shoulder_yaw": 0.8, "neck_yaw": -0.32},
    ),
    (
        1.0,
        {"l_hip_pitch": -0.28, "l_hip_roll": 0.77, "l_hip_yaw": 1.23, "l_knee": -1.47, "r_hip_pitch": 1.46,
         "r_hip_roll": 0.2, "r_hip_yaw": 0.19, "r_knee": -0.28, "torso_pitch": 0.39, "torso_roll": 0.22,
         "torso_yaw": 0.42, "l_shoulder_pitch": -0.42, "l_shoulder_roll": 2.42, "l_shoulder_yaw": 0.44,
         "r_shoulder_pitch": -1.2, "r_shoulder_roll": 1.69, "r_shoulder_yaw": 0.26, "neck_yaw": -0.55},
    ),
    (
        2.0,
        {"l_hip_pitch": 0.48, "l_hip_roll": -0.06, "l_hip_yaw": 0.97, "l_knee": -0.74, "r_hip_pitch": 1.58,
         "r_hip_roll": 0.44, "r_hip_yaw": -0.13, "r_knee": -1.63, "torso_pitch": 0.88, "torso_roll": -0.3,
         "torso_yaw": 0.82, "l_shoulder_pitch": -0.23, "l_shoulder_roll": 0.31, "l_shoulder_yaw": 1.33,
         "r_shoulder_pitch": -1.06, "r_shoulder_roll": 0.06, "r_shoulder_yaw": 1.22, "neck_yaw": -0.06},
    ),
)  # fmt: skip
# Sit-up: legs spread, trunk pitched forward, arms out; the spine comes up ~38 deg.
SIT_UP_SCRIPT = (
    (
        0.0,
        {"l_hip_pitch": 0.54, "l_hip_roll": 1.23, "l_knee": -1.0, "r_hip_pitch": 0.33, "r_hip_roll": 0.9,
         "r_knee": -1.32, "l_ankle_pitch": -0.45, "r_ankle_pitch": -0.1, "torso_pitch": 0.89,
         "l_shoulder_pitch": -1.56, "l_shoulder_roll": 1.62, "l_elbow": 0.71, "r_shoulder_pitch": -0.37,
         "r_shoulder_roll": 1.45, "r_elbow": 0.83, "neck_pitch": -0.41},
    ),
    (
        1.0,
        {"l_hip_pitch": 0.57, "l_hip_roll": 1.05, "l_knee": -1.41, "r_hip_pitch": 0.18, "r_hip_roll": 1.18,
         "r_knee": -0.55, "l_ankle_pitch": 0.46, "r_ankle_pitch": -0.1, "torso_pitch": 1.14,
         "l_shoulder_pitch": -0.48, "l_shoulder_roll": 1.72, "l_elbow": 1.24, "r_shoulder_pitch": -1.51,
         "r_shoulder_roll": 1.12, "r_elbow": 0.43, "neck_pitch": -0.11},
    ),
    (
        2.0,
        {"l_hip_pitch": 0.83, "l_hip_roll": 0.83, "l_knee": -0.83, "r_hip_pitch": -0.15, "r_hip_roll": 1.55,
         "r_knee": -0.51, "l_ankle_pitch": -0.2, "r_ankle_pitch": -0.41, "torso_pitch": 1.11,
         "l_shoulder_pitch": -1.33, "l_shoulder_roll": 1.32, "l_elbow": 0.94, "r_shoulder_pitch": -0.5,
         "r_shoulder_roll": 1.1, "r_elbow": 1.28, "neck_pitch": -0.23},
    ),
)  # fmt: skip
SCRIPTS = {"roll_over": ROLL_OVER_SCRIPT, "sit_up": SIT_UP_SCRIPT}
SCRIPT_SECONDS = {"roll_over": 5.0, "sit_up": 4.0}
PD_GAIN = 8.0  # action per rad of error (saturates at 1/8 rad)
PD_DAMPING = 0.4  # action per rad/s


def _targets(script, lower: np.ndarray, upper: np.ndarray) -> list[tuple[float, np.ndarray]]:
    index = {name: i for i, name in enumerate(JOINT_NAMES)}
    out = []
    for start, joints in script:
        q = np.zeros(len(JOINT_NAMES))
        for name, value in joints.items():
            q[index[name]] = value
        out.append((start, np.clip(q, lower, upper)))
    return out


def script_succeeded(name: str, state) -> bool:
    """Roll-over: the chest faces the ground (its normal points > 10 deg below the horizon). Sit-up: the spine is
    raised > 30 deg."""
    if name == "roll_over":
        return bool(body_axis(state, "chest", 2)[0, 2] < -np.sin(np.pi / 18))
    return bool(body_axis(state, "chest", 1)[0, 2] > np.sin(np.pi / 6))


def scripted_motion(simulation: SimulationConfig, name: str, seed: int) -> bool:
    """Play a scripted motion from the start pose of `seed` (clamp off); True if it reached its goal."""
    steps = int(SCRIPT_SECONDS[name] * CONTROL_HZ)
    env = _env(simulation, clamp=False, steps=steps + 1)
    env.reset(seed=seed)
    targets = _targets(SCRIPTS[name], env.sim.lower, env.sim.upper)
    for t in range(steps):
        target = [q for start, q in targets if start <= t / CONTROL_HZ][-1]
        state = env.state
        action = PD_GAIN * (target - state.joint_position[0]) - PD_DAMPING * state.joint_velocity[0]
        env.step(np.clip(action, -1.0, 1.0))
    succeeded = script_succeeded(name, env.state)
    env.close()
    return succeeded


def success_rate(simulation: SimulationConfig, name: str, seeds) -> float:
    return float(np.mean([scripted_motion(simulation, name, s) for s in seeds]))


BEFORE = dataclasses.replace(PHYSICS["v1"], solver_iterations=50, urdf_joint_damping=True, friction_anchor=False)
FIRST_CAMPAIGN = PHYSICS["v1"]  # the default: the guard within the motor's torque, no margin
END_STOP = dataclasses.replace(PHYSICS["v2"], limit_margin=0.03)  # the guard an end-stop 0.03 rad inside the limits
CANDIDATES = {
    "before: 240 Hz x 4, 50 iterations, URDF damping": BEFORE,
    "default (v1): 240 Hz x 4, 20 iterations, no URDF damping, anchors": FIRST_CAMPAIGN,
    "180 Hz x 3, no URDF damping, anchors": dataclasses.replace(FIRST_CAMPAIGN, physics_dt=1 / 180, substeps=3),
    "120 Hz x 2, URDF damping, no anchors": dataclasses.replace(
        FIRST_CAMPAIGN, physics_dt=1 / 120, substeps=2, urdf_joint_damping=True, friction_anchor=False
    ),
    "120 Hz x 2, no URDF damping, anchors": dataclasses.replace(FIRST_CAMPAIGN, physics_dt=1 / 120, substeps=2),
    "120 Hz x 2, end-stop 0.03 rad inside the limits": dataclasses.replace(END_STOP, physics_dt=1 / 120, substeps=2),
    "180 Hz x 3, end-stop 0.03 rad inside the limits": END_STOP,
    "180 Hz x 3, end-stop at the limits": dataclasses.replace(PHYSICS["v2"], limit_margin=0.0),
    "v2: 180 Hz x 3, end-stop 0.01 rad inside the limits": PHYSICS["v2"],
}


def report(simulation: SimulationConfig, episodes: int, seeds: int) -> dict:
    """Every check of one setting at the given lengths, with the thresholds it is judged by."""
    started = time.perf_counter()
    rand = random_torques(simulation, episodes=episodes)
    reached = speeds_reached(simulation)
    out = {
        "speed_reached_median": float(np.median(reached)),
        "speed_reached_min": float(reached.min()),
        "resting_drift_m": max(resting_drift(simulation, seed=s) for s in range(DRIFT_SEEDS)),
        "start_drift_m": max(resting_drift(simulation, seed=s, from_rest=False) for s in range(DRIFT_SEEDS)),
        **{f"random_{k}": v for k, v in dataclasses.asdict(rand).items()},
        **{f"{name}_success": success_rate(simulation, name, range(seeds)) for name in SCRIPTS},
    }
    out["passes"] = bool(out["resting_drift_m"] < MAX_DRIFT and rand.blowups == 0
                         and rand.speed_p999 <= MAX_SPEED_P999 and rand.overshoot_max <= MAX_OVERSHOOT)  # fmt: skip
    out["seconds"] = time.perf_counter() - started
    return out


def format_table(reports: dict[str, dict]) -> str:
    """The README's evidence table (markdown) from `report` results by setting."""
    lines = [
        "| setting | top speed reached, median / min (x no-load) | drift 50 s at rest / from the start pose (cm) "
        "| blow-ups "
        "| speed p99.9 / max (x no-load) | limit overshoot (rad) | roll-over | sit-up |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, r in reports.items():
        lines.append(
            f"| {label} | {r['speed_reached_median']:.2f} / {r['speed_reached_min']:.2f} "
            f"| {100 * r['resting_drift_m']:.2f} / {100 * r['start_drift_m']:.2f} "
            f"| {r['random_blowups']} / {r['random_episodes']} "
            f"| {r['random_speed_p999']:.2f} / {r['random_speed_max']:.2f} | {r['random_overshoot_max']:.3f} "
            f"| {r['roll_over_success']:.0%} | {r['sit_up_success']:.0%} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50, help="random-torque episodes of 600 steps")
    parser.add_argument("--seeds", type=int, default=16, help="start poses per scripted motion")
    parser.add_argument("--json", help="write the reports here")
    parser.add_argument("--robot", choices=list(ROBOTS), default=DEFAULT_ROBOT, help="robot model")
    parser.add_argument("--physics", choices=list(PHYSICS), action="append",
                        help="check this named setting (repeatable; default: every candidate on V2_7, the default "
                             "setting on another robot)")  # fmt: skip
    args = parser.parse_args(argv)
    reports = {}
    if args.physics:
        candidates = {f"{args.robot}, {name}": dataclasses.replace(PHYSICS[name], robot=args.robot)
                      for name in args.physics}  # fmt: skip
    elif args.robot != DEFAULT_ROBOT:
        candidates = {f"{args.robot}, default setting": SimulationConfig(robot=args.robot)}
    else:
        candidates = CANDIDATES
    for label, simulation in candidates.items():
        reports[label] = report(simulation, args.episodes, args.seeds)
        print(label, json.dumps(reports[label]), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(reports, f, indent=2)
    print(format_table(reports))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
