"""Per-run episode tables: each episode's median best reward and robots passing, with the floor as the last row."""

from __future__ import annotations

import pytest
from results_fixture import write_level_run
from test_figures import lines_by_gid

from repro.plots.drawing import categorical
from repro.plots.episodes import episode_table_markdown
from repro.plots.figures import (
    against_full_figure,
    before_after_figure,
    before_after_markdown,
    campaign_presets,
    campaigns_markdown,
    figure_jobs,
    main,
    skill_acquisition_markdown,
    training_figure,
)
from repro.results import SKILL_ORDER, ResultsError, RunKey, load_results


def write_run(root, experiment, episodes, reward, passing_robots=0, seed=0):
    """4 robots at `reward(episode)` + 0, 0.02, 0.04, 0.06 in every skill, at preset cpu."""
    write_level_run(root, experiment, "cpu", episodes, reward, seed=seed, spread=0.02, passing_robots=passing_robots)


def test_a_run_is_tabled_per_episode_counted_from_one_with_its_floor_last(tmp_path):
    write_run(tmp_path, "sum", range(3), lambda e: 0.2 * e, passing_robots=1)
    write_run(tmp_path, "untrained", range(2), lambda e: 0.1, seed=0)
    write_run(tmp_path, "untrained", range(2), lambda e: 0.1, seed=1)
    lines = episode_table_markdown(load_results(tmp_path), RunKey("sum", "cpu", 0)).splitlines()
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| episode")]
    # Median of 4 robots at reward + 0, 0.02, 0.04, 0.06 is reward + 0.03; 1 of 4 passes roll-over only.
    assert rows[0] == "| 1 | 0.03 (25%) | 0.03 | 0.03 | 0.03 | 0.03 | 0.03 |"
    assert rows[2].startswith("| 3 | 0.43 (25%) | 0.43 | ")
    assert rows[-1] == "| untrained (seeds 0, 1) | " + " | ".join(["0.13 (0%)"] * len(SKILL_ORDER)) + " |"
    assert len(rows) == 4 and "preset cpu, 4 robots" in lines[2]


def test_figures_write_a_table_for_training_runs_but_not_floors_or_deployments(tmp_path):
    results_dir, out = tmp_path / "results", tmp_path / "figures"
    write_run(results_dir, "full", range(2), lambda e: 0.3)
    write_run(results_dir, "untrained", range(2), lambda e: 0.1)
    write_run(results_dir, "deploy-full", range(1), lambda e: 0.3)
    written = main(results_dir, out, preset="cpu", log=lambda message: None)
    assert [p.name for p in written if p.name.startswith("episodes_")] == ["episodes_full_seed0.md"]
    assert "| 2 | 0.33 | " in (out / "episodes_full_seed0.md").read_text()


def test_skill_acquisition_shows_each_seed_beside_the_pool(tmp_path):
    """Seed 1's 4 robots pass roll-over from the first episode, seed 0's never: pooled, half the 8 robots pass
    (episode 1); each seed alone reads never and 1. Where the seeds agree with the pool, no brackets."""
    write_run(tmp_path, "tree", range(2), lambda e: 0.5, seed=0)
    write_run(tmp_path, "tree", range(2), lambda e: 0.5, passing_robots=4, seed=1)
    write_run(tmp_path, "full", range(2), lambda e: 0.5, passing_robots=4)
    rows = {line.split(" | ")[0]: line for line in skill_acquisition_markdown(load_results(tmp_path)).splitlines()}
    assert rows["| roll over"] == "| roll over | 2 | 1 | 1 [never, 1] |"
    assert rows["| kneel"] == "| kneel | 4 | never | never |"


