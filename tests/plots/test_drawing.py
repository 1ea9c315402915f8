"""A pass of `repro figures` draws only what changed, says what it skipped, draws the same over two processes,
lays figures out as constrained layout did, and writes the gallery."""

from __future__ import annotations

import json
import re
import shutil

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from repro.plots import figures
from repro.plots.drawing import GALLERY_FILE, PAD, Margins, RunIndex, categorical
from repro.results import RunKey, load_results


@pytest.fixture
def copied(results_dir, tmp_path):
    """A copy of the fixture results that a test may change."""
    folder = tmp_path / "results"
    shutil.copytree(results_dir, folder)
    return folder


@pytest.fixture
def drawn(monkeypatch):
    """Passes that record what they are asked to draw and write a stand-in file for it (the drawing itself is tested
    elsewhere): the names, pass by pass."""
    passes = []

    def draw(jobs, results, out_dir, workers=1):
        passes.append([job.name for job in jobs])
        for job in jobs:
            (out_dir / job.name).write_text(f"drawn {len(passes)}")
        return [None] * len(jobs)

    monkeypatch.setattr(figures, "draw_jobs", draw)
    return passes


def test_a_second_pass_draws_nothing_and_a_change_redraws_only_what_reads_it(copied, tmp_path, drawn):
    """Unchanged inputs: nothing is drawn (and the pass says so); one run's files changed: only the outputs that read
    that run are drawn again, the others are named as not redrawn; --force draws everything."""
    out = tmp_path / "figures"
    first = figures.main(copied, out, log=lambda m: None)
    messages = []
    again = figures.main(copied, out, log=messages.append)
    assert sorted(again) == sorted(first) and len(drawn) == 1
    assert any("nothing changed since the last pass" in m and "--force" in m for m in messages)

    meta = copied / "single" / "smoke-seed0" / "run.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "machine": "another"}))
    messages = []
    figures.main(copied, out, log=messages.append)
    redrawn = set(drawn[-1])
    assert {"training_single.png", "diagnostics_single_seed0.png", "ablation_structures.png", "claims.md",
            "episodes_single_seed0.md"} <= redrawn  # fmt: skip
    assert not redrawn & {"training_full.png", "diagnostics_full_seed0.png", "deployment.png", "episodes_full_seed0.md",
                          "structure_graph.png"}  # fmt: skip
    skipped = next(m for m in messages if m.startswith("not redrawn, their inputs unchanged"))
    assert "training_full.png" in skipped and "training_single.png" not in skipped

    figures.main(copied, out, log=lambda m: None, force=True)
    assert set(drawn[-1]) == set(drawn[0])
    (out / "training_full.png").unlink()  # a missing file is drawn again, whatever the manifest says
    figures.main(copied, out, log=lambda m: None)
    assert drawn[-1] == ["training_full.png"]


def test_a_changed_drawing_code_redraws(copied, tmp_path, monkeypatch, drawn):
    """The drawing code is an input: with another code digest every output is drawn again."""
    out = tmp_path / "figures"
    figures.main(copied, out, log=lambda m: None)
    monkeypatch.setattr(figures, "code_digest", lambda: "other code")
    figures.main(copied, out, log=lambda m: None)
    assert drawn[1] == drawn[0]


def test_two_processes_draw_what_one_draws(results_dir, tmp_path, monkeypatch):
    """Drawn over two (forked) processes, every file is there and byte for byte what one process draws."""
    monkeypatch.setattr(figures, "structure_jobs", lambda: [])  # no results in them; two figures are enough here
    small = tmp_path / "results"
    shutil.copytree(results_dir / "full", small / "full")
    one, two = tmp_path / "one", tmp_path / "two"
    names_one = sorted(p.name for p in figures.main(small, one, log=lambda m: None, workers=1))
    names_two = sorted(p.name for p in figures.main(small, two, log=lambda m: None, workers=2))
    assert names_one == names_two and "training_full.png" in names_one
    for name in names_one:
        assert (one / name).read_bytes() == (two / name).read_bytes(), name


