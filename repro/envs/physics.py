"""The physics settings of a simulation, and the named settings a run picks (`Preset.physics`). No simulator here:
a preset and `repro plan` read it without loading PyBullet."""

from __future__ import annotations

from dataclasses import dataclass

from repro.envs.robots import DEFAULT_ROBOT


@dataclass(frozen=True)
class SimulationConfig:
    """Physics settings. docs/physics.md gives the evidence behind each default."""

    # 240 Hz: Bullet's joint limits act only once crossed, so a joint overshoots by about its speed x dt. An end-stop
    # guard inside the limits fixes that at 180 Hz (physics v2, the paper and cpu presets'); 120 Hz fails V3's
    # scripted sit-up. These defaults are v1, the first campaign's and smoke's (docs/physics.md).
    physics_dt: float = 1.0 / 240.0  # s, one PyBullet step
    substeps: int = 4  # physics steps per control step (60 Hz control)
    self_collision: bool = True
    solver_iterations: int = 20  # 50 costs 1.2x for no visible difference (README, physics checks)
    solver_residual_threshold: float = 1e-5  # 1e-4 (the probe's) lets a resting robot creep
    urdf_joint_damping: bool = False  # keep the URDF's placeholder <dynamics damping="1.0"> (applied explicitly)
    friction_anchor: bool = True  # Bullet's friction anchors: resting contacts hold instead of creeping
    limit_margin: float = 0.0  # rad inside each joint limit where the limit guard stops a joint (`limit_guard`)
    end_stop: bool = False  # the guard brakes as a mechanical end-stop, beyond the motor's torque (`limit_guard`)
    lateral_friction: float = 0.8
    start_pose_fraction: float = 0.5  # random start angles span this fraction of each joint's range
    settle_steps: int = 90  # control steps with zero torque after placing the robot on the ground
    render: bool = False  # load visual meshes (for rendering only)
    robot: str = DEFAULT_ROBOT  # the robot model (`repro.envs.robots.ROBOTS`): icub-v2_7 or icub-v3

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.substeps


# Named physics settings (`Preset.physics`, `repro run --set physics=NAME`); run.json records the fields themselves.
PHYSICS: dict[str, SimulationConfig] = {
    # the first campaign's and smoke's: 240 Hz x 4, a limit guard within the motor's torque
    "v1": SimulationConfig(),
    # the paper and cpu presets' from the second campaign on. 3/4 of v1's physics steps, the guard an end-stop 0.01 rad
    # inside the limits: it passes the checks v1 passes, on both models (docs/physics.md); at 0.03 rad it lost V2_7's
    # scripted roll-over, at the limits V3 overshot them
    "v2": SimulationConfig(physics_dt=1.0 / 180.0, substeps=3, limit_margin=0.01, end_stop=True),
}