def test_an_own_experiment_is_drawn_against_full_at_their_common_seeds(tmp_path):
    """A custom graph's run (seed 1) is drawn against full's seed 1 alone, not full's seeds pooled, and has its
    column in the acquisition table; with no seed in common there is no figure, and `repro figures` says why."""
    same, other = tmp_path / "same", tmp_path / "other"
    write_run(same, "full", range(2), lambda e: 0.1, seed=0)
    write_run(same, "full", range(2), lambda e: 0.3, seed=1)
    write_run(same, "full-mine", range(1), lambda e: 0.6, seed=1)
    fig = against_full_figure(load_results(same), "full-mine")
    for ax in fig.axes[: len(SKILL_ORDER)]:
        lines = lines_by_gid(ax)
        assert list(lines["full"][1]) == pytest.approx([0.33, 0.33])  # median of 4 robots at 0.3 + 0, .02, .04, .06
        assert list(lines["full-mine"][1]) == pytest.approx([0.63])
    assert "full-mine against full" in fig.get_suptitle() and "seed(s) 1 of both" in fig.get_suptitle()
    written = main(same, tmp_path / "figures", preset="cpu", log=lambda message: None)
    assert tmp_path / "figures" / "against_full_full-mine.png" in written
    header = (tmp_path / "figures" / "skill_acquisition.md").read_text().splitlines()[4]
    assert header == "| skill | paper (full) | full | full-mine |"  # the user's experiment after the registry's
    write_run(other, "full", range(1), lambda e: 0.3, seed=0)
    write_run(other, "full-mine", range(1), lambda e: 0.6, seed=1)
    with pytest.raises(ResultsError, match="no seed in common"):
        against_full_figure(load_results(other), "full-mine")
    logged = []
    main(other, tmp_path / "figures_other", preset="cpu", log=logged.append)
    assert any(line.startswith("skipped against_full_full-mine.png: ") for line in logged)


def test_a_run_on_other_rewards_and_preset_is_drawn_before_and_after_against_full(tmp_path):
    """`full-rewards_v2` at `cpu-physicsv2` is drawn against `full` at `cpu`, each beside its own floor, as
    fractions of robots passing (seeds pooled and each seed); a pass at the drawn preset alone makes no figure."""
    write_run(tmp_path, "full", range(2), lambda e: 0.5, passing_robots=1, seed=0)
    write_run(tmp_path, "full", range(2), lambda e: 0.5, passing_robots=3, seed=1)
    write_run(tmp_path, "untrained", range(1), lambda e: 0.1)
    write_level_run(tmp_path, "full-rewards_v2", "cpu-physicsv2", range(3), lambda e: 0.9, passing_robots=4)
    write_level_run(tmp_path, "untrained-rewards_v2", "cpu-physicsv2", range(1), lambda e: 0.1, passing_robots=2)
    write_level_run(tmp_path, "full-mine-rewards_v2", "cpu-physicsv2", range(1), lambda e: 0.9)  # own graph on v2
    fig = before_after_figure(load_results(tmp_path), ("full", "cpu"), ("full-rewards_v2", "cpu-physicsv2"))
    roll_over = fig.axes[0]
    pooled = {line.get_gid(): list(line.get_ydata()) for line in roll_over.lines}
    assert pooled["full (cpu)"] == [0.5, 0.5]  # 1 + 3 of 8 robots
    assert pooled["full-rewards_v2 (cpu-physicsv2)"] == [1.0, 1.0, 1.0]
    assert pooled["floor:full (cpu)"] == [0.0, 0.0] and pooled["floor:full-rewards_v2 (cpu-physicsv2)"] == [0.5, 0.5]
    seeds = sorted(list(line.get_ydata()) for line in roll_over.lines if line.get_gid() == "seed:full (cpu)")
    assert seeds == [[0.25, 0.25], [0.75, 0.75]]
    assert "preset cpu-physicsv2" in fig.get_suptitle() and "own rewards" in fig.get_suptitle()
    table = before_after_markdown(load_results(tmp_path), ("full", "cpu"), ("full-rewards_v2", "cpu-physicsv2"))
    rows = {line.split(" | ")[0]: line for line in table.splitlines()}
    assert rows["| skill"] == ("| skill | paper (full) | full (cpu) | untrained (cpu) | full-rewards_v2 "
                               "(cpu-physicsv2) | untrained-rewards_v2 (cpu-physicsv2) |")  # fmt: skip
    assert rows["| roll over"] == "| roll over | 2 | 1 [never, 1] | never | 1 | 1 |"  # half of 8; seed 1's 3 of 4
    assert rows["| kneel"] == "| kneel | 4 | never | never | never | never |"
    assert rows["| episodes recorded"] == "| episodes recorded | 53 | 2 | 1 | 3 | 1 |"
    assert rows["| robots"] == "| robots | not stated | 8 robots (2 seeds) | 4 robots | 4 robots | 4 robots |"
    results = categorical(load_results(tmp_path))
    names = {job.name for job in figure_jobs(results, "cpu")}
    assert {"before_after_full-rewards_v2_cpu-physicsv2.png", "before_after_full-rewards_v2_cpu-physicsv2.md",
            "before_after_full-mine-rewards_v2_cpu-physicsv2.png"} <= names
    write_level_run(tmp_path, "full", "cpu-episodes2", range(1), lambda e: 0.5)  # a study at cpu
    study = {job.name for job in figure_jobs(categorical(load_results(tmp_path)), "cpu-episodes2")}
    assert not any(name.startswith("before_after") for name in study), study  # drawn in the campaign's pass alone
    with pytest.raises(ResultsError, match="no complete episode of 'full' at preset 'cpu-physicsv2'"):
        before_after_figure(results, ("full", "cpu-physicsv2"), ("full-rewards_v2", "cpu-physicsv2"))


