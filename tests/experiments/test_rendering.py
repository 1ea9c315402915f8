"""`repro render`: a policy from a tiny checkpoint plays headless and leaves a non-blank filmstrip and a GIF."""

import dataclasses

import imageio.v3 as iio
import numpy as np
import pytest

from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.rendering import Played, inspect_policy, locked_skills, render_policy
from repro.experiments.training import train
from repro.rewards import skills
from repro.rewards.poses import POSE_NAMES
from repro.rewards.structures import get_structure, make_reward

PRESET = dataclasses.replace(SMOKE, episodes=1)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(plan, checkpoint) of a one-episode smoke run."""
    plan = RunPlan(EXPERIMENTS["full"], PRESET, seed=0, results_dir=tmp_path_factory.mktemp("results"))
    train(plan, progress=False)
    return plan, plan.checkpoint_dir / "episode0001.pth"


def test_a_skill_stays_locked_for_the_filmstrip_until_a_parent_passes():
    """A skill is locked until the structure pays it: until one parent's raw score has passed. So crawl's raw score
    passing before kneel leaves crawl locked (the filmstrip names it as its score), but it unlocks stand, as the
    reward does; roots and structures without edges are never locked."""
    graph = get_structure("graph")
    evaluator = make_reward(graph)
    zero = {skill: np.zeros(1) for skill in graph.skills}
    _, info = evaluator.evaluate({**zero, "roll_over": np.ones(1)})
    assert locked_skills(graph, info["achievements"]) == {
        "crouch": ["kneel"], "crawl": ["kneel"], "stand": ["crouch", "crawl"], "walk": ["stand"]}
    _, info = evaluator.evaluate({**zero, "crawl": np.ones(1)})  # achievements are kept from earlier steps
    assert locked_skills(graph, info["achievements"]) == {"crouch": ["kneel"], "crawl": ["kneel"], "walk": ["stand"]}
    _, info = evaluator.evaluate({**zero, "kneel": np.ones(1)})
    assert locked_skills(graph, info["achievements"]) == {"walk": ["stand"]}
    assert locked_skills(get_structure("sum"), {}) == {}
    early = Played(0, {"roll_over": 9, "crawl": 50}, {"roll_over": 1.0, "crawl": 0.7}, [], [], locked={"crawl"})
    assert early.score == (1, 1.7)  # the furthest robot is picked by the skills it passed once unlocked


def test_render_writes_a_filmstrip_and_a_gif(tmp_path, trained):
    """A one-episode smoke checkpoint renders with PyBullet's CPU renderer into images that show something."""
    strip, gif = render_policy(trained[1], EXPERIMENTS["full"], PRESET, tmp_path / "out", steps=12)
    image = iio.imread(strip)
    assert image.ndim == 3 and image.shape[0] > 100 and image[..., :3].std() > 10  # not a blank canvas
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] >= 3  # the start and one frame every GIF_EVERY steps
    first = frames[0][..., :3].astype(float)
    assert first.std() > 5 and not np.all(first == first[0, 0])


def test_best_of_replays_the_furthest_robot_exactly(tmp_path, trained):
    """A seed fixes a robot's episode: played without and with rendering it passes the same skills at the same
    steps with the same best rewards, so `best_of` can pick unrendered and draw the replay; frames are large."""
    from repro.envs.render import FRAME_SIZE
    from repro.experiments.evaluation import load_policy
    from repro.experiments.rendering import _play

    plan, checkpoint = trained
    player = load_policy(plan, checkpoint)
    quiet = _play(player, plan, 3, 20, stochastic=True, render=False)
    drawn = _play(player, plan, 3, 20, stochastic=True, render=True)
    assert (quiet.passes, quiet.best) == (drawn.passes, drawn.best) and not quiet.frames
    assert drawn.moments[0][2].shape == (FRAME_SIZE[1], FRAME_SIZE[0], 3)
    strip, gif = render_policy(checkpoint, EXPERIMENTS["full"], PRESET, tmp_path / "out", steps=12, best_of=2)
    assert strip.is_file() and gif.is_file()


