"""The project's layout rules: go2_biped_env works without sb3_dppo, and scripts/ are command-line tools only."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    return names | {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}


def test_go2_biped_env_imports_nothing_from_sb3_dppo() -> None:
    offending = {
        str(path.relative_to(ROOT)): sorted(m for m in _imported_modules(path) if m.split(".")[0] == "sb3_dppo")
        for path in (ROOT / "go2_biped_env").rglob("*.py")
    }
    assert {path: modules for path, modules in offending.items() if modules} == {}


def test_sb3_dppo_knows_no_robot() -> None:
    offending = {
        str(path.relative_to(ROOT)): sorted(m for m in _imported_modules(path) if m.split(".")[0] == "go2_biped_env")
        for path in (ROOT / "sb3_dppo").rglob("*.py")
    }
    assert {path: modules for path, modules in offending.items() if modules} == {}


def _touches_the_import_path(path: Path) -> bool:
    return any(
        isinstance(node, ast.Attribute) and node.attr == "path" and isinstance(node.value, ast.Name) and node.value.id == "sys"
        for node in ast.walk(ast.parse(path.read_text()))
    )


def test_scripts_import_packages_not_each_other_or_the_import_path() -> None:
    scripts = {path.stem for path in (ROOT / "scripts").glob("*.py")}
    assert [
        path for path in [*(ROOT / "scripts").glob("*.py"), *(ROOT / "tests").glob("*.py")] if _touches_the_import_path(path)
    ] == []
    for path in (ROOT / "scripts").glob("*.py"):
        assert not _imported_modules(path) & scripts, path  # what two scripts share belongs in a package
