"""The untrained floor, gated and pass-fraction panels, the success table, diagnostics figures, the deploy-full
denominator and old (legacy) episodes.csv files, drawn from the fixture results."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
from results_fixture import fake_run
from test_figures import assert_curves, floor_by_skill, lines_by_gid, quartiles_by_episode, raw

from repro.experiments.registry import EXPERIMENTS
from repro.plots import EXPERIMENT_COLOURS, figures, floor_experiment
from repro.results import LEGACY_EPISODE_COLUMNS, SKILL_ORDER, Results, RunWriter, load_results


@pytest.fixture(scope="module")
def results(results_dir):
    return load_results(results_dir)


def gated_quartiles(episodes: pd.DataFrame) -> pd.DataFrame:
    return quartiles_by_episode(episodes.drop(columns="max_reward").rename(columns={"max_gated": "max_reward"}))


def test_gated_and_pass_panels_with_their_floors(results_dir, results):
    """(e) draws the gated maxima's quartiles, (f) the share of robots passing; (b), (e) and (f) carry the
    untrained floor of their own quantity."""
    fig = figures.training_figure(results, "full")
    ax_b, ax_e, ax_f = fig.axes[1], fig.axes[4], fig.axes[5]
    episodes, untrained = raw(results_dir, "full", "episodes.csv"), raw(results_dir, "untrained", "episodes.csv")
    assert_curves(ax_e, {s: gated_quartiles(episodes[episodes["skill"] == s]) for s in SKILL_ORDER}, "episode")
    gated_floor = untrained.groupby("skill")["max_gated"].median()
    assert floor_by_skill(ax_e) == pytest.approx({s: gated_floor[s] for s in SKILL_ORDER})
    share = episodes.groupby(["skill", "episode"])["passed"].mean()
    lines = lines_by_gid(ax_f)
    for skill in SKILL_ORDER:
        np.testing.assert_array_equal(lines[skill][0], np.arange(len(share[skill])) + 1)  # counted from 1
        np.testing.assert_allclose(lines[skill][1], share[skill].to_numpy())
    pass_floor = untrained.groupby("skill")["passed"].mean()
    assert floor_by_skill(ax_f) == pytest.approx({s: pass_floor[s] for s in SKILL_ORDER})
    epoch_floor = raw(results_dir, "untrained", "epochs.csv").groupby("skill")["median"].median()
    assert floor_by_skill(ax_b) == pytest.approx({s: epoch_floor[s] for s in SKILL_ORDER})
    assert "dashed: untrained median (floor)" in fig.get_suptitle()
    labels = fig.legends[0].get_texts()
    assert [t.get_text() for t in labels][-1] == figures.FLOOR_LABEL.format(floor="untrained")


def test_no_floor_without_an_untrained_run_or_for_itself(results):
    """The untrained experiment's own figure has no floor; at a preset without it the title says so."""
    own = figures.training_figure(results, "untrained")
    assert not any(floor_by_skill(ax) for ax in own.axes)
    runs = {k: v for k, v in results.runs.items() if k.experiment != "untrained"}
    keep = results.episodes["experiment"] != "untrained"
    without = Results(results.episodes.loc[keep], results.epochs.loc[results.epochs["experiment"] != "untrained"],
                      runs, results.root)  # fmt: skip
    fig = figures.training_figure(without, "full")
    assert not any(floor_by_skill(ax) for ax in fig.axes)
    assert "no untrained floor at this preset" in fig.get_suptitle()
    assert "No `untrained` run" in figures.skill_acquisition_markdown(without)


def test_each_training_experiment_has_the_floor_of_its_environment():
    """no-clamp's floor is untrained-no-clamp (played without the clamp too); every other training experiment's,
    and a user's own experiment's, is untrained; an untrained control has none. Every experiment has a colour."""
    floors = {e.name: floor_experiment(e.name) for e in EXPERIMENTS.training}
    assert floors.pop("no-clamp") == "untrained-no-clamp"
    assert floors.pop("untrained") is None and floors.pop("untrained-no-clamp") is None
    assert set(floors.values()) == {"untrained"} and floor_experiment("full-mygraph") == "untrained"
    assert set(EXPERIMENTS) <= set(EXPERIMENT_COLOURS)
    # on other skill rewards the floor is the control on those rewards, never the first campaign's
    assert floor_experiment("full-rewards_v2") == "untrained-rewards_v2"
    assert floor_experiment("no-clamp-rewards_v2") == "untrained-no-clamp-rewards_v2"
    assert floor_experiment("untrained-rewards_v2") is None


def test_no_clamp_figure_draws_the_unclamped_floor(tmp_path):
    """With both untrained controls at the preset, no-clamp's figure draws untrained-no-clamp's median and names it,
    full's draws untrained's; without untrained-no-clamp, no-clamp's title says that floor is missing."""
    rng = np.random.default_rng(5)
    for name in ("full", "no-clamp", "untrained", "untrained-no-clamp"):
        fake_run(RunWriter(tmp_path, name, "smoke", 0), rng, episodes=2, robots=5, epochs=3)
    results = load_results(tmp_path)
    for name, floor in (("no-clamp", "untrained-no-clamp"), ("full", "untrained")):
        fig = figures.training_figure(results, name)
        levels = raw(tmp_path, floor, "episodes.csv").groupby("skill")["max_reward"].median()
        assert floor_by_skill(fig.axes[0]) == pytest.approx({s: levels[s] for s in SKILL_ORDER})
        assert f"dashed: {floor} median (floor)" in fig.get_suptitle()
        assert [t.get_text() for t in fig.legends[0].get_texts()][-1] == f"{floor} median (floor)"
    keep = results.episodes["experiment"] != "untrained-no-clamp"
    runs = {k: v for k, v in results.runs.items() if k.experiment != "untrained-no-clamp"}
    without = Results(results.episodes.loc[keep], results.epochs.loc[results.epochs["experiment"] !=
                      "untrained-no-clamp"], runs, results.root)  # fmt: skip
    fig = figures.training_figure(without, "no-clamp")
    assert not any(floor_by_skill(ax) for ax in fig.axes)
    assert "no untrained-no-clamp floor at this preset" in fig.get_suptitle()


