"""One pass of `repro figures`: every output is a job, drawn only when its inputs changed, over several processes.

A job names its output file, a one-line caption (the gallery's) and the runs it reads; it is drawn from those runs'
rows alone (`RunIndex.subset`), so the digest of its inputs is the digest of those runs' files, the drawing code and
the job's own parameters. `MANIFEST_FILE` beside the figures keeps each output's digest from the pass that drew it:
an output whose digest is unchanged and whose file exists is not drawn again, and a pass whose inputs are all as
they were (`pass_digest`) does not even load the results. `GALLERY_FILE` shows every figure of the pass as a
thumbnail with its caption, in the jobs' order (the order a reader should see them).
"""

from __future__ import annotations

import ast
import hashlib
import json
import multiprocessing
import os
import textwrap
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from repro.results import Results, ResultsError, RunKey, parse_run_folder

MANIFEST_FILE = "drawn_from.json"  # per output: the digest of what it was drawn from (its runs' files and the code)
GALLERY_FILE = "README.md"  # what GitHub shows when someone opens figures/
RUN_FILES = ("run.json", "episodes.csv", "epochs.csv", "diagnostics.csv", "poses.csv")  # what a figure reads of a run
# The code a figure's pixels or a table's text depend on (besides the results): changing any of it redraws everything.
# (A structure diagram also depends on its structure: its job's parameters.)
DRAWING_CODE = ("plots/*.py", "results.py", "experiments/registry.py", "robot/clamp.py")
CATEGORICAL_COLUMNS = ("experiment", "preset", "skill", "pose")  # compared by value in every selection: codes are fast
THUMBNAIL_WIDTH = 360  # pixels, in the gallery
DPI = 120


@dataclass(frozen=True)
class Job:
    """One output of a pass.

    Attributes:
        name: The file it writes, relative to the figures folder (`.png`: `draw` returns a Figure; `.md`: text).
        caption: One line saying what it shows (the gallery's caption).
        runs: The runs whose rows and run.json it reads; it is drawn from these alone.
        draw: Builds the output from the `Results` of `runs`.
        params: Anything else its output depends on (say, the seeds the claims table waits for).
        save: How a figure is saved (`Figure.savefig`'s keywords).
    """

    name: str
    caption: str
    runs: frozenset[RunKey]
    draw: Callable[[Results], Figure | str] = field(compare=False)
    params: str = ""
    save: Mapping = field(default_factory=lambda: {"dpi": DPI}, compare=False)

    @property
    def is_figure(self) -> bool:
        return self.name.endswith(".png")


