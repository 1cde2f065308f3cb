"""The house keeps its layers: every import of the package goes to its own room or a room below, and no files import
each other in a circle (docs/architecture.md, "The layers")."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sb3_ertsq"
# The rooms, bottom up: a room may import its own modules and those of the rooms on lower floors only.
FLOORS: list[tuple[str, ...]] = [
    ("core", "version"),
    ("representation", "models", "envs", "callbacks"),
    ("vec_env",),
    ("common",),
    ("planning",),
    ("q_learning", "er_q_learning", "dyna_q", "tree_dyna_q", "erts_q"),
    ("prioritized_erts_q",),
    ("experiment",),
    ("precompile", "zoo"),
    ("cli",),
    ("__init__",),
]
FLOOR_OF = {room: floor for floor, rooms in enumerate(FLOORS) for room in rooms}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def room_of(module: str) -> str:
    parts = module.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


def imports_of(path: Path) -> set[str]:
    """The package's modules that ``path`` imports, anywhere in the file (function-level and TYPE_CHECKING included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {name for name in found if name == "sb3_ertsq" or name.startswith("sb3_ertsq.")}


def graph() -> dict[str, set[str]]:
    modules = {module_name(path): path for path in PACKAGE.rglob("*.py") if "__pycache__" not in path.parts}
    return {name: {target for target in imports_of(path) if target in modules} - {name} for name, path in modules.items()}


def test_every_room_has_a_floor() -> None:
    rooms = {room_of(name) for name in graph()}
    assert rooms - set(FLOOR_OF) == set(), "rooms without a floor"
    assert set(FLOOR_OF) - rooms == set(), "floors that name no room"


def test_imports_go_down_or_stay_in_the_room() -> None:
    upward = [
        f"{source} -> {target}"
        for source, targets in graph().items()
        for target in targets
        if room_of(target) != room_of(source) and FLOOR_OF[room_of(target)] >= FLOOR_OF[room_of(source)]
    ]
    assert upward == [], "imports that run back up or sideways:\n" + "\n".join(sorted(upward))


def test_no_files_import_each_other_in_a_circle() -> None:
    edges = graph()
    # Tarjan's strongly connected components: any with more than one file is a circle
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in edges[node]:
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    assert circles == []