def test_runs_on_other_rewards_are_drawn_under_their_registry_names_with_the_version_in_the_titles(tmp_path):
    """`repro figures --rewards v2` draws `full-rewards_v2` as `full` beside `untrained-rewards_v2` as its floor,
    leaves the runs on other rewards out, and names the version; a version with no runs is refused, naming those
    there are."""
    v2 = {"experiment": {"reward": {"name": "graph", "rewards": "v2"}}}
    write_run(tmp_path, "full", range(2), lambda e: 0.1)
    write_level_run(tmp_path, "full-rewards_v2", "cpu", range(2), lambda e: 0.9, passing_robots=4, config=v2)
    write_level_run(tmp_path, "untrained-rewards_v2", "cpu", range(1), lambda e: 0.1, config=v2)
    out = tmp_path / "figures"
    written = {p.name for p in main(tmp_path, out, preset="cpu", log=lambda message: None, rewards="v2")}
    assert {"training_full.png", "skill_acquisition.md"} <= written and "training_full-rewards_v2.png" not in written
    table = (out / "skill_acquisition.md").read_text()
    assert "| skill | paper (full) | full | untrained |" in table and "rewards v2" in table
    assert "| roll over | 2 | 1 | never |" in table  # the v2 run's 4 robots; the v1 full (never) is left out
    assert "rewards v2" in (out / "README.md").read_text()
    with pytest.raises(ResultsError, match=r"no runs on rewards 'v3'; versions with runs: \['v1', 'v2'\]"):
        main(tmp_path, tmp_path / "other", preset="cpu", log=lambda message: None, rewards="v3")


