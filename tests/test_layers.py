"""The package's imports go one way, the data flow of DESIGN.md: no cycle, and no import against the layer order.

Every `import` in repro/ counts, at module level or inside a function (or under TYPE_CHECKING): an import moved
into a function to break a cycle is still a cycle here. Imports inside functions are allowed only where they point
downward anyway (the CLI loads a command's modules when it runs; heavy third-party packages load late). Packages
are layers too: with each module collapsed into its top package (`repro.envs`, `repro.rewards`, ...), the graph of
packages has no cycle either, so two packages never lean on each other through different files.
"""

import ast
from fnmatch import fnmatch
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "repro"

# Layer -> the modules in it (patterns, first match wins), bottom first. The robot state is the bottom layer (its
# joints and bodies, and the share of torque the clamp gives it, numpy only); the simulation and the rewards both
# build on it and never on each other; the env composes them.
LAYERS = (
    ("base", ("repro", "repro.errors", "repro.machine")),
    ("state", ("repro.robot", "repro.robot.*")),
    ("simulation", (
        "repro.envs", "repro.envs.robots", "repro.envs.model", "repro.envs.physics", "repro.envs.simulation",
        "repro.envs.render",
    )),  # fmt: skip
    ("rewards", ("repro.rewards", "repro.rewards.*")),
    ("env", ("repro.envs.*",)),
    ("results", ("repro.results",)),
    ("registry", ("repro.experiments.registry",)),
    ("experiments", ("repro.experiments", "repro.experiments.*", "repro.bench")),
    ("plots", ("repro.plots", "repro.plots.*")),
    ("cli", ("repro.cli",)),
)
# Layer -> the layers it may import (besides its own). Results and plots read files: never the env or training;
# the plots read which experiments there are from the registry (names, tags, switches, summaries), the one home,
# and the clamp's torque share at a recorded step from the state layer, which the rewards they draw build on.
ALLOWED = {
    "base": set(),
    "state": {"base"},
    "simulation": {"base", "state"},
    "rewards": {"base", "state"},
    "env": {"base", "state", "simulation", "rewards"},
    "results": {"base"},
    "registry": {"base", "rewards"},
    "experiments": {"base", "state", "simulation", "rewards", "env", "results", "registry"},
    "plots": {"base", "state", "results", "rewards", "registry"},
    "cli": {"base", "state", "simulation", "rewards", "env", "results", "registry", "experiments", "plots"},
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imported(path: Path, name: str, known: set[str]) -> set[str]:
    """The repro modules `path` (module `name`) imports anywhere in its body: `from pkg import sub` is `pkg.sub`."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names if f"{base}.{alias.name}" in known)
    return {m for m in found if m in known and m != name}


def layer_of(name: str) -> str:
    for layer, patterns in LAYERS:
        if any(fnmatch(name, pattern) for pattern in patterns):
            return layer
    raise AssertionError(f"module {name} is in no layer: add it to LAYERS in {__file__}")


def graph() -> dict[str, set[str]]:
    found = modules()
    return {name: imported(path, name, set(found)) for name, path in found.items()}


def find_cycle(edges: dict[str, set[str]]) -> list[str]:
    """One import cycle as a list of modules (first repeated last), or [] when there is none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str]:
        state[module] = 1
        path.append(module)
        for target in sorted(edges[module]):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        path.pop()
        state[module] = 2
        return []

    for module in sorted(edges):
        if module not in state and (cycle := visit(module)):
            return cycle
    return []


def package_of(name: str) -> str:
    """The top package (or top module) of a repro module: `repro.envs.batch` -> `repro.envs`, `repro.cli` itself."""
    return ".".join(name.split(".")[:2])


def package_graph(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """`edges` between modules collapsed into edges between their top packages (imports within a package dropped)."""
    packages: dict[str, set[str]] = {}
    for source, targets in edges.items():
        own = package_of(source)
        packages.setdefault(own, set()).update(package_of(t) for t in targets if package_of(t) != own)
        for target in targets:
            packages.setdefault(package_of(target), set())
    return packages


def test_every_module_has_a_layer():
    """Each module of repro/ belongs to one layer of the table (a new module must be placed)."""
    for name in modules():
        layer_of(name)


def test_no_import_against_the_layer_order():
    """No module imports one of a layer above it or beside it (rewards never import the simulator or the env;
    results and plots never import the env or training)."""
    wrong = [f"{source} ({layer_of(source)}) imports {target} ({layer_of(target)})"
             for source, targets in graph().items() for target in sorted(targets)
             if layer_of(target) != layer_of(source) and layer_of(target) not in ALLOWED[layer_of(source)]]  # fmt: skip
    assert not wrong, "imports against the layer order:\n" + "\n".join(wrong)


def test_no_import_cycle():
    """The module import graph, function-level imports included, is acyclic."""
    cycle = find_cycle(graph())
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_no_package_import_cycle():
    """The graph of top packages (`repro.robot`, `repro.envs`, `repro.rewards`, `repro.experiments`, `repro.plots`,
    ...; function-level imports included) is acyclic: `repro/rewards` never imports `repro/envs`, whichever file."""
    cycle = find_cycle(package_graph(graph()))
    assert not cycle, "package import cycle: " + " -> ".join(cycle)


def test_the_package_check_sees_a_cycle_that_no_file_has():
    """Two packages importing each other through different files: no module cycle, but a package cycle."""
    edges = {"repro.envs.batch": {"repro.rewards.skills"}, "repro.rewards.skills": {"repro.envs.state"},
             "repro.envs.state": set(), "repro.cli": {"repro.envs.batch"}}  # fmt: skip
    assert find_cycle(edges) == []
    assert package_graph(edges) == {"repro.envs": {"repro.rewards"}, "repro.rewards": {"repro.envs"},
                                    "repro.cli": {"repro.envs"}}  # fmt: skip
    assert find_cycle(package_graph(edges)) == ["repro.envs", "repro.rewards", "repro.envs"]


def test_the_checker_sees_cycles_and_function_level_imports(tmp_path):
    """The walk finds an import inside a function, and `find_cycle` reports a two-module cycle."""
    source = tmp_path / "module.py"
    source.write_text("def late():\n    from repro.robot import state\n")
    assert imported(source, "repro.x", {"repro.robot", "repro.robot.state"}) == {"repro.robot", "repro.robot.state"}
    assert find_cycle({"a": {"b"}, "b": {"a"}}) == ["a", "b", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) == []
