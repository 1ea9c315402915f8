"""Structure diagrams: drawn from the structures' data, written to files, without the simulator."""

from __future__ import annotations

import pytest
from matplotlib.text import Annotation

from repro.plots.diagrams import draw_all_structures, draw_structure, layout
from repro.rewards.structures import STRUCTURES, Edge, RewardStructure

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_draw_all_structures_writes_every_file(tmp_path):
    """draw_all_structures writes one non-empty PNG named structure_<name>.png per registered structure."""
    paths = draw_all_structures(tmp_path / "figures")
    assert [p.name for p in paths] == [f"structure_{name}.png" for name in STRUCTURES]
    for path in paths:
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 2000


@pytest.mark.parametrize("name", list(STRUCTURES))
def test_drawn_artists_match_the_structure(name):
    """Boxes, arrows and passing-score labels are exactly the structure's skills and edges, at the laid-out places."""
    structure = STRUCTURES[name]
    ax = draw_structure(structure)
    positions = layout(structure)
    boxes = {t.get_gid().removeprefix("skill:"): t for t in ax.texts if (t.get_gid() or "").startswith("skill:")}
    assert set(boxes) == set(structure.skills)
    for skill, text in boxes.items():
        assert text.get_position() == positions[skill]
        assert text.get_text() == skill.replace("_", " ")
        assert (text.get_fontweight() == "bold") == (skill in structure.roots)
    arrows = {a.get_gid().removeprefix("edge:"): a for a in ax.texts if isinstance(a, Annotation)}
    labels = {
        t.get_gid().removeprefix("passing_score:"): t.get_text()
        for t in ax.texts
        if (t.get_gid() or "").startswith("passing_score:")
    }
    assert set(arrows) == set(labels) == {e.name for e in structure.edges}
    for edge in structure.edges:
        assert labels[edge.name] == f"{edge.passing_score:g}"
        assert arrows[edge.name].xy == positions[edge.child]
        assert arrows[edge.name].xyann == positions[edge.parent]
    ax.figure.canvas.draw()  # renders without error


def test_custom_structure_and_existing_axes():
    """A custom structure is laid out by depth and drawn into given axes, its passing scores shown as given."""
    from matplotlib.figure import Figure

    structure = RewardStructure(
        "custom", ("roll_over", "crouch"), (Edge("roll_over", "kneel", 0.25), Edge("kneel", "walk", 0.5))
    )
    positions = layout(structure)
    assert [positions[s][0] for s in ("roll_over", "crouch", "kneel", "walk")] == [0, 0, 1, 2]
    ax = Figure().add_subplot()
    assert draw_structure(structure, ax) is ax
    assert sorted(t.get_text() for t in ax.texts if (t.get_gid() or "").startswith("passing_score:")) == ["0.25", "0.5"]


def test_linear_layout_is_a_chain():
    """The linear structure's skills sit on one row, one layer each, in chain order."""
    positions = layout(STRUCTURES["linear"])
    assert [positions[s] for s in STRUCTURES["linear"].skills] == [(float(i), 0.0) for i in range(6)]


def test_diagrams_do_not_import_the_simulator(modules_loaded_by):
    """Importing the diagrams (and the rewards) pulls in neither pybullet, torch, rl_games nor the simulation."""
    loaded = modules_loaded_by("repro.plots.diagrams", "repro.rewards.structures")
    assert not loaded & {"pybullet", "torch", "rl_games", "repro.envs.simulation"}
