"""The default physics passes the checks that chose it (short versions, the README's thresholds)."""

import pytest

from repro.envs import physics_checks as checks
from repro.envs.simulation import SimulationConfig

DEFAULT = SimulationConfig()


def test_a_resting_robot_does_not_creep():
    """Once at rest, 50 s of zero action at full actuator strength move the robot less than 1 cm (no creep). Not
    every pose passes: docs/physics.md's table reports the worst of ten (1.10 cm); one pose here, as each costs a
    minute of the suite (`python -m repro.envs.physics_checks` runs all ten)."""
    assert checks.resting_drift(DEFAULT, seconds=50.0, seed=0) < checks.MAX_DRIFT


def test_random_full_torques_stay_stable_fast_and_inside_the_limits():
    """Random full torques: no blow-up, joint speeds near the motors' no-load speeds, limits crossed by < 0.05 rad."""
    report = checks.random_torques(DEFAULT, episodes=1, steps=600, seed=7)  # test_env.py plays a longer one
    assert report.blowups == 0
    assert report.speed_p999 <= checks.MAX_SPEED_P999
    assert report.overshoot_max <= checks.MAX_OVERSHOOT


def test_every_joint_reaches_about_its_documented_no_load_speed():
    """Driven alone at full command, each joint tops out near the joint table's no-load speed (not far below it, as
    the URDF's placeholder damping made the wrists, neck and elbows)."""
    reached = checks.speeds_reached(DEFAULT)
    assert reached.min() > 0.75 and reached.max() < 1.2


@pytest.mark.parametrize("motion", sorted(checks.SCRIPTS))
def test_scripted_motions_still_work(motion):
    """The scripted roll-over and sit-up, found on the old and the new physics together, reach their goal from most
    start poses they were not found on."""
    successes = [checks.scripted_motion(DEFAULT, motion, seed) for seed in (20, 21, 22, 23)]
    assert sum(successes) >= 3, successes
