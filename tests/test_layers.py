"""The import arrows point down (docs/ARCHITECTURE.md): checked by parsing every module.

Three checks: each floor package imports only the packages below it (and the third-party
owners are the only importers of rosbags, torch, pyDatalog); no two modules import each other,
directly or around a circle; and every import between rooms (a folder or file of `audit/`, or
one of the other packages) goes down the floors of `FLOORS`.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("audit", "perception", "datalog", "reports")

# floor -> project packages it may import
ALLOWED = {
    "audit": {"audit", "perception", "datalog", "reports"},
    "reports": {"reports", "datalog"},
    "perception": {"perception"},
    "datalog": {"datalog"},
}
# third-party module -> the only place that may import it
OWNERS = {
    "rosbags": ("audit/ingest/",),
    "torch": ("perception/",),
    "pyDatalog": ("datalog/engine.py",),
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _modules() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]


# The rooms, floor by floor from the top: a room imports only rooms on floors below its own.
# A room is a folder or module of audit/ (`audit` itself: its __init__, the version), or one
# of the other packages (their own layering is ALLOWED's, and their modules form no circle).
FLOORS: tuple[tuple[str, ...], ...] = (
    ("audit.__main__",),
    ("audit.cli",),  # the entry point and one module per command
    ("audit.evaluate", "audit.train"),  # the eval loop; training glue
    ("audit.datasets", "audit.run"),  # training datasets; one log, many logs, what a run leaves
    ("audit.signals",),
    ("audit.bev", "audit.config", "audit.findings", "audit.scenes", "audit.sim"),
    ("audit.ingest", "audit.scoring", "audit.store"),  # logs to tables; scores; the store
    ("audit.errors",),
    ("audit.train_args", "reports"),
    ("audit", "audit.atomic", "datalog", "perception"),
)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _graph() -> dict[str, set[str]]:
    """module -> the project modules it imports (anywhere in it: function bodies and
    type-checking blocks too); `from a import b` names module a.b where there is one."""
    paths = {_module_name(p): p for p in _modules()}

    def resolve(name: str) -> str | None:
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found = [resolve(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found = [resolve(f"{node.module}.{a.name}") for a in node.names]
            else:
                continue
            targets.update(t for t in found if t is not None and t != name)
        graph[name] = targets
    return graph


def _room(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "audit" else parts[0]


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_between_modules() -> None:
    circles = _circles(_graph())
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def test_rooms_import_only_rooms_on_lower_floors() -> None:
    floor = {room: i for i, rooms in enumerate(FLOORS) for room in rooms}
    graph = _graph()
    rooms = {_room(m) for m in graph}
    assert rooms == set(floor), f"rooms not on a floor: {sorted(rooms - set(floor))}; " + (
        f"floors naming no room: {sorted(set(floor) - rooms)}"
    )
    up = sorted(
        f"{m} -> {t}"
        for m, targets in graph.items()
        for t in targets
        if _room(m) != _room(t) and floor[_room(t)] <= floor[_room(m)]
    )
    assert not up, "imports that do not go down a floor: " + ", ".join(up)


def test_floors_are_the_house_its_imports_draw() -> None:
    """Each room sits on the floor just above the highest room it imports, so FLOORS (and
    the figures in docs/ARCHITECTURE.md) cannot drift from the code."""
    graph = _graph()
    deps: dict[str, set[str]] = {}
    for m, targets in graph.items():
        deps.setdefault(_room(m), set()).update(_room(t) for t in targets if _room(t) != _room(m))
    level: dict[str, int] = {}
    for room in graphlib.TopologicalSorter(deps).static_order():
        level[room] = 1 + max((level[d] for d in deps.get(room, ())), default=0)
    by_level = [
        sorted(r for r, lv in level.items() if lv == n) for n in range(max(level.values()), 0, -1)
    ]
    assert [sorted(rooms) for rooms in FLOORS] == by_level


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down(path: Path) -> None:
    rel = path.relative_to(ROOT).as_posix()
    floor = rel.split("/")[0]
    imported = _imports(path)
    bad = (imported & set(PACKAGES)) - ALLOWED[floor]
    assert not bad, f"{rel} imports {sorted(bad)}; {floor}/ may import only {ALLOWED[floor]}"
    if floor == "reports":
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.ImportFrom)
                and node.module
                and node.module.startswith("datalog")
            ):
                assert node.module in ("datalog.findings", "datalog.vocab"), (
                    f"{rel}: reports/ imports only the findings types of datalog"
                )
    for module, owners in OWNERS.items():
        if module in imported:
            assert rel.startswith(owners), f"{rel} imports {module}; only {owners} may"


def test_perception_lists_its_public_names_once() -> None:
    """`perception._PUBLIC` is the list; the block for type checkers must say the same."""
    import perception

    tree = ast.parse((ROOT / "perception" / "__init__.py").read_text(encoding="utf-8"))
    checked: dict[str, set[str]] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom) and imp.module
                module = imp.module.removeprefix("perception.")
                checked.setdefault(module, set()).update(a.name for a in imp.names)
    assert checked == {m: set(names) for m, names in perception._PUBLIC.items()}
    assert perception.__all__ == sorted(n for names in perception._PUBLIC.values() for n in names)