@dataclass(frozen=True)
class Margins:
    """A figure's layout in inches, at a fraction of the cost of matplotlib's constrained layout.

    A layout engine draws a figure twice (once with rendering off, to measure every text), which was most of a
    pass's time. Here the space above, below and between the rows of panels is fixed per kind of figure (what
    constrained layout gave them: titles, legends and tick labels of those heights), and the space left of each
    column and right of the last is measured from the axes' decorations (y tick labels and label, which vary with
    the data, e.g. a log axis's; the last x tick label's overhang) and padded as constrained layout pads them; the
    measuring creates the ticks that the draw then reuses.

    Attributes:
        top: Above the first row (the suptitle's lines).
        bottom: Below the last row (x tick labels, x label and, without `legend_rows`, the figure legend).
        hgap: Between rows (a row's x tick labels and the next row's titles).
    """

    top: float
    bottom: float
    hgap: float

    def apply(self, fig: Figure, legend_rows: int = 0) -> Figure:
        """Place `fig`'s panels (call it once they are drawn on: their tick labels decide the widths), and its
        suptitle at the top, its lines wrapped to the figure's width (a long experiment or graph name would run
        past both edges), each added line adding to the top; `legend_rows` rows of a figure legend below the
        panels add to the bottom."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        width, height = fig.get_size_inches()
        rows, cols = fig.axes[0].get_subplotspec().get_gridspec().get_geometry()
        renderer = FigureCanvasAgg(fig).get_renderer()
        title = getattr(fig, "_suptitle", None)  # matplotlib keeps the suptitle's Text there; no public getter
        top = self.top + (_wrap_to_width(title, renderer, (width - 2 * PAD) * fig.dpi) if title is not None else 0)
        decoration = dict.fromkeys(range(cols), 0.0)  # inches left of each column's axes
        overhang = dict.fromkeys(range(cols), 0.0)  # inches right of them (the last x tick label)
        for ax in fig.axes:
            where, span = ax.get_position(), ax.get_subplotspec().colspan
            if (box := ax.yaxis.get_tightbbox(renderer)) is not None:
                decoration[span.start] = max(decoration[span.start], where.x0 * width - box.x0 / fig.dpi)
            if (box := ax.xaxis.get_tightbbox(renderer)) is not None:
                overhang[span.stop - 1] = max(overhang[span.stop - 1], box.x1 / fig.dpi - where.x1 * width)
        left, right = decoration[0] + PAD, overhang[cols - 1] + PAD
        wgap = max((overhang[c - 1] + decoration[c] for c in range(1, cols)), default=0.0) + 2 * PAD
        bottom = self.bottom + legend_rows * LEGEND_ROW
        panel_w = (width - left - right - (cols - 1) * wgap) / cols
        panel_h = (height - top - bottom - (rows - 1) * self.hgap) / rows
        fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                            top=1 - top / height, wspace=wgap / panel_w, hspace=self.hgap / panel_h)  # fmt: skip
        if title is not None:
            title.set_y(1 - PAD / height)
        return fig


def _wrap_to_width(title, renderer, width_px: float) -> float:
    """Wrap the lines of the Text `title` that are wider than `width_px`; returns the inches the added lines take."""
    lines = title.get_text().split("\n")
    box = title.get_window_extent(renderer)
    if box.width <= width_px:
        return 0.0
    fit = max(1, int(max(map(len, lines)) * width_px / box.width))  # characters per line, at this font's mean width
    wrapped = [part for line in lines for part in (textwrap.wrap(line, fit) or [""])]
    while True:
        title.set_text("\n".join(wrapped))
        if title.get_window_extent(renderer).width <= width_px or fit == 1:
            break
        fit -= max(1, fit // 20)  # a line of wide characters: narrower until it fits
        wrapped = [part for line in lines for part in (textwrap.wrap(line, fit) or [""])]
    return (len(wrapped) - len(lines)) * box.height / len(lines) / renderer.dpi


def _drawn_by(out_dir: Path, name: str) -> str:
    """The commands that drew the subfolder `name` of `out_dir`: its preset's pass, a study (`study_BASE.*`), both."""
    folder, out = out_dir / name, f"{out_dir.name}/{name}"
    studies = sorted(p.stem.removeprefix("study_") for p in folder.glob("study_*.png"))
    commands = [f"`repro figures --preset {name} --out {out}`"] if any(
        not p.name.startswith("study_") for p in folder.glob("*.png")) else []  # fmt: skip
    commands += [f"`repro figures --study {base} --out {out}`" for base in studies]
    return " and ".join(commands)


PAD = 3 / 72  # inches: constrained layout's padding around each panel's decorations
LEGEND_ROW = 0.19  # inches: one row of a figure legend at its font size


def run_digests(results_dir: str | os.PathLike) -> dict[RunKey, str]:
    """The digest of every run folder's files that figures read (`RUN_FILES`), from their bytes alone."""
    root = Path(results_dir)
    if not root.is_dir():
        raise ResultsError(f"{root}: results folder does not exist (train something first, e.g. `repro run full`)")
    found = {}
    for experiment in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for folder in sorted(p for p in experiment.iterdir() if p.is_dir() and not p.name.startswith(".")):
            digest = hashlib.sha1()
            for name in RUN_FILES:
                path = folder / name
                digest.update(f"{name}:{path.stat().st_size if path.exists() else -1}:".encode())
                if path.exists():
                    digest.update(path.read_bytes())
            found[parse_run_folder(folder)] = digest.hexdigest()
    return found


