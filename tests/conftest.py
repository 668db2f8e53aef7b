"""The suite's torch threads, and fixtures that call the command-line tools of ``scripts/`` in the test's own process.

Every test runs torch on one thread: the suite's networks are small, and on two cores a second thread spins against
the other tests' work (a toy DPPO training took 60 s on two threads beside two busy cores, 11 s on one). The scripts
that tests start as subprocesses inherit ``OMP_NUM_THREADS=1`` (torch's and OpenBLAS's threads) for the same reason,
unless the caller set it.

A script run as a subprocess pays an interpreter's start and the imports of torch, SB3 and SciPy before it does
anything (3.9 s of CPU for ``scripts/evaluate.py --help``); through its ``main(argv)`` it costs only its work. The
README workflow test (``test_readme_workflow.py``) still runs every command as a user types it.

``make test`` runs the files on two pytest-xdist workers, a whole file per worker (``--dist loadfile``). The workers
take the files in collection order, so the longest files come first: started last, the README workflow alone would
outlast the rest of the suite on the other worker.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest
import torch as th

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


# The longest files, longest first: the seconds of their tests among the 60 slowest of a serial clean-clone run on
# the 2-core EPYC (session 25, --durations=60, of 1,297 s in all).
LONGEST_FILES = (
    "test_readme_workflow.py",  # 324
    "test_dppo_learning.py",  # 225
    "test_grid.py",  # 143
    "test_experiments.py",  # 110
    "test_checkpoints.py",  # 107
    "test_dppo_parity.py",  # 95
)


def pytest_configure(config: pytest.Config) -> None:
    th.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Puts the tests of ``LONGEST_FILES`` first, in that order; the other files keep theirs."""
    rank = {name: position for position, name in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def _load_script(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"scripts_{name}", SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def script_module() -> Callable[[str], ModuleType]:
    """``script_module("evaluate")``: ``scripts/evaluate.py`` as a module, to call its functions."""
    return _load_script


@pytest.fixture
def run_main(capsys: pytest.CaptureFixture) -> Callable[..., str]:
    """``run_main("evaluate", *argv)``: ``scripts/evaluate.py ARGV`` through its ``main``; what it printed."""

    def run(script: str, *argv: str) -> str:
        capsys.readouterr()
        _load_script(script).main(list(argv))
        captured = capsys.readouterr()
        return captured.out + captured.err

    return run
