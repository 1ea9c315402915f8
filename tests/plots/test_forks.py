"""Forks beside their parent: found by run.json's forked_from, drawn and tabled from the episode they left it."""

from __future__ import annotations

from results_fixture import write_level_run

from repro.plots import forks
from repro.plots.figures import main
from repro.results import RunKey, load_results


def test_forks_are_found_labelled_and_tabled_from_where_they_left_the_parent(tmp_path):
    write_level_run(tmp_path, "full", "cpu", range(4), lambda e: 0.4)
    write_level_run(tmp_path, "untrained", "cpu", range(2), lambda e: 0.1)
    origin = {"run": "results/full/cpu-seed0", "episode": 2, "git_commit": None}
    write_level_run(tmp_path, "full", "cpu-episodes4-kl_threshold0.016", range(4), lambda e: 0.4 if e < 2 else 0.8,
                    forked_from=origin)
    write_level_run(tmp_path, "full-roll05", "cpu-episodes4", range(3), lambda e: 0.4 if e < 2 else 0.6,
                    forked_from=origin)
    write_level_run(tmp_path, "full", "cpu-episodes2", range(2), lambda e: 0.5)  # not a fork: no forked_from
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
    write_level_run(results_dir, "full", "cpu", range(3), lambda e: 0.4)
    origin = {"run": "results/full/cpu-seed0", "episode": 1, "git_commit": None}
    write_level_run(results_dir, "full", "cpu-episodes3-kl_threshold0.016", range(3), lambda e: 0.4 + 0.1 * e,
                    forked_from=origin)
    written = main(results_dir, out, preset="cpu", log=lambda message: None)
    assert out / "forks_full_seed0.png" in written and out / "forks_full_seed0.md" in written
    assert "| 2-3 | 0.50 0.60" in (out / "forks_full_seed0.md").read_text()
