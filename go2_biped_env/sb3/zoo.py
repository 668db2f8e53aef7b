"""rl_zoo3 for Go2Biped-v0, with any algorithm: batched training envs, the run's task version, and old runs.

:class:`Go2ExperimentManager` is rl_zoo3's ExperimentManager building Go2Biped-v0 envs as one batched
:class:`~go2_biped_env.vec_env.Go2BipedVecEnv` (``--vec-env`` offers only dummy and subproc) and recording
the task version a run trains on; :func:`install_test_envs` makes the zoo's ``enjoy`` and ``record_video``
build a run's env with the settings and task version it trained on. ``scripts/train.py`` puts them into rl_zoo3, with
sb3_dppo's algorithms and resumable runs (:func:`sb3_dppo.zoo.install`).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rl_zoo3
import rl_zoo3.utils
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from go2_biped_env.core import TASK_VERSION
from go2_biped_env.evaluation import FOUR_LEGGED_START, trained_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env

#: Env ids that train through the batched VecEnv.
BATCHED_ENV_IDS = ("Go2Biped-v0",)
#: Callback paths that YAMLs and runs recorded before the callbacks moved out of scripts/go2_zoo.py, and their
#: importable paths now. Resuming or retraining such a run reads them through :func:`upgrade_callbacks`.
LEGACY_CALLBACKS = {
    "go2_zoo.Go2TrainingCallback": "go2_biped_env.sb3.Go2TrainingCallback",
    "go2_zoo.CommandCurriculum": "go2_biped_env.sb3.CommandCurriculum",
}

Callbacks = str | dict[str, Any] | list[str | dict[str, Any]] | None


def upgrade_callbacks(callbacks: Callbacks) -> Callbacks:
    """rl_zoo3's ``callback`` hyperparameter (a name, a ``{name: kwargs}`` dict, or a list of them) with every
    :data:`LEGACY_CALLBACKS` name replaced by its current path."""
    if isinstance(callbacks, list):
        return [upgrade_callbacks(callback) for callback in callbacks]  # type: ignore[misc]
    if isinstance(callbacks, dict):
        return {LEGACY_CALLBACKS.get(name, name): kwargs for name, kwargs in callbacks.items()}
    if isinstance(callbacks, str):
        return LEGACY_CALLBACKS.get(callbacks, callbacks)
    return callbacks


class Go2ExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager, with Go2Biped-v0 envs built as one batched, monitored VecEnv.

    A Go2Biped run's ``config.yml`` and ``args.yml`` record the ``task_version`` it trains on, and callback
    names of old YAMLs and runs (:data:`LEGACY_CALLBACKS`) are read as their current paths. Each training env
    writes its own monitor file (``0.monitor.csv``, then ``1.monitor.csv`` for a run continued in its folder).
    ``--num-threads N`` gives the batched envs N physics threads too (else one per core), so that runs side by side
    (``scripts/grid.py``) do not each take every core.
    """

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        if "callback" in hyperparams:
            hyperparams["callback"] = saved_hyperparams["callback"] = upgrade_callbacks(hyperparams["callback"])
        if self.env_name.gym_id.startswith("Go2Biped"):
            env_kwargs = {"task_version": TASK_VERSION, **(hyperparams.get("env_kwargs") or {})}
            hyperparams["env_kwargs"] = saved_hyperparams["env_kwargs"] = env_kwargs
            if self.args.env_kwargs is not None:
                self.args.env_kwargs = {"task_version": TASK_VERSION, **self.args.env_kwargs}
        return hyperparams, saved_hyperparams

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        if self.env_name.gym_id not in BATCHED_ENV_IDS:
            return super().create_envs(n_envs, eval_env, no_log)
        unsupported = {
            name: value
            for name, value in (
                ("env_wrapper", self.env_wrapper),
                ("frame_stack", self.frame_stack),
                ("monitor_kwargs", self.monitor_kwargs),
            )
            if value
        }
        if unsupported:
            raise ValueError(f"the batched {self.env_name.gym_id} does not support {unsupported}")
        log_dir = None if eval_env or no_log else self.save_path
        # one monitor file per (re)start of the run in its folder; none overwritten
        monitor = str(len(list(Path(log_dir).glob("*.monitor.csv")))) if log_dir is not None else None
        # rl_zoo3 replaces env_kwargs with the YAML's but leaves eval_env_kwargs as it was: evaluate on the
        # training env's settings, started on four legs as every evaluation is, unless --eval-env-kwargs was given.
        if eval_env and self._eval_env_kwargs_args is not None:
            env_kwargs = self.eval_env_kwargs
        elif eval_env:
            env_kwargs = {**self.env_kwargs, **FOUR_LEGGED_START}
        else:
            env_kwargs = self.env_kwargs
        # --num-threads caps the physics threads as well as torch's (the core count otherwise): runs side by side
        threads = {"n_threads": self.args.num_threads} if getattr(self.args, "num_threads", -1) > 0 else {}
        env = make_go2_vec_env(n_envs, seed=self.seed, **{**threads, **env_kwargs})
        env = VecMonitor(env, filename=os.path.join(log_dir, monitor) if log_dir else None)
        if self.vec_env_wrapper is not None:
            env = self.vec_env_wrapper(env)
        return self._maybe_normalize(env, eval_env)


def with_recorded_env_kwargs(create_test_env: Callable[..., VecEnv]) -> Callable[..., VecEnv]:
    """rl_zoo3's ``create_test_env`` for ``enjoy`` and ``record_video``, building a run's env with the settings it
    trained on: the ``env_kwargs`` of its ``config.yml`` (in ``hyperparams``) under the given ones, and for a
    Go2Biped run recorded without ``task_version`` (before it existed), the version it trained on
    (:func:`trained_env_kwargs`). (rl_zoo3's ``record_video`` passes only ``args.yml``'s, so it built a privileged
    observation run's env without the critic's observations, which its VecNormalize statistics then refused.)"""

    @functools.wraps(create_test_env)
    def create(
        env_id: str,
        *args: Any,
        env_kwargs: dict[str, Any] | None = None,
        hyperparams: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> VecEnv:
        recorded = (hyperparams or {}).get("env_kwargs")
        if recorded:
            env_kwargs = {**recorded, **(env_kwargs or {})}
        if env_id.startswith("Go2Biped"):
            env_kwargs = trained_env_kwargs(env_kwargs)
        return create_test_env(env_id, *args, env_kwargs=env_kwargs, hyperparams=hyperparams, **kwargs)

    create.recorded_env_kwargs = True  # type: ignore[attr-defined]
    return create


def install_test_envs() -> None:
    """Wraps rl_zoo3's ``create_test_env`` with :func:`with_recorded_env_kwargs` (idempotent)."""
    for module in (rl_zoo3, rl_zoo3.utils):  # enjoy imports it from the package, record_video from utils
        if not getattr(module.create_test_env, "recorded_env_kwargs", False):
            module.create_test_env = with_recorded_env_kwargs(module.create_test_env)
