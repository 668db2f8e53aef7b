"""rl_zoo3 glue for any env: DPPO and ``sb3_dppo.PPO`` registered, resumable runs, and the loader of trained runs.

rl_zoo3 has no plugin hook for algorithms or experiment managers, so :func:`install` adds DPPO to
``rl_zoo3.utils.ALGOS`` (and its Optuna sampler to ``HYPERPARAMS_SAMPLER``), makes ``ppo`` sb3_dppo's PPO
(SB3's, with the ``desired_kl`` option), and swaps in an experiment manager with
:class:`ResumableExperimentManager`'s atomic checkpoints and in-place resumption, and
:class:`TunableExperimentManager`'s Optuna additions (the risk schedule in the search, each trial's worker), on
top of the one it is given (an env package's, which builds its envs).

A *trained model* is a zoo run folder (``logs/dppo/Go2Biped-v0_1``, or ``models/<name>/`` in the same layout:
``<env_id>.zip`` beside ``<env_id>/config.yml``) or a model ``.zip``, inside such a folder or not;
:func:`load_trained` is the one loader of either.
"""

from __future__ import annotations

import json
import os
import pickle
import socket
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import rl_zoo3.hyperparams_opt
import rl_zoo3.train
import rl_zoo3.utils
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_dppo.common.checkpoints import (
    CHECKPOINT_NAME,
    AtomicCheckpointCallback,
    Checkpoint,
    atomic_write,
    ignore_sigterm,
    interrupt_on_sigterm,
    is_complete,
    newest_complete_checkpoint,
    save_checkpoint,
    saved_timesteps,
    vecnormalize_path,
)
from sb3_dppo.common.stages import widen_constant_statistics
from sb3_dppo.dppo import DPPO
from sb3_dppo.ppo import PPO

#: The algorithms of this package by their zoo name; ``ppo`` is SB3's PPO plus the ``desired_kl`` option.
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"dppo": DPPO, "ppo": PPO}


#: The risk measures the DPPO sampler draws from, each with the trial parameter of its ``alpha`` and its range
#: (``neutral`` has none): Wang's alpha (> 0 averse), CVaR's and CPW's eta (CPW is monotone from 0.28 on), and the
#: power distortion's eta (> 0 averse).
RISK_PARAMETER_RANGES: dict[str, tuple[str, float, float] | None] = {
    "neutral": None,
    "wang": ("wang_alpha", -0.5, 0.5),
    "cvar": ("cvar_eta", 0.1, 1.0),
    "cpw": ("cpw_eta", 0.3, 1.0),
    "power": ("power_eta", -0.5, 0.5),
}
#: Ranges of :class:`~sb3_dppo.RiskAdaptiveCallback`'s schedule, sampled when a run's callbacks schedule alpha.
RISK_SCHEDULE_RANGES: dict[str, tuple[float, float]] = {"alpha_0": (-0.25, 0.25), "alpha_T": (-0.5, 0.5)}
#: The trial's user attribute that tells the sampler that alpha follows a sampled RiskAdaptiveCallback schedule.
SCHEDULED_ALPHA = "alpha_scheduled_by"
RISK_ADAPTIVE_CALLBACK = "sb3_dppo.RiskAdaptiveCallback"
#: The names by which a YAML's ``callback`` list can give a RiskAdaptiveCallback.
RISK_ADAPTIVE_CALLBACK_NAMES = (RISK_ADAPTIVE_CALLBACK, "sb3_dppo.common.callbacks.RiskAdaptiveCallback")


