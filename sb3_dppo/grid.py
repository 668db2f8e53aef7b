"""A grid of rl_zoo3 trainings (methods x variants x seeds), run as Ray tasks or one after another, resumably.

Each cell of the grid is one run of a training command line that wraps ``rl_zoo3 train`` with ``--resume RUN``
(``scripts/train.py``), in its own folder::

    <root>/<group>/seed_<seed>/train.log                 the run's output, every attempt appended
    <root>/<group>/seed_<seed>/<algo>/<env_id>_1/        the zoo run folder (model, checkpoints, config)
    <root>/<group>/seed_<seed>/tb/<env_id>/<ALGO>_1/     its TensorBoard run

with ``<group>`` the method's name, or ``<method>+<variant>`` for a variant's overrides. Before it starts, a run is
looked at: a finished one (a complete save at its total steps) is skipped, and so is one that gave up (its model
saved ``gave_up``, e.g. a stage-1 milestone missed: it is evaluated with the finished ones, not left out), a cut-short
one (a complete checkpoint short of it) resumes from its newest checkpoint, and one without any complete save starts
again from scratch.
A run that fails is reported with its log and does not stop the others.

:func:`run_with_ray` runs every cell as a Ray task of ``cpus_per_run`` CPUs on a local Ray (the machine's cores)
or on a cluster (``address``); :func:`run_sequentially` runs them one after another, in the same folders. Either
way each run is a subprocess, which gets SIGTERM (save and exit) when its parent dies. On a cluster the
repository and ``root`` must be at the same paths on every node (a shared file system).
"""

from __future__ import annotations

import ctypes
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import yaml

from sb3_dppo.run_folder import read_run_record, resume_arguments, run_gave_up

#: rl_zoo3 arguments that the grid sets for each run itself.
GRID_ARGS = ("--algo", "--env", "--conf-file", "-conf", "--seed", "-f", "--log-folder", "--tensorboard-log", "-tb")
#: rl_zoo3's dict arguments (``key:value`` items), merged key by key over the common, then the variant's, overrides.
DICT_ARGS = {
    "-params": "hyperparams",
    "--hyperparams": "hyperparams",
    "--env-kwargs": "env_kwargs",
    "--eval-env-kwargs": "eval_env_kwargs",
}
#: Environment variables passed on to every run (and to Ray's workers) when set here.
FORWARDED_ENV = ("PYTHONPATH",)
#: Lines of a failed run's log shown in the report.
TAIL_LINES = 20


class State(Enum):
    """Where a run stands before it starts."""

    NEW = "new"  # no run folder
    STALE = "stale"  # a run folder without any complete save: started again from scratch
    CUT_SHORT = "cut short"  # a complete save short of its total steps: resumed
    FINISHED = "finished"  # a complete save at its total steps
    GAVE_UP = "gave up"  # a complete save whose model gave up (``run_folder.run_gave_up``): over, short of its steps


@dataclass(frozen=True)
class Method:
    """A method of the grid: its name (a folder name), its zoo YAML and its rl_zoo3 algorithm."""

    name: str
    conf_file: Path
    algo: str


@dataclass(frozen=True)
class GridRun:
    """One cell of the grid: a method's run with one seed and its overrides (rl_zoo3 arguments)."""

    group: str
    method: Method
    seed: int
    env_id: str
    folder: Path
    overrides: tuple[str, ...] = ()

    @property
    def log(self) -> Path:
        return self.folder / "train.log"

    @property
    def run_dir(self) -> Path:
        """The zoo run folder (the only run of its log folder)."""
        return self.folder / self.method.algo / f"{self.env_id}_1"

    @property
    def tensorboard_log(self) -> Path:
        return self.folder / "tb"

    def tensorboard_run(self) -> Path | None:
        """The TensorBoard run folder that the run recorded (``run.json``), None before it started."""
        recorded = read_run_record(self.run_dir / self.env_id).get("tensorboard")
        return Path(recorded) if recorded else None

    def train_arguments(self) -> list[str]:
        """Arguments of the training command that start this run."""
        return [
            "--algo",
            self.method.algo,
            "--env",
            self.env_id,
            "--conf-file",
            str(self.method.conf_file),
            "--seed",
            str(self.seed),
            "-f",
            str(self.folder),
            "--tensorboard-log",
            str(self.tensorboard_log),
            *self.overrides,
        ]


