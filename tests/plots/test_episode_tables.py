"""Per-run episode tables: each episode's median best reward and robots passing, with the floor as the last row."""

from __future__ import annotations

from results_fixture import write_level_run

from repro.plots.episodes import episode_table_markdown
from repro.plots.figures import main, skill_acquisition_markdown
from repro.results import SKILL_ORDER, RunKey, load_results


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