def test_inspect_reads_each_skills_terms_at_its_best_step(trained):
    """The terms recorded for a skill are those of the step with its best reward: they combine to that reward. The
    table has one row per skill listing its terms."""
    from repro.experiments.evaluation import load_policy
    from repro.experiments.rendering import _play

    plan, checkpoint = trained
    played = _play(load_policy(plan, checkpoint), plan, 1, 15, stochastic=True, render=False, terms=True)
    assert tuple(played.terms) == skills.SKILL_NAMES
    for skill, terms in played.terms.items():
        combined = skills.combine(skill, {t: np.array([v]) for t, v in terms.items()})[0]
        assert combined == pytest.approx(played.best[skill], abs=1e-6)
    text = inspect_policy(checkpoint, EXPERIMENTS["full"], PRESET, robots=2, steps=10)
    skill_table, pose_table = text.split("\n\n")[1:3]
    rows = [line for line in skill_table.splitlines() if "---" not in line][1:]
    assert [row.split(" | ")[0][2:] for row in rows] == [s.replace("_", " ") for s in skills.SKILL_NAMES]
    assert "pelvis_height" in rows[1] and "/2 |" in rows[1]
    assert played.final_pose in POSE_NAMES and sum(played.poses.values()) == 15 - 15 // 2  # the second half
    poses = [line for line in pose_table.splitlines() if "---" not in line][1:]
    assert {row.split(" | ")[0][2:] for row in poses} <= {p.replace("_", " ") for p in POSE_NAMES}
    assert sum(int(row.split(" | ")[2].split("/")[0]) for row in poses) == 2  # every robot ends in one pose


def test_inspect_records_a_whole_episodes_poses_in_the_checkpoints_own_run(trained, capsys):
    """`repro inspect` of a run's checkpoint writes where each robot was into the run's poses.csv, as the markdown
    says; a part of an episode, or the checkpoint played as another experiment, is not recorded."""
    from repro.cli import main
    from repro.results import load_results

    plan, checkpoint = trained
    poses_file = plan.path / "poses.csv"
    assert main(["inspect", "--checkpoint", str(checkpoint), "--robots", "2", "--steps", "10"]) == 0
    assert "Poses not recorded: 10 steps" in capsys.readouterr().out and not poses_file.exists()
    assert main(["inspect", "--checkpoint", str(checkpoint), "--robots", "2"]) == 0
    out = capsys.readouterr().out
    assert f"Poses recorded in {poses_file}" in out
    poses = load_results(plan.results_dir).poses
    assert set(poses["robot_seed"]) == {0, 1} and set(poses["actions"]) == {"sampled"}
    assert set(poses["checkpoint"]) == {checkpoint.name} and len(poses) == 2 * len(POSE_NAMES)
    halves = poses.groupby("robot_seed")["pose_steps"].sum()
    assert (halves == PRESET.episode_steps - PRESET.episode_steps // 2).all()
    assert poses.groupby("robot_seed")["final"].sum().tolist() == [1, 1]
    for pose in poses.loc[poses["final"], "pose"]:  # the table's "robots ending in it" column says the same
        assert f"| {pose.replace('_', ' ')} | " in out
    recorded = poses_file.read_text()
    assert main(["inspect", "--checkpoint", str(checkpoint), "--robots", "1", "--experiment", "single"]) == 0
    assert "Poses recorded" not in capsys.readouterr().out and poses_file.read_text() == recorded


def test_a_robot_that_stands_still_is_restarted_and_plays_to_the_end_as_in_training(trained):
    """Training's vector env resets a stagnant robot in place and keeps it in the episode window; a played robot
    does the same, so inspect and render see the window episodes.csv's maxima are over (here: still at every step)."""
    from types import SimpleNamespace

    from repro.experiments.evaluation import load_policy
    from repro.experiments.rendering import _play

    plan, checkpoint = trained
    always_still = dataclasses.replace(plan.env, stagnation_steps=1, stagnation_min_fraction=0.0,
                                       stagnation_speed=1e9, stagnation_joint_speed=1e9)  # fmt: skip
    still_plan = SimpleNamespace(env=always_still, reward=plan.reward, passing_scores=plan.passing_scores)
    played = _play(load_policy(plan, checkpoint), still_plan, 1, 12, stochastic=True, render=False, terms=True)
    assert played.restarts == list(range(1, 13))
    assert sum(played.poses.values()) == 12 - 12 // 2  # it played the whole second half, not one step