def run_state(run: GridRun) -> State:
    """Where ``run`` stands (see :class:`State`)."""
    if not run.run_dir.exists():
        return State.NEW
    try:
        if resume_arguments(run.run_dir) is not None:
            return State.CUT_SHORT
        return State.GAVE_UP if run_gave_up(run.run_dir) is not None else State.FINISHED
    except FileNotFoundError:
        return State.STALE


class Status(Enum):
    """What became of a run."""

    SKIPPED = "skipped"  # finished before
    FINISHED = "finished"  # finished now
    GAVE_UP = "gave up"  # over short of its steps, as a callback of the run decided (now or before): evaluated too
    STOPPED = "stopped"  # exited cleanly short of its total steps (SIGTERM, Ctrl-C): it resumes next time
    FAILED = "failed"


@dataclass
class RunResult:
    """A run's outcome; ``error`` is the last lines of its log (or the scheduler's error) unless it finished."""

    run: GridRun
    status: Status
    returncode: int | None = None
    seconds: float = 0.0
    error: str = ""

    @property
    def done(self) -> bool:
        return self.status in (Status.SKIPPED, Status.FINISHED, Status.GAVE_UP)


def split_dict_args(args: Sequence[str]) -> tuple[dict[str, dict[str, str]], list[str]]:
    """rl_zoo3 arguments split into the ``key:value`` items of its dict arguments (:data:`DICT_ARGS`, by
    destination and key, a later item overriding an earlier one) and the others."""
    items: dict[str, dict[str, str]] = {}
    rest: list[str] = []
    args = list(args)
    i = 0
    while i < len(args):
        if args[i] not in DICT_ARGS:
            rest.append(args[i])
            i += 1
            continue
        flag, destination = args[i], items.setdefault(DICT_ARGS[args[i]], {})
        i += 1
        if i == len(args) or args[i].startswith("-"):
            raise ValueError(f"{flag} needs key:value items, got {args[i] if i < len(args) else 'none'}")
        while i < len(args) and not args[i].startswith("-"):
            key, colon, _ = args[i].partition(":")
            if not colon or not key:
                raise ValueError(f"{flag} {args[i]!r}: expected a key:value item")
            destination[key] = args[i]
            i += 1
    return items, rest


def yaml_env_kwargs(conf_file: Path, env_id: str) -> dict[str, Any]:
    """The ``env_kwargs`` of ``env_id`` in a zoo YAML ({} when it has none)."""
    with open(conf_file) as file:
        hyperparams = (yaml.safe_load(file) or {}).get(env_id)
    if hyperparams is None:
        raise ValueError(f"{conf_file} has no hyperparameters for {env_id!r}")
    return dict(hyperparams.get("env_kwargs") or {})


def merge_overrides(method: Method, env_id: str, *layers: Sequence[str]) -> tuple[str, ...]:
    """rl_zoo3 arguments of one run: the layers (common overrides, then a variant's) with their dict arguments merged
    key by key, later ones winning. ``--env-kwargs`` items are merged into the YAML's ``env_kwargs`` (rl_zoo3 would
    replace them whole). Raises ``ValueError`` for an argument that the grid sets itself (:data:`GRID_ARGS`)."""
    items: dict[str, dict[str, str]] = {}
    rest: list[str] = []
    for layer in layers:
        fixed = sorted(set(GRID_ARGS) & set(layer))
        if fixed:
            raise ValueError(f"the grid sets {fixed} itself; remove them from the overrides {shlex.join(layer)!r}")
        layer_items, layer_rest = split_dict_args(layer)
        for destination, values in layer_items.items():
            items.setdefault(destination, {}).update(values)
        rest += layer_rest
    if "env_kwargs" in items:
        recorded = {key: f"{key}:{value!r}" for key, value in yaml_env_kwargs(method.conf_file, env_id).items()}
        items["env_kwargs"] = {**recorded, **items["env_kwargs"]}
    flags = {"hyperparams": "--hyperparams", "env_kwargs": "--env-kwargs", "eval_env_kwargs": "--eval-env-kwargs"}
    merged = [token for destination, values in items.items() for token in (flags[destination], *values.values())]
    return (*rest, *merged)