def code_digest() -> str:
    """The digest of the drawing code (`DRAWING_CODE`) and the versions of the libraries that draw and count.

    The code counts as its syntax tree without docstrings, so editing a comment, a docstring or the formatting
    redraws nothing.
    """
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha1(f"matplotlib {_version('matplotlib')}, pandas {pd.__version__}".encode())
    for pattern in DRAWING_CODE:
        for path in sorted(package.glob(pattern)):
            digest.update(path.relative_to(package).as_posix().encode() + b"\0" + _code(path).encode())
    return digest.hexdigest()


def _code(path: Path) -> str:
    """A module's syntax tree without its docstrings, as text."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and body
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):  # fmt: skip
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def _version(module: str) -> str:
    import importlib.metadata

    return importlib.metadata.version(module)


def pass_digest(digests: Mapping[RunKey, str], code: str, arguments: str) -> str:
    """The digest of a whole pass: every run's files, the code and the pass's own arguments (preset, seeds)."""
    lines = [code, arguments, *(f"{key.folder()} {digests[key]}" for key in sorted(digests, key=RunKey.folder))]
    return hashlib.sha1("\n".join(lines).encode()).hexdigest()


def job_digest(job: Job, digests: Mapping[RunKey, str], code: str) -> str:
    """The digest of what `job` is drawn from: its runs' files, the code and its parameters."""
    runs = sorted(job.runs, key=RunKey.folder)
    lines = [code, job.name, job.params, *(f"{key.folder()} {digests.get(key, '-')}" for key in runs)]
    return hashlib.sha1("\n".join(lines).encode()).hexdigest()


def categorical(results: Results) -> Results:
    """`results` with its name columns (`CATEGORICAL_COLUMNS`) as pandas categoricals: the same values, compared by
    code, which makes the many selections of a pass several times faster."""

    def convert(frame: pd.DataFrame) -> pd.DataFrame:
        columns = [c for c in CATEGORICAL_COLUMNS if c in frame.columns]
        return frame.astype(dict.fromkeys(columns, "category")) if columns else frame

    return replace(results, episodes=convert(results.episodes), epochs=convert(results.epochs),
                   diagnostics=convert(results.diagnostics), poses=convert(results.poses))  # fmt: skip


class RunIndex:
    """Where each run's rows are in the frames of a `Results`, to cut out any set of runs quickly."""

    FRAMES = ("episodes", "epochs", "diagnostics", "poses")

    def __init__(self, results: Results):
        self.results = results
        self.rows: dict[str, dict[RunKey, np.ndarray]] = {}
        for name in self.FRAMES:
            frame = getattr(results, name)
            groups = frame.groupby(["experiment", "preset", "seed"], sort=False, observed=True).indices
            self.rows[name] = {RunKey(str(e), str(p), int(s)): rows for (e, p, s), rows in groups.items()}

    def subset(self, runs: Iterable[RunKey]) -> Results:
        """The rows and metadata of `runs` alone, in the order of the full frames."""
        runs = set(runs)
        frames = {}
        for name in self.FRAMES:
            frame = getattr(self.results, name)
            found = [rows for key, rows in self.rows[name].items() if key in runs]
            positions = np.sort(np.concatenate(found)) if found else np.array([], dtype=np.int64)
            frames[name] = frame.iloc[positions].reset_index(drop=True)
        return Results(frames["episodes"], frames["epochs"], {k: v for k, v in self.results.runs.items() if k in runs},
                       self.results.root, frames["diagnostics"], self.results.legacy_runs & frozenset(runs),
                       frames["poses"])  # fmt: skip


def read_manifest(out_dir: Path) -> dict:
    """The previous pass's manifest, or an empty one."""
    path = out_dir / MANIFEST_FILE
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"pass": None, "files": {}}
    return manifest if isinstance(manifest, dict) and isinstance(manifest.get("files"), dict) else {"pass": None,
                                                                                                    "files": {}}


