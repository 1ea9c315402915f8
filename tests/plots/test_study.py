"""The learning-study figure and table: variants of a base preset, each beside the right untrained floor."""

from __future__ import annotations

import numpy as np
import pytest
from results_fixture import fake_run

from repro.plots import study
from repro.results import ResultsError, RunWriter, load_results

BASE = "cpu-episodes2"
OTHER_ROBOT = f"{BASE}-icub-v2_7"
MORE_ROBOTS = f"{BASE}-num_robots8"
STARTING = f"{BASE}-learning_rate0.01"  # a variant whose run has not finished its first episode
VARIANTS = {BASE: 0.3, f"{BASE}-sigma_init-1.0": 0.6, f"{BASE}-learning_rate0.001": 0.4, OTHER_ROBOT: 0.2,
            f"{OTHER_ROBOT}-learning_rate0.001": 0.5, MORE_ROBOTS: 0.3}  # fmt: skip
EPISODES = 3


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    rng = np.random.default_rng(5)
    for preset in VARIANTS:
        for seed in (0, 1):
            fake_run(RunWriter(root, "full", preset, seed), rng, EPISODES, robots=8 if preset == MORE_ROBOTS else 4,
                     epochs=3)  # fmt: skip
    # floors: the base's, and the sigma variant's own (it changes the initial policy's sampling); not the lr one
    for preset in (BASE, f"{BASE}-sigma_init-1.0", OTHER_ROBOT):
        fake_run(RunWriter(root, "untrained", preset, 0), rng, EPISODES, robots=4, epochs=3)
    fake_run(RunWriter(root, "full", "cpu-episodes4", 0), rng, EPISODES, robots=4, epochs=3)  # not a variant
    RunWriter(root, "full", STARTING, 0).write_run(
        {"status": "running", "num_robots": 4, "config": {}, "git_commit": None, "versions": {}, "machine": "test",
         "wall_time": None, "steps_per_second": None}
    )  # fmt: skip  # no episode yet
    return load_results(root)


def test_variants_and_their_floors(results):
    """The base comes first, then its variants; a variant without its own untrained run uses the floor of the preset
    it varies (another robot's for that robot's variants); a preset that only shares the prefix's letters is not a
    variant."""
    assert study.study_variants(results, BASE) == [BASE, *sorted(set(VARIANTS) - {BASE} | {STARTING})]
    assert study.floor_preset(results, f"{BASE}-sigma_init-1.0", BASE) == f"{BASE}-sigma_init-1.0"
    assert study.floor_preset(results, f"{BASE}-learning_rate0.001", BASE) == BASE
    assert study.floor_preset(results, f"{OTHER_ROBOT}-learning_rate0.001", BASE) == OTHER_ROBOT  # its own robot's
    with pytest.raises(ResultsError, match="no 'full' runs at preset 'cpu-nothing'"):
        study.study_variants(results, "cpu-nothing")


def test_rows_pool_seeds_and_match_the_episode_rows(results):
    """Each row's median is the median over both seeds' robots, and its floor is the floor run's same episode."""
    rows = study.study_rows(results, BASE)
    assert set(rows["variant"]) == set(VARIANTS) and set(rows["seeds"]) == {"0,1"}  # not STARTING: no episode yet
    episodes = results.episodes
    pick = rows.loc[(rows["variant"] == BASE) & (rows["skill"] == "kneel") & (rows["episode"] == 1)].iloc[0]
    trained = episodes.query("experiment == 'full' and preset == @BASE and skill == 'kneel' and episode == 1")
    floor = episodes.query("experiment == 'untrained' and preset == @BASE and skill == 'kneel' and episode == 1")
    assert pick["robots"] == 8 and pick["median"] == pytest.approx(trained["max_reward"].median())
    assert pick["passing"] == pytest.approx(trained["passed"].mean())
    assert pick["floor_median"] == pytest.approx(floor["max_reward"].median())


def test_variants_line_up_at_equal_robot_steps(results):
    """A variant with twice the robots reaches, in each episode, the robot-steps of the base's episode twice as far:
    the figure's x is the robot-steps, so the two are compared at equal experience."""
    rows = study.study_rows(results, BASE).query("skill == 'roll_over'")
    steps = {v: part.sort_values("episode")["robot_steps"].tolist() for v, part in rows.groupby("variant")}
    assert steps[BASE] == [12, 24, 36] and steps[MORE_ROBOTS] == [24, 48, 72]  # 3 epochs x 4 or 8 robots each
    axes = study.study_figure(results, BASE).axes
    curve = next(line for line in axes[0].get_lines() if line.get_gid() == f"study:{MORE_ROBOTS}")
    assert list(curve.get_xdata()) == pytest.approx([0.024, 0.048, 0.072])


def test_figure_and_table_draw_every_variant(results):
    """The figure has a curve and a floor per variant on each skill's panel; the table a row per variant and
    episode, naming the floor it used."""
    fig = study.study_figure(results, BASE)
    for ax in fig.axes:
        gids = {line.get_gid() for line in ax.get_lines()}
        assert {f"study:{v}" for v in VARIANTS} | {f"floor:{v}" for v in VARIANTS} <= gids
    table = study.study_markdown(results, BASE)
    rows = [line for line in table.splitlines() if line.startswith(f"| {BASE}")]
    assert len(rows) == len(VARIANTS) * EPISODES
    assert f"| {BASE}-learning_rate0.001 | 0,1 ({BASE}, 0) | 1 | 12 |" in table  # 3 epochs x 4 robots


def test_cli_draws_the_study_and_names_a_missing_base(results, tmp_path, capsys):
    """`repro figures --study BASE` writes the figure and the table, which a default `--prune` pass keeps; an
    unknown base is one clear error line."""
    from repro.cli import main

    assert main(["figures", "--results", str(results.root), "--out", str(tmp_path), "--study", BASE]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"study_{BASE}.md", f"study_{BASE}.png"]
    assert main(["figures", "--results", str(results.root), "--out", str(tmp_path), "--prune"]) == 0
    assert (tmp_path / f"study_{BASE}.md").is_file()  # drawn on request: the default pass neither redraws nor prunes it
    assert main(["figures", "--results", str(results.root), "--out", str(tmp_path), "--study", "cpu-x"]) == 1
    assert "no 'full' runs at preset 'cpu-x' or a variant of it" in capsys.readouterr().err


def test_default_figures_prefer_the_preset_itself_over_its_variants(tmp_path):
    """`repro figures` without --preset draws a preset before its renamed variants, whatever their row counts."""
    from repro.plots import drawable_preset

    rng = np.random.default_rng(1)
    fake_run(RunWriter(tmp_path, "full", BASE, 0), rng, EPISODES, robots=4, epochs=3)
    assert drawable_preset(load_results(tmp_path)) == BASE
    fake_run(RunWriter(tmp_path, "full", "cpu", 0), rng, 1, robots=2, epochs=3)  # far fewer rows
    assert drawable_preset(load_results(tmp_path)) == "cpu"
