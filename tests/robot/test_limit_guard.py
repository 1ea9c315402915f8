"""The joint-limit guard: predicted from the torques, an end-stop keeps every joint of a coupled robot inside its
stops, and a joint inside the margin may leave its limit but not approach it."""

import numpy as np

from repro.robot.joints import limit_guard

DT = 1 / 120


def coupled_robots(k=4, joints=6, seed=0):
    """Mass matrices with strong off-diagonal coupling (a light pelvis between hips and torso)."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(k, joints, joints))
    inverse_inertia = np.linalg.inv(a @ a.transpose(0, 2, 1) + 0.5 * np.eye(joints))
    return rng, inverse_inertia


def next_position(torque, position, velocity, inverse_inertia):
    return position + DT * (velocity + DT * np.einsum("kij,kj->ki", inverse_inertia, torque))


def test_an_end_stop_keeps_every_coupled_joint_inside_its_stops():
    rng, inverse_inertia = coupled_robots()
    k, j = inverse_inertia.shape[:2]
    lower, upper = np.full((k, j), -0.05), np.full((k, j), 0.05)
    position, velocity = rng.uniform(-0.04, 0.04, (k, j)), rng.normal(scale=8.0, size=(k, j))
    torque = rng.normal(scale=20.0, size=(k, j))
    stall = np.full(j, 20.0)
    guarded = limit_guard(torque, position, velocity, inverse_inertia, lower, upper, DT, np.ones(k), stall,
                          margin=0.01, end_stop=True)  # fmt: skip
    reached = next_position(guarded, position, velocity, inverse_inertia)
    assert np.all(reached >= lower + 0.01 - 1e-9) and np.all(reached <= upper - 0.01 + 1e-9)
    # the same fast joints overshoot under the motor-bounded guard: the end-stop is what holds them
    bounded = limit_guard(torque, position, velocity, inverse_inertia, lower, upper, DT, np.ones(k), stall)
    assert np.abs(next_position(bounded, position, velocity, inverse_inertia)).max() > 0.05


def test_a_joint_far_from_its_limits_keeps_its_motor_torque():
    _, inverse_inertia = coupled_robots(k=1, joints=3)
    torque = np.array([[1.0, -2.0, 0.5]])
    still, limit = np.zeros((1, 3)), np.full((1, 3), 1.0)
    guarded = limit_guard(torque, still, still, inverse_inertia, -limit, limit, DT, np.ones(1), np.full(3, 5.0),
                          margin=0.03, end_stop=True)  # fmt: skip
    np.testing.assert_array_equal(guarded, torque)


def test_inside_the_margin_a_joint_may_leave_its_limit_but_not_approach_it():
    inverse_inertia = np.eye(1)[None] * 10.0
    lower, upper = np.full((1, 1), -1.0), np.full((1, 1), 1.0)
    inside = np.full((1, 1), 0.99)  # within 0.03 of the upper limit
    for velocity, pushed in ((0.5, 3.0), (-0.5, -3.0)):
        guarded = limit_guard(np.full((1, 1), pushed), inside, np.full((1, 1), velocity), inverse_inertia, lower,
                              upper, DT, np.ones(1), np.full(1, 5.0), margin=0.03, end_stop=True)  # fmt: skip
        reached_velocity = velocity + DT * 10.0 * guarded[0, 0]
        if velocity > 0:  # toward the limit: stopped, not pushed back out
            assert abs(reached_velocity) < 1e-9
        else:  # away from it: untouched
            assert guarded[0, 0] == pushed
