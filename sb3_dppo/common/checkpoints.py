"""Checkpoints that survive being killed: atomic writes, complete pairs, the newest found by step number.

A checkpoint is ``rl_model_<steps>_steps.zip`` with, when the run normalizes observations,
``rl_model_vecnormalize_<steps>_steps.pkl`` beside it (SB3's ``CheckpointCallback`` names), and the same two in
the pickle-free format of :mod:`sb3_dppo.safe_format` (``rl_model_<steps>_steps.safetensors`` and ``.json``,
``rl_model_vecnormalize_<steps>_steps.json``). Each file is written to a temporary name in the same folder and
renamed into place, statistics first and the zip last, so that a kill at any moment leaves either the previous
files or complete new ones; a model zip whose statistics are missing, or that does not open, is not a complete
checkpoint.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import signal
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, ClassVar

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo.safe_format import SafeFormatError, load_normalization, model_files, save_model, save_normalization

#: The name of a checkpoint's model file, SB3's CheckpointCallback's.
CHECKPOINT_NAME = re.compile(r"rl_model_(\d+)_steps\.zip")


def atomic_write(write: Callable[[str], None], path: str | Path) -> None:
    """Calls ``write(temporary_path)``, then renames the file to ``path``: readers see the old file or the new one."""
    path = Path(path)
    temporary = path.with_name(f"{path.stem}.partial{path.suffix}")
    try:
        write(str(temporary))
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


@dataclass(frozen=True)
class Checkpoint:
    """A model zip, its step count and its VecNormalize statistics (None if the run saved none)."""

    steps: int
    model: Path
    vecnormalize: Path | None


def vecnormalize_path(model_path: Path) -> Path:
    """``rl_model_vecnormalize_<steps>_steps.pkl`` of ``rl_model_<steps>_steps.zip``."""
    match = CHECKPOINT_NAME.fullmatch(model_path.name)
    if match is None:
        raise ValueError(f"{model_path.name!r} is not named rl_model_<steps>_steps.zip")
    return model_path.with_name(f"rl_model_vecnormalize_{match.group(1)}_steps.pkl")


def _saved_data(model_path: Path) -> dict[str, Any] | None:
    """The ``data`` of an SB3 model zip (its attributes, as SB3's JSON), or None if the file is not a readable model."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            if archive.testzip() is not None:
                return None
            return json.loads(archive.read("data"))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError):
        return None


def saved_timesteps(model_path: Path) -> int | None:
    """The ``num_timesteps`` saved in an SB3 model zip, or None if the file is not a readable model."""
    try:
        return int((_saved_data(model_path) or {})["num_timesteps"])
    except (KeyError, TypeError, ValueError):
        return None


def saved_gave_up(model_path: Path) -> dict[str, Any] | None:
    """What a callback that ended the run for good saved with the model in ``model_path`` (the model's ``gave_up``:
    at least its ``reason`` and ``steps``, e.g. ``go2_biped_env.sb3.HoldMilestone``'s), or None: the run is over,
    short of its total steps, and resumes no further."""
    gave_up = (_saved_data(model_path) or {}).get("gave_up")
    return gave_up if isinstance(gave_up, dict) else None


def normalization_json(statistics_path: Path) -> Path:
    """The pickle-free statistics beside ``VecNormalize.save``'s pickle: the same name with ``.json``."""
    return statistics_path.with_suffix(".json")


def _statistics_readable(statistics_path: Path) -> bool:
    """The safe statistics load, or (for a run saved before them) the pickle is whole: it ends with the pickle
    protocol's STOP opcode. Nothing is unpickled."""
    try:
        load_normalization(normalization_json(statistics_path))
        return True
    except (OSError, SafeFormatError):
        pass
    try:
        with open(statistics_path, "rb") as file:
            file.seek(-1, os.SEEK_END)
            return file.read(1) == pickle.STOP
    except OSError:
        return False


def checkpoints(folder: str | Path) -> list[Checkpoint]:
    """The ``rl_model_<steps>_steps.zip`` checkpoints in ``folder``, by step number (not by name)."""
    found = []
    for path in Path(folder).glob("rl_model_*_steps.zip"):
        match = CHECKPOINT_NAME.fullmatch(path.name)
        if match:
            stats = vecnormalize_path(path)
            found.append(Checkpoint(int(match.group(1)), path, stats if stats.exists() else None))
    return sorted(found, key=lambda c: c.steps)


def is_complete(checkpoint: Checkpoint, with_vecnormalize: bool) -> bool:
    """The zip opens and holds its step count, and (if required) its statistics load."""
    if saved_timesteps(checkpoint.model) is None:
        return False
    if with_vecnormalize:
        return checkpoint.vecnormalize is not None and _statistics_readable(checkpoint.vecnormalize)
    return True


def newest_complete_checkpoint(folder: str | Path, with_vecnormalize: bool) -> Checkpoint | None:
    """The complete checkpoint with the most steps in ``folder``, None if there is none."""
    for checkpoint in reversed(checkpoints(folder)):
        if is_complete(checkpoint, with_vecnormalize):
            return checkpoint
    return None


class AtomicCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` with atomic writes and a bounded disk.

    Every ``save_freq`` calls it writes the VecNormalize statistics (if ``save_vecnormalize``), then the
    model, each atomically, and then deletes all but the newest ``keep_last`` checkpoints (None keeps all).

    :param keep_last: number of checkpoints to keep, >= 1, or None for all
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str,
        name_prefix: str = "rl_model",
        save_vecnormalize: bool = False,
        keep_last: int | None = None,
        verbose: int = 0,
    ) -> None:
        if keep_last is not None and keep_last < 1:
            raise ValueError(f"keep_last={keep_last!r} must be >= 1 or None")
        if name_prefix != "rl_model":
            raise ValueError(f"name_prefix={name_prefix!r}: checkpoints are found by the name rl_model_<steps>_steps")
        super().__init__(save_freq, save_path, name_prefix, save_vecnormalize=save_vecnormalize, verbose=verbose)
        self.keep_last = keep_last

    def _init_callback(self) -> None:
        super()._init_callback()
        remove_partial_files(self.save_path)  # left by a kill during a write

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save()
        return True

    def save(self) -> Checkpoint:
        """Writes a checkpoint at the current step count now, and prunes the old ones."""
        checkpoint = save_checkpoint(self.model, self.save_path, self.save_vecnormalize)
        if self.verbose >= 2:
            print(f"Saving model checkpoint to {checkpoint.model}")
        if self.keep_last is not None:
            prune_checkpoints(self.save_path, self.keep_last)
        return checkpoint


def save_checkpoint(model: BaseAlgorithm, folder: str | Path, with_vecnormalize: bool) -> Checkpoint:
    """Writes ``rl_model_<steps>_steps.zip`` (and its statistics, if asked and the model has them) atomically, with
    their pickle-free twins, statistics first, so that the model's zip exists only beside complete statistics."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    steps = model.num_timesteps
    model_path = folder / f"rl_model_{steps}_steps.zip"
    stats_path = None
    vec_normalize = model.get_vec_normalize_env()
    if with_vecnormalize and vec_normalize is not None:
        stats_path = vecnormalize_path(model_path)
        save_statistics(vec_normalize, stats_path)
    save_model_files(model, model_path)
    return Checkpoint(steps, model_path, stats_path)


def save_statistics(vec_normalize: VecNormalize, statistics_path: str | Path) -> None:
    """``VecNormalize.save``'s pickle and its pickle-free JSON, each atomically, the JSON first."""
    statistics_path = Path(statistics_path)
    atomic_write(lambda path: save_normalization(vec_normalize, path), normalization_json(statistics_path))
    atomic_write(vec_normalize.save, statistics_path)


def save_model_files(model: BaseAlgorithm, zip_path: str | Path) -> None:
    """The model's pickle-free pair, then its zip (SB3's ``save``), each atomically."""
    save_model(model, zip_path, write=atomic_write)
    atomic_write(model.save, zip_path)


def prune_checkpoints(folder: str | Path, keep_last: int) -> None:
    """Deletes all but the newest ``keep_last`` checkpoints, and statistics whose model is older than those."""
    kept = checkpoints(folder)[-keep_last:]
    oldest_kept = kept[0].steps if kept else 0
    for old in checkpoints(folder)[:-keep_last]:
        for path in (old.model, *model_files(old.model)):
            path.unlink(missing_ok=True)
        if old.vecnormalize is not None:
            old.vecnormalize.unlink(missing_ok=True)
            normalization_json(old.vecnormalize).unlink(missing_ok=True)
    # the files of a kill between the writes: statistics, or a safe pair, without their zip
    for orphan in Path(folder).glob("rl_model_*_steps.*"):
        match = re.fullmatch(r"rl_model_(?:vecnormalize_)?(\d+)_steps\.(pkl|json|safetensors)", orphan.name)
        if (
            match
            and int(match.group(1)) < oldest_kept
            and not orphan.with_name(f"rl_model_{match.group(1)}_steps.zip").exists()
        ):
            orphan.unlink(missing_ok=True)


def remove_partial_files(folder: str | Path) -> None:
    """Deletes the temporary files of writes that a kill interrupted."""
    for partial in Path(folder).glob("*.partial.*"):
        partial.unlink(missing_ok=True)


class SigtermStop(BaseCallback):
    """Ends ``learn()`` at the end of the rollout (and its update) in which SIGTERM came (what SLURM, Kubernetes and
    Ray send), so that the save that follows ``learn()`` runs, as after Ctrl-C; :func:`stop_on_sigterm` installs the
    signal's handler. The model's steps are then all steps it was trained on, and a resume continues at a rollout's
    start.

    While a ``learn()`` with this callback runs, the handler only sets a flag. An exception raised from a signal
    handler lands wherever the main thread is: inside tqdm's progress-bar lock it turned the stop into a
    ``RuntimeError`` ("cannot release un-acquired lock") and the run ended unsaved.
    """

    running: ClassVar[bool] = False
    stop_requested: ClassVar[bool] = False

    def _on_training_start(self) -> None:
        SigtermStop.running = True
        SigtermStop.stop_requested = False  # a stop ended an earlier learn() in this process, not this one

    def _on_step(self) -> bool:
        # on-policy algorithms count the rollout's steps in n_steps; the first step of a rollout is 0
        if not SigtermStop.stop_requested or self.locals.get("n_steps", 0) != 0:
            return True
        self.model.num_timesteps -= self.training_env.num_envs  # the step just taken goes into no rollout
        return False

    def _on_training_end(self) -> None:
        SigtermStop.running = False


def stop_on_sigterm() -> None:
    """Makes the first SIGTERM stop training: through :class:`SigtermStop` while a ``learn()`` with it runs, and
    otherwise (setting up, an Optuna search's trials) by raising ``KeyboardInterrupt`` in the main thread, as Ctrl-C
    does. Later SIGTERMs are ignored, so that the save finishes (call :func:`ignore_sigterm` once training is over,
    for the same reason); SIGKILL still ends the process, and atomic checkpoints keep that safe.
    """

    def handler(signum: int, frame: FrameType | None) -> None:
        ignore_sigterm()
        if not SigtermStop.running:
            raise KeyboardInterrupt(f"signal {signum}")
        SigtermStop.stop_requested = True

    signal.signal(signal.SIGTERM, handler)


def ignore_sigterm() -> None:
    """SIGTERM no longer interrupts: for the final save, after training."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