def write_manifest(out_dir: Path, pass_key: str, entries: Sequence[tuple[Job, str]], title: str) -> Path:
    """Record each output's digest and caption, in the jobs' order (the gallery's), and the pass's own digest."""
    path = out_dir / MANIFEST_FILE
    files = {job.name: {"digest": digest, "caption": job.caption} for job, digest in entries}
    text = json.dumps({"pass": pass_key, "title": title, "files": files}, indent=1) + "\n"
    path.write_text(text, encoding="utf-8")
    return path


# Set before the pool forks, read by its workers: the jobs and the rows they are drawn from.
_POOL_STATE: dict = {}


def _draw(index: int) -> tuple[int, str | None]:
    """Draw job `index` of the pass into its file; returns the job's index and why it was skipped, if it was."""
    jobs, runs, out = _POOL_STATE["jobs"], _POOL_STATE["index"], _POOL_STATE["out"]
    job = jobs[index]
    try:
        drawn = job.draw(runs.subset(job.runs))
    except ResultsError as error:
        return index, f"skipped {job.name}: {error}"
    path = out / job.name
    if isinstance(drawn, Figure):
        drawn.savefig(path, **job.save)
    else:
        path.write_text(drawn, encoding="utf-8")
    return index, None


def draw_jobs(jobs: Sequence[Job], results: Results, out_dir: Path, workers: int = 1) -> list[str | None]:
    """Draw `jobs` from `results` into `out_dir`, over `workers` processes (forked, so they share the rows already
    loaded); the figures first, the slowest kinds first. Returns, per job, why it was skipped (None: drawn)."""
    _POOL_STATE.update(jobs=list(jobs), index=RunIndex(results), out=out_dir)
    order = sorted(range(len(jobs)), key=lambda i: (not jobs[i].is_figure, -len(jobs[i].runs)))
    try:
        if workers <= 1 or len(jobs) <= 1 or "fork" not in multiprocessing.get_all_start_methods():
            found = dict(map(_draw, order))
        else:
            with multiprocessing.get_context("fork").Pool(min(workers, len(jobs))) as pool:
                found = dict(pool.imap_unordered(_draw, order))
    finally:
        _POOL_STATE.clear()
    return [found[i] for i in range(len(jobs))]


def write_gallery(out_dir: Path, entries: Sequence[tuple[str, str]], title: str) -> Path:
    """`GALLERY_FILE`: each figure of `entries` (name, caption), in their order, as a linked thumbnail with its
    caption, then the tables as links."""
    figures = [(n, c) for n, c in entries if n.endswith((".png", ".gif"))]
    tables = [(n, c) for n, c in entries if n.endswith(".md")]
    lines = [f"# Figures: {title}", "",
             "Drawn by `repro figures` (`make figures`) from `results/` alone, in the order to read them; a figure "
             "whose inputs have not changed is not redrawn (`repro figures --force` redraws all). Click a thumbnail "
             "for the full size.", ""]  # fmt: skip
    for name, caption in figures:
        lines += [f'<a href="{name}"><img src="{name}" width="{THUMBNAIL_WIDTH}" alt="{name}"></a>', "",
                  f"**{name}**: {caption}", ""]  # fmt: skip
    if tables:
        lines += ["## Tables", ""]
        lines += [f"- [{name}]({name}): {caption}" for name, caption in tables]
        lines.append("")
    shown = {Path(name).parent.name for name, _ in figures}
    others = sorted(p.name for p in out_dir.iterdir() if p.is_dir() and p.name not in shown
                    and any(p.glob("*.png")))  # fmt: skip
    if others:
        lines += ["## Other presets", ""]
        lines += [f"- [{name}/]({name}/): drawn by {_drawn_by(out_dir, name)}" for name in others]
        lines.append("")
    path = out_dir / GALLERY_FILE
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


__all__ = [
    "GALLERY_FILE",
    "MANIFEST_FILE",
    "Job",
    "Margins",
    "RunIndex",
    "categorical",
    "code_digest",
    "draw_jobs",
    "job_digest",
    "pass_digest",
    "read_manifest",
    "run_digests",
    "write_gallery",
    "write_manifest",
]