def table(text: str) -> dict[str, list[str]]:
    rows = [line.strip("|").split("|") for line in text.splitlines() if line.startswith("| ")]
    return {r[0].strip(): [c.strip() for c in r[1:]] for r in rows}


def test_success_table_matches_the_last_episodes(results_dir, results):
    """Each cell is the share of robots passing in the last episode and the median first pass step of those."""
    body = table(figures.success_markdown(results))
    names = body["skill"]
    assert names == ["full", "single", "linear", "no-cpg", "untrained", "deploy-full", "deploy-no-cpg",
                     "deploy-no-clamp"]  # fmt: skip
    for column, name in enumerate(names):
        episodes = raw(results_dir, name, "episodes.csv")
        last = episodes[episodes["episode"] == episodes["episode"].max()]
        for skill in SKILL_ORDER:
            rows = last[last["skill"] == skill]
            passed = int(rows["passed"].sum())
            want = f"{passed / len(rows):.0%} ({passed}/{len(rows)})"
            if passed:
                want += f", {rows.loc[rows['passed'], 'first_pass_step'].median():.0f} steps"  # no control rate
            assert body[skill.replace("_", " ")][column] == want


def test_success_table_gives_seconds_from_the_runs_control_rate(results_dir, tmp_path):
    """With simulation settings in run.json, the median time is also given in seconds."""
    folder = tmp_path / "results"
    shutil.copytree(results_dir, folder)
    for run in folder.glob("*/smoke-seed0/run.json"):
        run.write_text(run.read_text().replace('"fixture": true', '"simulation": {"physics_dt": 0.005, "substeps": 2}'))
    body = table(figures.success_markdown(load_results(folder)))
    checked = 0
    for column, name in enumerate(body["skill"]):
        episodes = raw(results_dir, name, "episodes.csv")
        last = episodes[episodes["episode"] == episodes["episode"].max()]
        for skill in SKILL_ORDER:
            rows = last[(last["skill"] == skill) & last["passed"]]
            if len(rows):
                steps = rows["first_pass_step"].median()
                assert body[skill.replace("_", " ")][column].endswith(f"{steps:.0f} steps ({steps * 0.01:.1f} s)")
                checked += 1
    assert checked > 3


def test_diagnostics_figure_draws_every_column(results_dir, results):
    """Each diagnostics panel plots its diagnostics.csv column against the update number."""
    fig = figures.diagnostics_figure(results, "full", 0)
    rows = raw(results_dir, "full", "diagnostics.csv")
    drawn = {}
    for ax in fig.axes:
        drawn |= lines_by_gid(ax)
    columns = ("lr_start", "lr_end", "kl", "action_std", "entropy", "value_loss", "clip_fraction")
    assert set(columns) <= set(drawn)
    for column in columns:
        np.testing.assert_array_equal(drawn[column][0], rows["update"])
        np.testing.assert_allclose(drawn[column][1], rows[column])
    assert "full, seed 0" in fig.get_suptitle()
    with pytest.raises(figures.ResultsError, match="no diagnostics rows"):
        figures.diagnostics_figure(results, "deploy-full", 0)


def test_deployment_ratios_fall_back_to_the_last_training_episode(results_dir, results):
    """Without deploy-full the ratios use full's last training episode and the title says so."""
    keep = {k: v for k, v in results.runs.items() if k.experiment != "deploy-full"}
    episodes = results.episodes.loc[results.episodes["experiment"] != "deploy-full"]
    without = Results(episodes, results.epochs.loc[results.epochs["experiment"] != "deploy-full"], keep, results.root)
    bottom = figures.deployment_figure(without).axes[4]
    assert "full's last training episode" in bottom.get_title()
    full = raw(results_dir, "full", "episodes.csv")
    reference = full[full["episode"] == full["episode"].max()]
    deployed = raw(results_dir, "deploy-no-cpg", "episodes.csv")
    bars = [p for p in bottom.patches if p.get_gid() == "deploy-no-cpg"]
    want = np.median(deployed[deployed["skill"] == "kneel"]["max_reward"]) / np.median(
        reference[reference["skill"] == "kneel"]["max_reward"]
    )
    assert bars[SKILL_ORDER.index("kneel")].get_height() == pytest.approx(want)


def test_old_episodes_files_draw_and_say_they_are_stale(results_dir, tmp_path):
    """An episodes.csv without the gated columns still draws; its gated panel and pass times say why they are empty."""
    folder = tmp_path / "results"
    shutil.copytree(results_dir / "full", folder / "full")
    path = folder / "full" / "smoke-seed0" / "episodes.csv"
    pd.read_csv(path).loc[:, list(LEGACY_EPISODE_COLUMNS)].to_csv(path, index=False)
    loaded = load_results(folder)
    fig = figures.training_figure(loaded, "full")
    assert not lines_by_gid(fig.axes[4]) and "predates gated rewards" in fig.axes[4].texts[0].get_text()
    assert lines_by_gid(fig.axes[0]) and "old episodes.csv" in fig.get_suptitle()
    assert "time n/a (old file)" in figures.success_markdown(loaded)
    messages = []
    figures.main(folder, tmp_path / "figures", log=messages.append)
    assert any("old episodes.csv" in m and "full/smoke-seed0" in m for m in messages)