def sample_dppo_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Optuna search space for DPPO: PPO's core knobs, the number of quantiles and the risk.

    The risk is a measure of :data:`RISK_PARAMETER_RANGES` with its parameter (``risk_measure`` and ``alpha``),
    unless the trial's :data:`SCHEDULED_ALPHA` attribute says that a RiskAdaptiveCallback schedules Wang's alpha,
    whose ``alpha_0`` and ``alpha_T`` the objective samples (:func:`sample_risk_schedule`).
    """
    n_steps = trial.suggest_categorical("n_steps", [16, 24, 32, 64, 128])
    batch_size = trial.suggest_categorical("batch_size", [256, 512, 1024, 2048])
    if batch_size > n_steps * n_envs:
        batch_size = n_steps * n_envs
    params = {
        "n_steps": n_steps,
        "batch_size": batch_size,
        "gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-4, 2e-2, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [3, 5, 10]),
        "n_quantiles": trial.suggest_categorical("n_quantiles", [16, 32, 64]),
    }
    if SCHEDULED_ALPHA in trial.user_attrs:
        return params
    measure = trial.suggest_categorical("risk_measure", list(RISK_PARAMETER_RANGES))
    parameter = RISK_PARAMETER_RANGES[measure]
    alpha = 0.0 if parameter is None else trial.suggest_float(*parameter)
    return {**params, "risk_measure": measure, "alpha": alpha}


def convert_dppo_params(params: dict[str, Any]) -> dict[str, Any]:
    """DPPO's hyperparameters from the parameters of a trial of :func:`sample_dppo_params` (rl_zoo3's ``--trial-id``);
    a sampled schedule's ``alpha_0`` and ``alpha_T`` are the callback's, not the model's, and are left out."""
    hyperparams = {key: value for key, value in params.items() if key not in RISK_SCHEDULE_RANGES}
    measure = hyperparams.get("risk_measure")
    if measure is not None:
        parameter = RISK_PARAMETER_RANGES[measure]
        hyperparams["alpha"] = 0.0 if parameter is None else hyperparams.pop(parameter[0])
    return hyperparams


def sample_risk_schedule(trial: optuna.Trial) -> dict[str, float]:
    """``alpha_0`` and ``alpha_T`` of RiskAdaptiveCallback's eq. (8), in :data:`RISK_SCHEDULE_RANGES`."""
    return {name: trial.suggest_float(name, low, high) for name, (low, high) in RISK_SCHEDULE_RANGES.items()}


def schedules_alpha(callbacks: Any) -> bool:
    """Whether rl_zoo3's ``callback`` hyperparameter (a name, a ``{name: kwargs}`` dict or a list of them) holds a
    RiskAdaptiveCallback."""
    entries = callbacks if isinstance(callbacks, list) else [] if callbacks is None else [callbacks]
    return any((next(iter(entry)) if isinstance(entry, dict) else entry) in RISK_ADAPTIVE_CALLBACK_NAMES for entry in entries)


def with_risk_schedule(callbacks: Any, schedule: dict[str, float]) -> list[Any]:
    """rl_zoo3's ``callback`` hyperparameter as a list, with ``schedule`` merged into its RiskAdaptiveCallback's
    keyword arguments."""
    entries = callbacks if isinstance(callbacks, list) else [] if callbacks is None else [callbacks]
    updated = []
    for entry in entries:
        name = next(iter(entry)) if isinstance(entry, dict) else entry
        if name in RISK_ADAPTIVE_CALLBACK_NAMES:
            kwargs = (entry[name] or {}) if isinstance(entry, dict) else {}
            entry = {name: {**kwargs, **schedule}}
        updated.append(entry)
    return updated


def register_algorithms() -> None:
    """Adds :data:`ALGORITHMS` to rl_zoo3's ``ALGOS``, and DPPO's Optuna sampler and the converter of its trials to
    rl_zoo3's (idempotent)."""
    rl_zoo3.utils.ALGOS.update(ALGORITHMS)
    rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["dppo"] = sample_dppo_params
    rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER["dppo"] = convert_dppo_params


# -- trained runs ---------------------------------------------------------------------------------------------------


def saved_algorithm(model_path: str | Path) -> str:
    """``"dppo"`` when the zip's saved data has DPPO's ``n_quantiles``, else ``"ppo"``.

    The policy class cannot tell: PPO baselines use sb3_dppo's ``AsymmetricActorCriticPolicy`` too.
    """
    if not Path(model_path).is_file():
        raise FileNotFoundError(f"model file {str(model_path)!r} does not exist")
    with zipfile.ZipFile(model_path) as archive:
        data = json.loads(archive.read("data"))
    return "dppo" if "n_quantiles" in data else "ppo"


def load_vecnormalize(path: str | Path) -> VecNormalize:
    """VecNormalize statistics saved by ``VecNormalize.save`` (a pickle without its VecEnv), frozen for inference:
    ``normalize_obs`` works on its own."""
    with open(path, "rb") as file:
        vec_normalize = pickle.load(file)
    if not isinstance(vec_normalize, VecNormalize):
        raise TypeError(f"{str(path)!r} holds a {type(vec_normalize).__name__}, not VecNormalize statistics")
    vec_normalize.training = False
    return vec_normalize


