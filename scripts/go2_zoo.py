"""Glue between rl_zoo3, sb3_dppo and Go2Biped-v0: algorithm registration, envs, logging.

rl_zoo3 has no plugin hook for algorithms or VecEnv classes, so :func:`install` adds DPPO to
``rl_zoo3.utils.ALGOS`` (and its Optuna sampler to ``HYPERPARAMS_SAMPLER``), makes ``ppo`` sb3_dppo's
PPO (SB3's, with the ``desired_kl`` option), and swaps in
:class:`Go2ExperimentManager`, which builds Go2Biped envs as one batched
:class:`~go2_biped_env.vec_env.Go2BipedVecEnv` (``--vec-env`` offers only dummy and subproc).
"""

from __future__ import annotations

import functools
import json
import os
import pickle
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import optuna
import yaml
import rl_zoo3.hyperparams_opt
import rl_zoo3.train
import rl_zoo3.utils
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from sb3_dppo.common.checkpoints import (CHECKPOINT_NAME, AtomicCheckpointCallback, Checkpoint, atomic_write,
                                         ignore_sigterm, is_complete, newest_complete_checkpoint, save_checkpoint,
                                         saved_timesteps, vecnormalize_path)

from go2_biped_env.commands import check_velocity_scale
from go2_biped_env.core import TASK_VERSION, TERMINATION_CAUSES
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo import DPPO
from sb3_dppo import PPO as KLAdaptivePPO

#: Env ids that train through the batched VecEnv.
BATCHED_ENV_IDS = ("Go2Biped-v0",)


class Go2TrainingCallback(BaseCallback):
    """Logs, at each rollout end, what Go2Biped's infos say about the last rollout.

    - ``go2/reward/<term>``: mean weighted value of each reward term per step;
    - ``go2/termination_rate``: episodes ended by a crash per episode ended, and
      ``go2/termination/<cause>``: the share of each cause among all ended episodes;
    - ``go2/tracking_error_x`` and ``_y``: RMS velocity error in the heading frame;
    - ``go2/upright_fraction``: fraction of steps with the robot upright.
    """

    def _on_rollout_start(self) -> None:
        self._terms: dict[str, list[float]] = defaultdict(list)
        self._causes: dict[str, int] = defaultdict(int)
        self._episodes = 0
        self._errors: list[np.ndarray] = []
        self._upright: list[bool] = []

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"]):
            if "reward_terms" not in info:
                continue
            for name, value in info["reward_terms"].items():
                self._terms[name].append(value)
            self._errors.append(info["tracking_error"])
            self._upright.append(info["is_upright"])
            if done:
                self._episodes += 1
                if info["termination"] is not None:
                    self._causes[info["termination"]] += 1
        return True

    def _on_rollout_end(self) -> None:
        if not self._errors:
            return
        for name, values in self._terms.items():
            self.logger.record(f"go2/reward/{name}", float(np.mean(values)))
        errors = np.asarray(self._errors)
        self.logger.record("go2/tracking_error_x", float(np.sqrt(np.mean(errors[:, 0] ** 2))))
        self.logger.record("go2/tracking_error_y", float(np.sqrt(np.mean(errors[:, 1] ** 2))))
        self.logger.record("go2/upright_fraction", float(np.mean(self._upright)))
        if self._episodes:
            self.logger.record("go2/termination_rate", sum(self._causes.values()) / self._episodes)
            for cause in TERMINATION_CAUSES:
                self.logger.record(f"go2/termination/{cause}", self._causes[cause] / self._episodes)