def test_a_job_sees_only_its_runs(results_dir):
    """A job's rows are those of the runs it names, so the digest of those runs' files covers all it reads."""
    results = categorical(load_results(results_dir))
    jobs = {job.name: job for job in figures.figure_jobs(results, "smoke")}
    training = jobs["training_single.png"]
    assert {k.experiment for k in training.runs} == {"single", "untrained"}
    subset = RunIndex(results).subset(training.runs)
    assert set(subset.episodes["experiment"]) == {"single", "untrained"} == {k.experiment for k in subset.runs}
    whole = results.episodes.loc[results.episodes["experiment"] == "single"].reset_index(drop=True)
    mine = subset.episodes.loc[subset.episodes["experiment"] == "single"].reset_index(drop=True)
    assert mine.astype(str).equals(whole.astype(str))
    assert jobs["diagnostics_full_seed0.png"].runs == frozenset({RunKey("full", "smoke", 0)})
    assert jobs["structure_graph.png"].runs == frozenset()


def test_the_gallery_shows_every_figure_with_its_caption_in_reading_order(results_dir, tmp_path, drawn):
    """figures/README.md: each PNG of the pass as a linked thumbnail of a fixed width with its caption, `full`'s
    training figure first and a filmstrip `repro render` left after it, then the tables as links; the same when
    nothing changed."""
    (tmp_path / "learned_actions.png").write_bytes(b"")
    written = figures.main(results_dir, tmp_path, log=lambda m: None)
    gallery = (tmp_path / GALLERY_FILE).read_text()
    thumbnail = r'<a href="([^"]+)"><img src="\1" width="\d+" alt="[^"]+"></a>\n\n\*\*\1\*\*: (.+)'
    thumbnails = re.findall(thumbnail, gallery)
    pictures = [p.name for p in written if p.suffix == ".png"]
    assert [name for name, _ in thumbnails] == [pictures[0], "learned_actions.png", *pictures[1:]]
    assert pictures[0] == "training_full.png" and all(caption.strip() for _, caption in thumbnails)
    for table in (p.name for p in written if p.suffix == ".md" and p.name != GALLERY_FILE):
        assert f"- [{table}]({table}): " in gallery
    figures.main(results_dir, tmp_path, log=lambda m: None)
    assert (tmp_path / GALLERY_FILE).read_text() == gallery


def test_margins_place_panels_as_constrained_layout_did():
    """A fixed layout whose widths come from the tick labels: the first column's y tick labels sit constrained
    layout's padding from the figure's edge, wider labels get a wider gap, and the suptitle sits at the top."""

    def figure(scale: float) -> Figure:
        fig = Figure(figsize=(8, 4))
        axes = fig.subplots(1, 2)
        axes[0].plot([0, 1], [0, 1])
        axes[1].plot([0, 1], [0, scale])
        fig.suptitle("title")
        return Margins(top=0.5, bottom=0.5, hgap=0.3).apply(fig)

    narrow, wide = figure(1.0), figure(123456.0)
    for fig in (narrow, wide):
        renderer = FigureCanvasAgg(fig).get_renderer()
        assert fig.axes[0].yaxis.get_tightbbox(renderer).x0 / fig.dpi == pytest.approx(PAD, abs=0.01)
        assert fig.axes[0].get_position().y1 == pytest.approx(1 - 0.5 / 4)
        assert fig._suptitle.get_position()[1] == pytest.approx(1 - PAD / 4)
    gaps = [f.axes[1].get_position().x0 - f.axes[0].get_position().x1 for f in (narrow, wide)]
    assert gaps[1] > gaps[0] + 0.02  # the wide labels ("1e5"-style ticks) need more room


def test_the_code_digest_ignores_docstrings_and_comments(tmp_path):
    """Editing a docstring, a comment or the layout of the drawing code redraws nothing; changing the code does."""
    from repro.plots.drawing import _code

    def code(text: str) -> str:
        path = tmp_path / "module.py"
        path.write_text(text)
        return _code(path)

    base = code('"""Module."""\n\ndef f(x):\n    """Doc."""\n    return x + 1\n')
    edited = '"""Other words."""\n\n\ndef f(x):  # a comment\n    """More."""\n    return (x\n            + 1)\n'
    assert code(edited) == base
    assert code('"""Module."""\n\ndef f(x):\n    """Doc."""\n    return x + 2\n') != base