@dataclass(frozen=True)
class Grid:
    """Methods x variants x seeds of one env, under ``root``. ``variants`` maps a name to its rl_zoo3 arguments
    (applied after ``overrides``, which every run gets); with none, each method runs as its YAML says."""

    methods: Sequence[Method]
    seeds: Sequence[int]
    env_id: str
    root: Path
    overrides: Sequence[str] = ()
    variants: dict[str, Sequence[str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [method.name for method in self.methods]
        if not names or len(set(names)) < len(names):
            raise ValueError(f"the grid needs distinct methods, got {names}")
        if not self.seeds or len(set(self.seeds)) < len(self.seeds):
            raise ValueError(f"the grid needs distinct seeds, got {list(self.seeds)}")
        for name in self.variants:
            if not name or "/" in name or "+" in name:
                raise ValueError(f"variant name {name!r} must be non-empty, without '/' or '+'")

    def runs(self) -> list[GridRun]:
        """Every cell, method by method, variant by variant, seed by seed."""
        variants = self.variants or {"": ()}
        root = self.root.absolute()
        return [
            GridRun(
                group,
                method,
                seed,
                self.env_id,
                root / group / f"seed_{seed}",
                merge_overrides(method, self.env_id, self.overrides, variant_args),
            )
            for method in self.methods
            for variant, variant_args in variants.items()
            for group in [f"{method.name}+{variant}" if variant else method.name]
            for seed in self.seeds
        ]


#: Linux's prctl, resolved here: the child of a multi-threaded worker must not load anything between fork and exec.
_PRCTL = ctypes.CDLL(None).prctl if sys.platform == "linux" else None
_PR_SET_PDEATHSIG = 1


def _terminate_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies, so that the run of a killed worker saves and exits."""
    _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)


def tail(path: Path, lines: int = TAIL_LINES) -> str:
    """The last ``lines`` lines of a text file."""
    return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])


def execute(run: GridRun, train_command: Sequence[str], env: dict[str, str] | None = None) -> RunResult:
    """Runs ``run`` to its total steps with ``train_command`` (a command line wrapping ``rl_zoo3 train``, with
    ``--resume``), unless it finished before: it starts, resumes or starts again as :func:`run_state` says, with
    its output appended to its log. ``env`` is added to this process's environment for it."""
    state = run_state(run)
    if state is State.FINISHED:
        return RunResult(run, Status.SKIPPED)
    if state is State.GAVE_UP:
        return RunResult(run, Status.GAVE_UP)
    if state is State.STALE:  # nothing to resume from: the run starts again, in a clean folder
        shutil.rmtree(run.folder / run.method.algo)
        shutil.rmtree(run.tensorboard_log, ignore_errors=True)
    arguments = ["--resume", str(run.run_dir)] if state is State.CUT_SHORT else run.train_arguments()
    command = [*train_command, *arguments]
    run.folder.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    with open(run.log, "a") as log:
        log.write(f"\n# {time.strftime('%Y-%m-%d %H:%M:%S')} ({state.value}) {shlex.join(command)}\n")
        log.flush()
        process = subprocess.Popen(
            command,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})},
            preexec_fn=_terminate_with_parent if _PRCTL is not None else None,
        )
        try:
            returncode = process.wait()
        except BaseException:  # interrupted or cancelled: the run saves and exits, and resumes next time
            process.terminate()
            process.wait()
            raise
    seconds = time.monotonic() - start
    after = run_state(run) if returncode == 0 else None
    if after in (State.FINISHED, State.GAVE_UP):
        return RunResult(run, Status.FINISHED if after is State.FINISHED else Status.GAVE_UP, returncode, seconds)
    status = Status.STOPPED if returncode == 0 else Status.FAILED
    return RunResult(run, status, returncode, seconds, tail(run.log))


