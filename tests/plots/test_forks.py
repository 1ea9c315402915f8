"""Forks beside their parent: found by run.json's forked_from, drawn and tabled from the episode they left it."""

from __future__ import annotations

from repro.plots import forks
from repro.plots.figures import main
from repro.results import SKILL_ORDER, RunKey, RunWriter, load_results

ROBOTS = 4


def write_run(root, experiment, preset, episodes, reward, forked_from=None):
    """A run whose robots all reach `reward(episode)` in every skill (passing none)."""
    writer = RunWriter(root, experiment, preset, 0)
    meta = {"status": "running", "num_robots": ROBOTS, "episodes": len(episodes), "config": {},
            "git_commit": None, "versions": {}, "machine": "test", "wall_time": None,
            "steps_per_second": None}  # fmt: skip
    if forked_from:
        meta["forked_from"] = forked_from
    writer.write_run(meta)
    writer.append_episodes([{"episode": e, "robot": r, "skill": s, "max_reward": reward(e), "passed": False,
                             "global_step": 100 * (e + 1), "max_gated": 0.0, "first_pass_step": None}
                            for e in episodes for r in range(ROBOTS) for s in SKILL_ORDER])  # fmt: skip


def test_forks_are_found_labelled_and_tabled_from_where_they_left_the_parent(tmp_path):
    write_run(tmp_path, "full", "cpu", range(4), lambda e: 0.4)
    write_run(tmp_path, "untrained", "cpu", range(2), lambda e: 0.1)
    origin = {"run": "results/full/cpu-seed0", "episode": 2, "git_commit": None}
    write_run(tmp_path, "full", "cpu-episodes4-kl_threshold0.016", range(4), lambda e: 0.4 if e < 2 else 0.8, origin)
    write_run(tmp_path, "full-roll05", "cpu-episodes4", range(3), lambda e: 0.4 if e < 2 else 0.6, origin)
    write_run(tmp_path, "full", "cpu-episodes2", range(2), lambda e: 0.5)  # not a fork: no forked_from
    results = load_results(tmp_path)
    parent = RunKey("full", "cpu", 0)

    found = forks.forks_of(results, parent)
    kl, roll = RunKey("full", "cpu-episodes4-kl_threshold0.016", 0), RunKey("full-roll05", "cpu-episodes4", 0)
    assert found == {kl: 2, roll: 2} and list(found) == [roll, kl]  # in folder-name order
    assert forks.parents_with_forks(results, "cpu") == [parent]
    assert [forks.fork_label(parent, k) for k in found] == ["reward roll05, episodes4", "episodes4-kl_threshold0.016"]

    table = forks.fork_markdown(results, parent).splitlines()
    (kl,) = [line for line in table if "kl_threshold" in line]
    assert kl.startswith("| `episodes4-kl_threshold0.016` | 3-4 | 0.80 0.80 (0% pass at the last)")
    (roll,) = [line for line in table if "roll05" in line]
    assert "| 3-3 | 0.60 (0% pass" in roll  # its own episodes only, not the copied ones
    floor = "Untrained floor at `cpu` (median best reward): roll over 0.10, kneel 0.10, crouch 0.10, crawl 0.10."
    assert table[-1] == floor


def test_figures_draw_the_forks_of_the_drawn_preset(tmp_path):
    results_dir, out = tmp_path / "results", tmp_path / "figures"
    write_run(results_dir, "full", "cpu", range(3), lambda e: 0.4)
    write_run(results_dir, "full", "cpu-episodes3-kl_threshold0.016", range(3), lambda e: 0.4 + 0.1 * e,
              {"run": "results/full/cpu-seed0", "episode": 1, "git_commit": None})  # fmt: skip
    written = main(results_dir, out, preset="cpu", log=lambda message: None)
    assert out / "forks_full_seed0.png" in written and out / "forks_full_seed0.md" in written
    assert "| 2-3 | 0.50 0.60" in (out / "forks_full_seed0.md").read_text()