@pytest.mark.parametrize("draw", ["before_after", "training", "against_full"])
def test_a_title_stays_inside_the_figure_for_a_long_experiment_name(tmp_path, draw):
    """An own graph's long name wraps the title's lines (`Margins.apply`): drawn, the title lies inside the figure's
    width and above its panels, in each kind of figure that names the experiment."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    long_name = "full-graph_a_long_name_for_a_reward_graph_of_the_users_own_that_runs_on-rewards_v2"
    write_run(tmp_path, "full", range(1), lambda e: 0.5)
    write_level_run(tmp_path, long_name, "cpu-physicsv2" if draw == "before_after" else "cpu", range(1),
                    lambda e: 0.9)  # fmt: skip
    results = load_results(tmp_path)
    fig = {"before_after": lambda: before_after_figure(results, ("full", "cpu"), (long_name, "cpu-physicsv2")),
           "training": lambda: training_figure(results.select(preset="cpu"), long_name),
           "against_full": lambda: against_full_figure(results.select(preset="cpu"), long_name)}[draw]()  # fmt: skip
    renderer = FigureCanvasAgg(fig).get_renderer()
    title = fig._suptitle.get_window_extent(renderer)
    panels_top = max(ax.get_tightbbox(renderer).y1 for ax in fig.axes if ax.get_visible())
    assert 0 <= title.x0 and title.x1 <= fig.bbox.width, (title.x0, title.x1, fig.bbox.width)
    assert panels_top <= title.y0 and title.y1 <= fig.bbox.height, (panels_top, title.y0, title.y1, fig.bbox.height)


def test_full_in_each_campaign_is_tabled_side_by_side_with_the_scale_point_on_its_campaigns_floor(tmp_path):
    """The first campaign (`cpu`), the second (`cpu-physicsv2`) and its 128-robot point, in that order; a study's
    variant (`--episodes`, `--set`) is not a campaign; the scale point's floor is its campaign's, tabled once."""
    write_run(tmp_path, "full", range(2), lambda e: 0.5, passing_robots=1, seed=0)
    write_run(tmp_path, "untrained", range(1), lambda e: 0.1)
    write_level_run(tmp_path, "full", "cpu-physicsv2-robots128", range(3), lambda e: 0.5, robots=8,
                    passing_robots=8)  # fmt: skip
    write_level_run(tmp_path, "full", "cpu-physicsv2", range(2), lambda e: 0.5, passing_robots=2)
    write_level_run(tmp_path, "untrained", "cpu-physicsv2", range(1), lambda e: 0.1)
    for study in ("cpu-episodes2", "cpu-physicsv2-learning_rate0.001", "cpu-physicsv2-robots128-episodes2"):
        write_level_run(tmp_path, "full", study, range(1), lambda e: 0.5)
    write_level_run(tmp_path, "full", "cpu-physicsv3", range(0), lambda e: 0.5)  # no complete episode yet
    results = categorical(load_results(tmp_path))

    presets = campaign_presets(results, "cpu")
    assert presets == ["cpu", "cpu-physicsv2", "cpu-physicsv2-robots128"]
    rows = {line.split(" | ")[0]: line for line in campaigns_markdown(results, presets).splitlines()}
    assert rows["| skill"] == ("| skill | paper (full) | full (cpu) | untrained (cpu) | full (cpu-physicsv2) | "
                               "untrained (cpu-physicsv2) | full (cpu-physicsv2-robots128) |")  # fmt: skip
    assert rows["| roll over"] == "| roll over | 2 | never | never | 1 | never | 1 |"  # 1 of 4; 2 of 4; 8 of 8
    assert rows["| episodes recorded"] == "| episodes recorded | 53 | 2 | 1 | 2 | 1 | 3 |"
    assert rows["| robots"] == "| robots | not stated | 4 robots | 4 robots | 4 robots | 4 robots | 8 robots |"
    assert rows["| robot-steps per episode, one seed"].endswith("| 100 | 100 | 100 | 100 | 100 |")
    jobs = {job.name: job for job in figure_jobs(results, "cpu")}
    assert {(k.experiment, k.preset) for k in jobs["campaigns.md"].runs} == {
        ("full", "cpu"), ("untrained", "cpu"), ("full", "cpu-physicsv2"), ("untrained", "cpu-physicsv2"),
        ("full", "cpu-physicsv2-robots128")}  # fmt: skip
    assert "campaigns.md" not in {job.name for job in figure_jobs(results.select(preset="cpu"), "cpu")}  # one alone
    assert "campaigns.md" in {job.name for job in figure_jobs(results, "cpu-physicsv2-robots128")}
    assert "campaigns.md" not in {job.name for job in figure_jobs(results, "cpu-episodes2")}  # a study's pass