class CommandCurriculum(BaseCallback):
    """Widens the command velocity ranges during training: ``start_scale`` of them at t = 0, all of them from
    t = ``ramp_fraction`` T on, linearly in between.

    T is ``total_timesteps``, or else the run's total steps as SB3 counts them (which grow at each resume
    with ``-n``: pass the first run's T to keep the ramp where it was, as for the alpha schedule). At the
    training start and at each rollout start it calls the envs' ``set_command_velocity_scale``, which scales
    (vx, vy, wyaw) of the commands sampled after it (the first ones, drawn before training starts, are full
    range), and it logs ``go2/command_velocity_scale``. ``scripts/evaluate.py`` fixes its commands; the zoo's
    EvalCallback samples the full ranges.
    """

    def __init__(self, start_scale: float = 0.25, ramp_fraction: float = 0.5, total_timesteps: int | None = None,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        if not 0.0 < ramp_fraction <= 1.0:
            raise ValueError(f"ramp_fraction={ramp_fraction!r} must be in (0, 1]")
        if total_timesteps is not None and total_timesteps < 1:
            raise ValueError(f"total_timesteps={total_timesteps!r} must be >= 1")
        self.start_scale = check_velocity_scale(start_scale)
        self.ramp_fraction, self.total_timesteps = ramp_fraction, total_timesteps

    def scale(self, num_timesteps: int, total_timesteps: int) -> float:
        """The velocity scale at step ``num_timesteps`` of ``total_timesteps``."""
        progress = min(1.0, num_timesteps / (self.ramp_fraction * total_timesteps))
        return self.start_scale + (1.0 - self.start_scale) * progress

    def _apply(self) -> float:
        scale = self.scale(self.model.num_timesteps, self.total_timesteps or self.model._total_timesteps)
        self.training_env.env_method("set_command_velocity_scale", scale)
        return scale

    def _on_training_start(self) -> None:
        self._apply()

    def _on_rollout_start(self) -> None:
        self.logger.record("go2/command_velocity_scale", self._apply())

    def _on_step(self) -> bool:
        return True


class _Resuming:
    """A view of ``model`` whose ``learn()`` continues the step count; the model itself is untouched.

    (Setting ``model.learn`` on the instance instead would put it in the model's ``__dict__``, which
    ``save()`` pickles: every checkpoint of a resumed run failed on it.)
    """

    def __init__(self, model: BaseAlgorithm) -> None:
        self._model = model

    def learn(self, *args: Any, **kwargs: Any) -> BaseAlgorithm:
        return self._model.learn(*args, reset_num_timesteps=False, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._model, name)


class Go2ExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager, with Go2Biped-v0 envs built as one batched, monitored VecEnv.

    Continuing a run (``-i model.zip``) resumes it: ``learn(reset_num_timesteps=False)``, so the step
    count, the alpha schedule (T grows by ``-n``) and the TensorBoard steps go on from the checkpoint,
    and the model keeps its saved ``alpha`` rather than the YAML's.

    Checkpoints (``--save-freq``) and the final save are atomic, and only the newest ``keep_checkpoints``
    checkpoints stay on disk (the EvalCallback's ``best_model.zip`` is separate). With ``resume_dir`` set
    (``scripts/train.py --resume``), the run writes into that folder instead of a new one: its checkpoints,
    a new monitor file, and the same TensorBoard run; its ``config.yml`` and ``args.yml`` stay the first
    run's, and ``command.txt`` gets the resuming command appended.
    """

    #: Checkpoints kept on disk (None: all); set by :func:`install`.
    keep_checkpoints: int | None = None
    #: The run folder that this run continues in place; set by :func:`install`.
    resume_dir: Path | None = None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.resume_dir is not None:
            self.save_path = str(self.resume_dir)
            self.params_path = f"{self.save_path}/{self.env_name}"

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """rl_zoo3's, with ``task_version`` in a Go2Biped run's env settings, so that its config.yml and args.yml
        record the task it trains on even when a YAML or ``--env-kwargs`` leaves it out."""
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        if self.env_name.gym_id.startswith("Go2Biped"):
            env_kwargs = {"task_version": TASK_VERSION, **(hyperparams.get("env_kwargs") or {})}
            hyperparams["env_kwargs"] = saved_hyperparams["env_kwargs"] = env_kwargs
            if self.args.env_kwargs is not None:
                self.args.env_kwargs = {"task_version": TASK_VERSION, **self.args.env_kwargs}
        return hyperparams, saved_hyperparams

    def _save_config(self, saved_hyperparams: dict[str, Any]) -> None:
        if self.resume_dir is None:
            return super()._save_config(saved_hyperparams)
        with open(Path(self.params_path) / "command.txt", "a") as f:  # the command, and the zoo arguments it gave
            f.write(f"\n{' '.join(getattr(sys, 'orig_argv', sys.argv))}\n# rl_zoo3 train {' '.join(sys.argv[1:])}")

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        """rl_zoo3's final save, each file written atomically, and a step-tagged checkpoint pair beside it, which is
        what ``--resume`` continues from (the final zip and statistics are complete one by one, not as a pair)."""
        print(f"Saving to {self.save_path}")
        save_checkpoint(model, self.save_path, with_vecnormalize=bool(self.normalize))
        atomic_write(model.save, f"{self.save_path}/{self.env_name}.zip")
        if hasattr(model, "save_replay_buffer") and self.save_replay_buffer:
            model.save_replay_buffer(os.path.join(self.save_path, "replay_buffer.pkl"))
        if self.normalize:
            vec_normalize = model.get_vec_normalize_env()
            assert vec_normalize is not None
            atomic_write(vec_normalize.save, os.path.join(self.params_path, "vecnormalize.pkl"))

    def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
        model = super()._load_pretrained_agent({k: v for k, v in hyperparams.items() if k != "alpha"}, env)
        record = read_run_record(Path(self.params_path)) if self.resume_dir is not None else {}
        if record.get("tensorboard"):  # go on in this run's own TensorBoard folder, not the newest of its algorithm
            formats = ["stdout", "tensorboard"] if self.verbose >= 1 else ["tensorboard"]
            model.set_logger(configure(record["tensorboard"], formats))
        return model

    def learn(self, model: BaseAlgorithm) -> None:
        try:
            super().learn(_Resuming(model) if self.continue_training else model)  # type: ignore[arg-type]
        finally:
            ignore_sigterm()  # the final save runs next, and must finish

    def create_callbacks(self) -> None:
        """rl_zoo3's callbacks; ``--save-freq`` checkpoints are atomic and save the VecNormalize statistics too; the
        run's total steps and TensorBoard folder are recorded (``run.json``) for ``--resume``."""
        super().create_callbacks()
        self.callbacks = [
            AtomicCheckpointCallback(callback.save_freq, callback.save_path, save_vecnormalize=True,
                                     keep_last=self.keep_checkpoints, verbose=callback.verbose)
            if isinstance(callback, CheckpointCallback) else callback
            for callback in self.callbacks
        ]
        self.callbacks.append(RunRecord(Path(self.params_path)))

    def _maybe_normalize(self, env: VecEnv, eval_env: bool) -> VecEnv:
        """rl_zoo3's, except that continuing from a checkpoint loads that checkpoint's statistics.

        (rl_zoo3 looks only for ``<env_id>/vecnormalize.pkl`` beside the zip: the run's final statistics,
        or none if the run was cut short, and then it starts fresh ones.)
        """
        stats = checkpoint_vecnormalize_path(Path(self.trained_agent)) if self.continue_training else None
        if stats is None:
            return super()._maybe_normalize(env, eval_env)
        print(f"Loading VecNormalize stats of the checkpoint: {stats}")
        env = VecNormalize.load(str(stats), env)
        if eval_env:
            env.training, env.norm_reward = False, False
        return env

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        if self.env_name.gym_id not in BATCHED_ENV_IDS:
            return super().create_envs(n_envs, eval_env, no_log)
        unsupported = {name: value for name, value in (("env_wrapper", self.env_wrapper),
                                                       ("frame_stack", self.frame_stack),
                                                       ("monitor_kwargs", self.monitor_kwargs)) if value}
        if unsupported:
            raise ValueError(f"the batched {self.env_name.gym_id} does not support {unsupported}")
        log_dir = None if eval_env or no_log else self.save_path
        monitor = "0"
        if log_dir is not None and self.resume_dir is not None:  # one monitor file per (re)start; none overwritten
            monitor = str(len(list(Path(log_dir).glob("*.monitor.csv"))))
        # rl_zoo3 replaces env_kwargs with the YAML's but leaves eval_env_kwargs as it was: evaluate on the
        # training env's settings, started on four legs as every evaluation is, unless --eval-env-kwargs was given.
        if eval_env and self._eval_env_kwargs_args is not None:
            env_kwargs = self.eval_env_kwargs
        elif eval_env:
            env_kwargs = {**self.env_kwargs, "upright_start_fraction": 0.0}
        else:
            env_kwargs = self.env_kwargs
        env = make_go2_vec_env(n_envs, seed=self.seed, **env_kwargs)
        env = VecMonitor(env, filename=os.path.join(log_dir, monitor) if log_dir else None)
        if self.vec_env_wrapper is not None:
            env = self.vec_env_wrapper(env)
        return self._maybe_normalize(env, eval_env)


def sample_dppo_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Optuna search space for DPPO: PPO's core knobs plus the distributional ones."""
    n_steps = trial.suggest_categorical("n_steps", [16, 24, 32, 64, 128])
    batch_size = trial.suggest_categorical("batch_size", [256, 512, 1024, 2048])
    if batch_size > n_steps * n_envs:
        batch_size = n_steps * n_envs
    return {
        "n_steps": n_steps,
        "batch_size": batch_size,
        "gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-4, 2e-2, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [3, 5, 10]),
        "alpha": trial.suggest_float("alpha", -0.5, 0.5),
        "n_quantiles": trial.suggest_categorical("n_quantiles", [16, 32, 64]),
    }


def with_recorded_task_version(create_test_env: Callable[..., VecEnv]) -> Callable[..., VecEnv]:
    """rl_zoo3's ``create_test_env`` for ``enjoy`` and ``record_video``, building a Go2Biped env of a run recorded
    without ``task_version`` (before it existed) as version 1, the task it trained on."""

    @functools.wraps(create_test_env)
    def create(env_id: str, *args: Any, env_kwargs: dict[str, Any] | None = None, **kwargs: Any) -> VecEnv:
        if env_id.startswith("Go2Biped"):
            env_kwargs = {"task_version": 1, **(env_kwargs or {})}
        return create_test_env(env_id, *args, env_kwargs=env_kwargs, **kwargs)

    create.recorded_task_version = True  # type: ignore[attr-defined]
    return create


def install(keep_checkpoints: int | None = None, resume_dir: Path | None = None) -> None:
    """Registers DPPO and the Go2 experiment manager into rl_zoo3 (idempotent); see :class:`Go2ExperimentManager`
    for ``keep_checkpoints`` and ``resume_dir``, and :func:`with_recorded_task_version` for the zoo's test envs."""
    rl_zoo3.utils.ALGOS["dppo"] = DPPO
    rl_zoo3.utils.ALGOS["ppo"] = KLAdaptivePPO  # SB3's PPO, plus the desired_kl option that DPPO has
    rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["dppo"] = sample_dppo_params
    Go2ExperimentManager.keep_checkpoints = keep_checkpoints
    Go2ExperimentManager.resume_dir = resume_dir
    rl_zoo3.train.ExperimentManager = Go2ExperimentManager
    for module in (rl_zoo3, rl_zoo3.utils):  # enjoy imports it from the package, record_video from utils
        if not getattr(module.create_test_env, "recorded_task_version", False):
            module.create_test_env = with_recorded_task_version(module.create_test_env)


class RunRecord(BaseCallback):
    """Writes ``<env_id>/run.json`` at the training start: the run's total steps T (``learn()``'s, which counts a
    warm start's steps too) and its TensorBoard folder, which ``--resume`` continues."""

    def __init__(self, params_path: Path) -> None:
        super().__init__()
        self.path = params_path / "run.json"

    def _on_training_start(self) -> None:
        record = {"total_timesteps": int(self.model._total_timesteps), "tensorboard": self.logger.get_dir()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(lambda path: Path(path).write_text(json.dumps(record, indent=1)), self.path)

    def _on_step(self) -> bool:
        return True


def read_run_record(params_path: Path) -> dict[str, Any]:
    """The run's ``run.json`` (see :class:`RunRecord`), or {} for a run recorded before it existed."""
    path = params_path / "run.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def newest_saved_model(run_dir: Path, env_id: str, with_vecnormalize: bool) -> Checkpoint | None:
    """The complete save with the most steps in a zoo run folder: a checkpoint (the final save writes one too), or
    for a run without any, the final model."""
    newest = newest_complete_checkpoint(run_dir, with_vecnormalize)
    final_steps = saved_timesteps(run_dir / f"{env_id}.zip")
    final = Checkpoint(final_steps if final_steps is not None else -1, run_dir / f"{env_id}.zip",
                       run_dir / env_id / "vecnormalize.pkl")
    if final.steps >= 0 and is_complete(final, with_vecnormalize) and (newest is None or final.steps > newest.steps):
        return final
    return newest


#: The rl_zoo3 arguments that ``--resume`` carries over from the run's args.yml, as (flag, key).
_RESUMED_ARGS = (("--algo", "algo"), ("--env", "env"), ("--conf-file", "conf_file"), ("-f", "log_folder"),
                 ("--seed", "seed"), ("--tensorboard-log", "tensorboard_log"), ("--save-freq", "save_freq"),
                 ("--eval-freq", "eval_freq"), ("--eval-episodes", "eval_episodes"), ("--n-eval-envs", "n_eval_envs"),
                 ("--verbose", "verbose"), ("--log-interval", "log_interval"), ("--device", "device"),
                 ("--num-threads", "num_threads"), ("--vec-env", "vec_env"))
#: Recorded dicts, passed on as rl_zoo3's ``key:value`` items.
_RESUMED_DICTS = (("--env-kwargs", "env_kwargs"), ("--eval-env-kwargs", "eval_env_kwargs"), ("-params", "hyperparams"))


def resume_arguments(run_dir: Path, env_id: str = "Go2Biped-v0") -> list[str] | None:
    """rl_zoo3 train arguments that continue the run in ``run_dir`` from its newest complete save to its total steps.

    The total is the T that the run's ``run.json`` recorded at its start, so the alpha schedule and the command
    curriculum keep it; a run from before ``run.json`` uses its ``-n`` (or the YAML's ``n_timesteps`` without one).
    Returns None when the run has already reached it; raises ``FileNotFoundError`` when the folder is not a zoo
    run or holds no complete save, and ``ValueError`` when its total cannot be known.
    """
    args_path = run_dir / env_id / "args.yml"
    if not args_path.is_file():
        raise FileNotFoundError(f"--resume {run_dir}: no {env_id}/args.yml, not a zoo run folder of {env_id}")
    with open(args_path) as f:
        args = dict(yaml.unsafe_load(f))
    with open(run_dir / env_id / "config.yml") as f:
        config = dict(yaml.unsafe_load(f))
    normalized = bool(config.get("normalize"))
    saved = newest_saved_model(run_dir, env_id, with_vecnormalize=normalized)
    if saved is None:
        raise FileNotFoundError(f"--resume {run_dir}: no complete checkpoint (model zip and its statistics)")
    total = read_run_record(run_dir / env_id).get("total_timesteps")
    if total is None:
        if args.get("trained_agent"):
            raise ValueError(f"--resume {run_dir}: the run continued {args['trained_agent']} before run.json existed, "
                             "so its total steps are unknown; continue it with -i CHECKPOINT -n STEPS")
        total = int(args["n_timesteps"]) if int(args["n_timesteps"]) > 0 else int(config["n_timesteps"])
    if saved.steps >= total:
        return None
    argv = [str(item) for flag, key in _RESUMED_ARGS if args.get(key) not in (None, "")
            for item in (flag, args[key])]
    argv += ["--progress"] if args.get("progress") else []
    for flag, key in _RESUMED_DICTS:
        if args.get(key):
            argv += [flag, *(f"{name}:{value!r}" for name, value in args[key].items())]
    return argv + ["-n", str(total - saved.steps), "-i", str(saved.model)]


@dataclass
class TrainedPolicy:
    """A trained model with what it needs to act: its env settings and frozen observation normalization."""

    model: BaseAlgorithm
    env_kwargs: dict[str, Any]
    obs_normalization: VecNormalize | None

    def normalize(self, obs: Any) -> Any:
        """Raw env observations (one or a batch, Box or Dict) as the model saw them in training."""
        return obs if self.obs_normalization is None else self.obs_normalization.normalize_obs(obs)

    def act(self, obs: Any) -> np.ndarray:
        """Deterministic actions for raw observations."""
        return self.model.predict(self.normalize(obs), deterministic=True)[0]


def checkpoint_vecnormalize_path(zip_path: Path) -> Path | None:
    """``rl_model_vecnormalize_<steps>_steps.pkl`` of a checkpoint ``rl_model_<steps>_steps.zip``, if saved."""
    if not CHECKPOINT_NAME.fullmatch(zip_path.name):
        return None
    stats = vecnormalize_path(zip_path)
    return stats if stats.is_file() else None


def load_trained(path: str | Path, env_id: str = "Go2Biped-v0") -> TrainedPolicy:
    """A model from a zoo run folder (``logs/dppo/Go2Biped-v0_1``) or a model ``.zip`` inside one.

    The algorithm (DPPO or PPO) is read from the file; env settings and VecNormalize statistics come
    from the run's ``<env_id>/config.yml`` and ``<env_id>/vecnormalize.pkl`` when present. Settings
    without a ``task_version`` (runs from before it existed, or a bare zip) get version 1, the task they
    trained on (see :data:`go2_biped_env.core.TASK_REVISIONS`). A
    checkpoint ``rl_model_<steps>_steps.zip`` uses its own ``rl_model_vecnormalize_<steps>_steps.pkl``.
    """
    path = Path(path)
    zip_path = path if path.suffix == ".zip" else path / f"{env_id}.zip"
    if not zip_path.is_file():
        raise FileNotFoundError(f"no model at {zip_path}")
    run_dir = zip_path.parent
    data, _, _ = load_from_zip_file(zip_path, load_data=True, device="cpu")
    algo = DPPO if "n_quantiles" in data else PPO
    model = algo.load(zip_path, device="cpu")
    config_path = run_dir / env_id / "config.yml"
    env_kwargs: dict[str, Any] = {}
    if config_path.is_file():
        with open(config_path) as f:
            env_kwargs = dict(dict(yaml.unsafe_load(f)).get("env_kwargs") or {})
    # A run recorded before task versions existed trained under version 1's defaults.
    env_kwargs.setdefault("task_version", 1)
    stats = checkpoint_vecnormalize_path(zip_path) or run_dir / env_id / "vecnormalize.pkl"
    normalization = None
    if stats.is_file():
        with open(stats, "rb") as f:
            normalization = pickle.load(f)  # a VecNormalize without its venv: normalize_obs works on its own
        normalization.training = False
    return TrainedPolicy(model, env_kwargs, normalization)