def run_environment(cpus_per_run: int, forwarded: Iterable[str] = FORWARDED_ENV) -> dict[str, str]:
    """Environment variables of every run: ``forwarded`` ones set here, and OpenMP's threads at ``cpus_per_run``."""
    env = {name: os.environ[name] for name in forwarded if name in os.environ}
    return {**env, "OMP_NUM_THREADS": str(cpus_per_run)}


def _report_progress(result: RunResult) -> None:
    run = result.run
    took = f" in {result.seconds:.0f} s" if result.seconds else ""
    print(f"[grid] {run.group} seed {run.seed}: {result.status.value}{took} ({run.log})", flush=True)


def run_sequentially(
    runs: Sequence[GridRun],
    train_command: Sequence[str],
    env: dict[str, str] | None = None,
    progress: Callable[[RunResult], None] = _report_progress,
) -> list[RunResult]:
    """Every run, one after another in subprocesses (see :func:`execute`)."""
    results = []
    for run in runs:
        results.append(execute(run, train_command, env))
        progress(results[-1])
    return results


def run_with_ray(
    runs: Sequence[GridRun],
    train_command: Sequence[str],
    cpus_per_run: int,
    address: str | None = None,
    num_cpus: int | None = None,
    env: dict[str, str] | None = None,
    progress: Callable[[RunResult], None] = _report_progress,
) -> list[RunResult]:
    """Every run as a Ray task of ``cpus_per_run`` CPUs (see :func:`execute`), on a new local Ray instance with
    ``num_cpus`` CPUs (the machine's by default) or on the cluster at ``address``. ``env`` is set in Ray's workers
    too. Finished runs are skipped here, without Ray. A task that Ray loses (a node gone) is retried, and resumes;
    one that fails is reported as failed."""
    results = {run: RunResult(run, Status.SKIPPED) for run in runs if run_state(run) is State.FINISHED}
    for result in results.values():
        progress(result)
    if len(results) == len(runs):  # nothing to run: no Ray at all
        return [results[run] for run in runs]
    try:
        import ray
    except ImportError as error:
        raise ImportError("the grid on Ray needs Ray: pip install -e '.[cluster]' (or run it with --no-ray)") from error
    if address is None:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a local instance reports nowhere
    ray.init(
        address=address,
        num_cpus=num_cpus if address is None else None,
        include_dashboard=False,
        runtime_env={"env_vars": dict(env or {})},
    )
    try:
        task = ray.remote(execute).options(num_cpus=cpus_per_run)
        pending = {task.remote(run, list(train_command), env): run for run in runs if run not in results}
        while pending:
            [ready], _ = ray.wait(list(pending), num_returns=1)
            run = pending.pop(ready)
            try:
                results[run] = ray.get(ready)
            except ray.exceptions.RayError as error:
                log = tail(run.log) if run.log.is_file() else ""
                results[run] = RunResult(run, Status.FAILED, error=f"{log}\n{type(error).__name__}: {error}".strip())
            progress(results[run])
    finally:
        ray.shutdown()
    return [results[run] for run in runs]


def report(results: Sequence[RunResult]) -> str:
    """A summary of the grid: one line per run, and each run that did not finish with its log's path and tail."""
    lines = [f"{len([r for r in results if r.done])} of {len(results)} runs finished"]
    lines += [f"  {r.status.value:>8}  {r.run.group} seed {r.run.seed}  {r.run.run_dir}" for r in results]
    for result in results:
        if not result.done:
            code = f", exit code {result.returncode}" if result.returncode is not None else ""
            lines += ["", f"{result.run.group} seed {result.run.seed} {result.status.value}{code}; log: {result.run.log}"]
            lines += ["    " + line for line in result.error.splitlines()]
    return "\n".join(lines)