def checkpoint_vecnormalize_path(zip_path: Path) -> Path | None:
    """``rl_model_vecnormalize_<steps>_steps.pkl`` of a checkpoint ``rl_model_<steps>_steps.zip``, if saved."""
    if not CHECKPOINT_NAME.fullmatch(zip_path.name):
        return None
    stats = vecnormalize_path(zip_path)
    return stats if stats.is_file() else None


def run_env_id(run_dir: Path) -> str | None:
    """The env id of a zoo run folder (the name of its one ``<env_id>/`` folder with a ``config.yml`` or ``args.yml``),
    None when ``run_dir`` is no run folder; raises ``ValueError`` when it holds several."""
    found = (
        sorted(
            path.name
            for path in run_dir.iterdir()
            if path.is_dir() and ((path / "config.yml").is_file() or (path / "args.yml").is_file())
        )
        if run_dir.is_dir()
        else []
    )
    if len(found) > 1:
        raise ValueError(f"{str(run_dir)!r} holds runs of several envs {found}; name the model zip")
    return found[0] if found else None


def _read_yaml(path: Path) -> dict[str, Any]:
    with open(path) as file:
        return dict(yaml.unsafe_load(file) or {})


@dataclass
class TrainedModel:
    """A trained model with what it needs to act: the env settings its run recorded and frozen observation
    normalization. ``env_kwargs`` are as recorded (an env package may know defaults of runs that recorded none)."""

    model: BaseAlgorithm
    env_kwargs: dict[str, Any]
    obs_normalization: VecNormalize | None

    def normalize(self, obs: Any) -> Any:
        """Raw env observations (one or a batch, Box or Dict) as the model saw them in training."""
        return obs if self.obs_normalization is None else self.obs_normalization.normalize_obs(obs)

    def act(self, obs: Any) -> np.ndarray:
        """Deterministic actions for raw observations."""
        return self.model.predict(self.normalize(obs), deterministic=True)[0]


def load_trained(path: str | Path, algo: str | None = None, vecnormalize: str | Path | None = None) -> TrainedModel:
    """A model from a zoo run folder, or a model ``.zip`` inside one or on its own, on the CPU.

    In a run folder (``<run>/<env_id>.zip`` beside ``<run>/<env_id>/``), the env settings are its
    ``config.yml``'s ``env_kwargs`` and the statistics its ``vecnormalize.pkl``; a checkpoint
    ``rl_model_<steps>_steps.zip`` uses its own ``rl_model_vecnormalize_<steps>_steps.pkl``. A zip on its own
    has no settings and no statistics unless ``vecnormalize`` names them (which overrides a run's too).
    The algorithm is ``algo`` (a name of :data:`ALGORITHMS`), else the run's recorded one (``args.yml``), else
    the one the zip's data shows (:func:`saved_algorithm`).
    """
    path = Path(path)
    run_dir = path.parent if path.suffix == ".zip" else path
    env_id = run_env_id(run_dir)
    if path.suffix != ".zip" and env_id is None:
        raise FileNotFoundError(
            f"{str(path)!r} is neither a model .zip nor a zoo run folder (<env_id>.zip beside <env_id>/config.yml)"
        )
    zip_path = path if path.suffix == ".zip" else path / f"{env_id}.zip"
    if not zip_path.is_file():
        raise FileNotFoundError(f"no model at {zip_path}")
    params = run_dir / env_id if env_id is not None else None
    config = _read_yaml(params / "config.yml") if params is not None and (params / "config.yml").is_file() else {}
    args = _read_yaml(params / "args.yml") if params is not None and (params / "args.yml").is_file() else {}
    name = algo or args.get("algo") or saved_algorithm(zip_path)
    if name not in ALGORITHMS:
        raise ValueError(f"algo={name!r} must be one of {sorted(ALGORITHMS)}")
    model = ALGORITHMS[name].load(zip_path, device="cpu")
    if vecnormalize is not None:
        normalization = load_vecnormalize(vecnormalize)
    else:
        stats = (checkpoint_vecnormalize_path(zip_path) or params / "vecnormalize.pkl") if params is not None else None
        normalization = load_vecnormalize(stats) if stats is not None and stats.is_file() else None
    return TrainedModel(model, dict(config.get("env_kwargs") or {}), normalization)


# -- resumable training ---------------------------------------------------------------------------------------------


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


class ResumableExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager, with runs that survive being killed and continue where they stopped.

    Continuing a run (``-i model.zip``) resumes it: ``learn(reset_num_timesteps=False)``, so the step
    count, the alpha schedule (T grows by ``-n``) and the TensorBoard steps go on from the checkpoint,
    and the model keeps its saved ``alpha`` rather than the YAML's; it starts from the checkpoint's own
    VecNormalize statistics.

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
            AtomicCheckpointCallback(
                callback.save_freq,
                callback.save_path,
                save_vecnormalize=True,
                keep_last=self.keep_checkpoints,
                verbose=callback.verbose,
            )
            if isinstance(callback, CheckpointCallback)
            else callback
            for callback in self.callbacks
        ]
        self.callbacks.append(RunRecord(Path(self.params_path)))

    def _maybe_normalize(self, env: VecEnv, eval_env: bool) -> VecEnv:
        """rl_zoo3's, except that continuing from a checkpoint loads that checkpoint's statistics, and that continuing
        widens the entries those statistics saw constant (:func:`widen_constant_statistics`), which matters when the
        run goes on with other env kwargs, e.g. a varying command after a fixed one.

        (rl_zoo3 looks only for ``<env_id>/vecnormalize.pkl`` beside the zip: the run's final statistics,
        or none if the run was cut short, and then it starts fresh ones.)
        """
        stats = checkpoint_vecnormalize_path(Path(self.trained_agent)) if self.continue_training else None
        if stats is None:
            env = super()._maybe_normalize(env, eval_env)
        else:
            print(f"Loading VecNormalize stats of the checkpoint: {stats}")
            env = VecNormalize.load(str(stats), env)
            if eval_env:
                env.training, env.norm_reward = False, False
        if self.continue_training and isinstance(env, VecNormalize):
            widened = widen_constant_statistics(env)
            if widened:
                print(f"Observation entries constant so far, now normalized with variance 1: {widened}")
        return env


class TunableExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager, with DPPO's risk schedule in its Optuna search and a record of who ran each trial.

    With ``-optimize``, every trial records its worker (``worker``: host and process id) as a user attribute, so a
    study shared by several workers (``--storage``, ``--study-name``) shows which ran what. When the run's callbacks
    hold a RiskAdaptiveCallback, which schedules DPPO's alpha, each trial samples its ``alpha_0`` and ``alpha_T``
    (:func:`sample_risk_schedule`) instead of a fixed measure and alpha, and ``--trial-id`` restores them too.
    """

    def objective(self, trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        specified = self.specified_callbacks
        if self.algo != "dppo" or not schedules_alpha(specified):
            return super().objective(trial)
        trial.set_user_attr(SCHEDULED_ALPHA, RISK_ADAPTIVE_CALLBACK)
        self.specified_callbacks = with_risk_schedule(specified, sample_risk_schedule(trial))
        try:
            return super().objective(trial)
        finally:
            self.specified_callbacks = specified

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        if self.storage and self.study_name and self.trial_id and "callback" in hyperparams:
            trial = self.load_trial(self.storage, self.study_name, self.trial_id, convert=False)
            schedule = {name: trial[name] for name in RISK_SCHEDULE_RANGES if name in trial}
            if schedule and schedules_alpha(hyperparams["callback"]):
                hyperparams["callback"] = saved_hyperparams["callback"] = with_risk_schedule(hyperparams["callback"], schedule)
        return hyperparams, saved_hyperparams


def install(
    experiment_manager: type[ExperimentManager] = ExperimentManager,
    keep_checkpoints: int | None = None,
    resume_dir: Path | None = None,
) -> type[ExperimentManager]:
    """Registers :data:`ALGORITHMS` into rl_zoo3 and makes its ``train`` use ``experiment_manager`` (an env
    package's subclass of rl_zoo3's, which builds its envs) with :class:`ResumableExperimentManager` and
    :class:`TunableExperimentManager` on top; returns that class. See :class:`ResumableExperimentManager` for
    ``keep_checkpoints`` and ``resume_dir``."""
    register_algorithms()
    manager = type(
        f"Resumable{experiment_manager.__name__}",
        (ResumableExperimentManager, TunableExperimentManager, experiment_manager),
        {"keep_checkpoints": keep_checkpoints, "resume_dir": resume_dir},
    )
    rl_zoo3.train.ExperimentManager = manager
    return manager


def train(
    argv: list[str],
    experiment_manager: type[ExperimentManager] = ExperimentManager,
    keep_checkpoints: int | None = None,
    resume_dir: Path | None = None,
) -> None:
    """``rl_zoo3 train ARGV`` with :func:`install`'s algorithms and experiment manager; SIGTERM stops it as Ctrl-C
    does, and rl_zoo3 then saves the model."""
    install(experiment_manager, keep_checkpoints, resume_dir)
    interrupt_on_sigterm()
    sys.argv = ["rl_zoo3 train", *argv]
    rl_zoo3.train.train()


def newest_saved_model(run_dir: Path, env_id: str, with_vecnormalize: bool) -> Checkpoint | None:
    """The complete save with the most steps in a zoo run folder: a checkpoint (the final save writes one too), or
    for a run without any, the final model."""
    newest = newest_complete_checkpoint(run_dir, with_vecnormalize)
    final_steps = saved_timesteps(run_dir / f"{env_id}.zip")
    final = Checkpoint(
        final_steps if final_steps is not None else -1, run_dir / f"{env_id}.zip", run_dir / env_id / "vecnormalize.pkl"
    )
    if final.steps >= 0 and is_complete(final, with_vecnormalize) and (newest is None or final.steps > newest.steps):
        return final
    return newest


#: The rl_zoo3 arguments that ``--resume`` carries over from the run's args.yml, as (flag, key).
_RESUMED_ARGS = (
    ("--algo", "algo"),
    ("--env", "env"),
    ("--conf-file", "conf_file"),
    ("-f", "log_folder"),
    ("--seed", "seed"),
    ("--tensorboard-log", "tensorboard_log"),
    ("--save-freq", "save_freq"),
    ("--eval-freq", "eval_freq"),
    ("--eval-episodes", "eval_episodes"),
    ("--n-eval-envs", "n_eval_envs"),
    ("--verbose", "verbose"),
    ("--log-interval", "log_interval"),
    ("--device", "device"),
    ("--num-threads", "num_threads"),
    ("--vec-env", "vec_env"),
)
#: Recorded dicts, passed on as rl_zoo3's ``key:value`` items.
_RESUMED_DICTS = (("--env-kwargs", "env_kwargs"), ("--eval-env-kwargs", "eval_env_kwargs"), ("-params", "hyperparams"))


def resume_arguments(run_dir: Path) -> list[str] | None:
    """rl_zoo3 train arguments that continue the run in ``run_dir`` from its newest complete save to its total steps.

    The total is the T that the run's ``run.json`` recorded at its start, so the alpha schedule and the command
    curriculum keep it; a run from before ``run.json`` uses its ``-n`` (or the YAML's ``n_timesteps`` without one).
    Returns None when the run has already reached it; raises ``FileNotFoundError`` when the folder is not a zoo
    run or holds no complete save, and ``ValueError`` when its total cannot be known.
    """
    env_id = run_env_id(run_dir)
    if env_id is None or not (run_dir / env_id / "args.yml").is_file():
        raise FileNotFoundError(f"--resume {run_dir}: no <env_id>/args.yml, not a zoo run folder")
    args = _read_yaml(run_dir / env_id / "args.yml")
    config = _read_yaml(run_dir / env_id / "config.yml")
    normalized = bool(config.get("normalize"))
    saved = newest_saved_model(run_dir, env_id, with_vecnormalize=normalized)
    if saved is None:
        raise FileNotFoundError(f"--resume {run_dir}: no complete checkpoint (model zip and its statistics)")
    total = read_run_record(run_dir / env_id).get("total_timesteps")
    if total is None:
        if args.get("trained_agent"):
            raise ValueError(
                f"--resume {run_dir}: the run continued {args['trained_agent']} before run.json existed, "
                "so its total steps are unknown; continue it with -i CHECKPOINT -n STEPS"
            )
        total = int(args["n_timesteps"]) if int(args["n_timesteps"]) > 0 else int(config["n_timesteps"])
    if saved.steps >= total:
        return None
    argv = [str(item) for flag, key in _RESUMED_ARGS if args.get(key) not in (None, "") for item in (flag, args[key])]
    argv += ["--progress"] if args.get("progress") else []
    for flag, key in _RESUMED_DICTS:
        if args.get(key):
            argv += [flag, *(f"{name}:{value!r}" for name, value in args[key].items())]
    return [*argv, "-n", str(total - saved.steps), "-i", str(saved.model)]
