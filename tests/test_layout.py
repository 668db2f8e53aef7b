"""The project's layout rules: go2_biped_env works without sb3_dppo, and scripts/ are command-line tools only, with
our own options listed and none taken by an abbreviation."""

from __future__ import annotations

import ast
import subprocess
import sys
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


def test_no_script_takes_an_abbreviated_option() -> None:
    """argparse's prefix matching would take ``--out`` for ``--out-dir`` (issue 35): every parser turns it off."""
    for script in sorted((ROOT / "scripts").glob("*.py")):
        for node in ast.walk(ast.parse(script.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "ArgumentParser":
                keywords = {k.arg: k.value for k in node.keywords}
                assert "allow_abbrev" in keywords and keywords["allow_abbrev"].value is False, script.name
    refused = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "export_policy.py"), "models/dppo_adaptive", "--out", "p.onnx"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert refused.returncode == 2 and "unrecognized arguments: --out" in refused.stderr


def test_train_help_lists_our_options_before_rl_zoo3s() -> None:
    shown = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), "--help"], cwd=ROOT, capture_output=True, text=True
    )
    assert shown.returncode == 0
    assert shown.stdout.index("--resume RUN_FOLDER") < shown.stdout.index("--algo")
    assert "--keep-checkpoints" in shown.stdout
