"""The import arrows point down (docs/ARCHITECTURE.md): checked by parsing every module."""

from __future__ import annotations

import ast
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
