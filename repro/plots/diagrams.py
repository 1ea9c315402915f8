"""Diagrams of the reward structures (the paper's graph, linear and tree figures), drawn from the structures' data.

Skills are boxes in the skills' fixed colours, laid out left to right by their depth (the longest path from a
root); each edge is an arrow labelled with its passing score. Root skills, active from the first step, have a bold
border. Matplotlib only (no graphviz, no pyplot): files are written by the Agg canvas.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from repro.plots import SKILL_COLOURS, SKILL_LABELS
from repro.rewards.skills import SKILL_NAMES
from repro.rewards.structures import STRUCTURES, RewardStructure, get_structure

STRUCTURE_FILE = "structure_{name}.png"
LAYER_WIDTH = 1.9  # inches per depth layer
ROW_HEIGHT = 0.9  # inches per skill in the tallest layer
DPI = 120
FONT_SIZE = 9
BOX_ALPHA = 0.35


def layout(structure: RewardStructure) -> dict[str, tuple[float, float]]:
    """(x, y) of each skill: x = depth (longest path from a root), y spread within a layer, centred on 0."""
    depth = {skill: 0 for skill in structure.roots}
    for _ in structure.skills:  # longest-path relaxation; a DAG settles within len(skills) passes
        for edge in structure.edges:
            depth[edge.child] = max(depth.get(edge.child, 0), depth.get(edge.parent, 0) + 1)
    for skill in structure.skills:
        depth.setdefault(skill, 0)
    layers: dict[int, list[str]] = {}
    for skill in SKILL_NAMES:
        if skill in depth:
            layers.setdefault(depth[skill], []).append(skill)
    positions = {}
    for x, skills in layers.items():
        for row, skill in enumerate(skills):
            positions[skill] = (float(x), (len(skills) - 1) / 2 - row)
    return positions


def draw_structure(structure: RewardStructure | str, ax: Axes | None = None) -> Axes:
    """Draw one structure: skills as boxes, edges as arrows labelled with passing scores.

    Artists carry gids for checking: `skill:<name>` (box), `edge:<parent>-><child>` (arrow) and
    `passing_score:<parent>-><child>` (label).

    Args:
        structure: A `RewardStructure` or a registered structure name.
        ax: Axes to draw into; a new figure sized to the structure when None.

    Returns:
        The Axes drawn into.
    """
    if isinstance(structure, str):
        structure = get_structure(structure)
    positions = layout(structure)
    width = max(x for x, _ in positions.values()) + 1
    height = max(sum(1 for p in positions.values() if p[0] == x) for x, _ in positions.values())
    if ax is None:
        figure = Figure(figsize=(max(2.5, LAYER_WIDTH * width), max(1.8, ROW_HEIGHT * height + 0.8)), dpi=DPI)
        ax = figure.add_subplot()
    boxes = {}
    for skill, (x, y) in positions.items():
        root = skill in structure.roots
        boxes[skill] = ax.text(
            x,
            y,
            SKILL_LABELS[skill],
            ha="center",
            va="center",
            fontsize=FONT_SIZE,
            fontweight="bold" if root else "normal",
            bbox={
                "boxstyle": "round,pad=0.4",
                "facecolor": to_rgba(SKILL_COLOURS[skill], BOX_ALPHA),
                "edgecolor": "black" if root else SKILL_COLOURS[skill],
                "linewidth": 2.0 if root else 1.0,
            },
            gid=f"skill:{skill}",
            zorder=2,  # before the arrows, so their boxes are placed when the arrows are clipped to them
        )
    for edge in structure.edges:
        (x0, y0), (x1, y1) = positions[edge.parent], positions[edge.child]
        ax.annotate(
            "",
            xy=(x1, y1),
            xytext=(x0, y0),
            arrowprops={
                "arrowstyle": "-|>",
                "color": "0.2",
                "linewidth": 1.2,
                "patchA": boxes[edge.parent].get_bbox_patch(),
                "patchB": boxes[edge.child].get_bbox_patch(),
                "shrinkA": 2,
                "shrinkB": 2,
            },
            gid=f"edge:{edge.name}",
            zorder=3,
        )
        ax.text(
            (x0 + x1) / 2,
            (y0 + y1) / 2 + 0.12,
            f"{edge.passing_score:g}",
            ha="center",
            va="bottom",
            fontsize=FONT_SIZE - 1,
            color="0.1",
            bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.8},
            gid=f"passing_score:{edge.name}",
            zorder=4,
        )
    ax.set_xlim(-0.6, width - 0.4)
    ax.set_ylim(-height / 2 - 0.1, height / 2 + 0.1)
    ax.set_axis_off()
    ax.set_title(f"{structure.name} (bold: active from the first step)", fontsize=FONT_SIZE)
    return ax


def draw_all_structures(out_dir: str | Path) -> list[Path]:
    """Write `structure_<name>.png` for every registered structure into `out_dir`; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, structure in STRUCTURES.items():
        ax = draw_structure(structure)
        path = out_dir / STRUCTURE_FILE.format(name=name)
        ax.figure.savefig(path, bbox_inches="tight")
        paths.append(path)
    return paths
