"""rl_zoo3 glue for any env: DPPO and ``sb3_dppo.PPO`` registered, and resumable, tunable runs.

rl_zoo3 has no plugin hook for algorithms or experiment managers, so :func:`install` adds DPPO to
``rl_zoo3.utils.ALGOS`` (and its Optuna sampler to ``HYPERPARAMS_SAMPLER``), makes ``ppo`` sb3_dppo's PPO
(SB3's, with the ``desired_kl`` option), and swaps in an experiment manager with
:class:`ResumableExperimentManager`'s atomic checkpoints and in-place resumption, and
:class:`TunableExperimentManager`'s Optuna additions (the risk schedule in the search, each trial's worker), on
top of the one it is given (an env package's, which builds its envs). The run folder itself (its layout, the
loader of trained models, what resumes a run) is :mod:`sb3_dppo.run_folder`'s.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from pathlib import Path
from typing import Any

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
    SigtermStop,
    atomic_write,
    ignore_sigterm,
    save_checkpoint,
    save_model_files,
    save_statistics,
    saved_timesteps,
    stop_on_sigterm,
    vecnormalize_path,
)
from sb3_dppo.common.imports import import_object
from sb3_dppo.common.stages import widen_constant_statistics
from sb3_dppo.run_folder import ALGORITHMS, read_run_record, read_yaml, recorded_config_path, resumed_config_path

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
#: The ``policy_kwargs`` that take a class, which a YAML may give by its import path.
POLICY_CLASS_KWARGS = ("activation_fn", "features_extractor_class", "optimizer_class")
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


def resolve_policy_classes(policy_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` with each class of :data:`POLICY_CLASS_KWARGS` that is given as an import path imported."""
    return {
        key: import_object(value, f"policy_kwargs {key}") if key in POLICY_CLASS_KWARGS and isinstance(value, str) else value
        for key, value in policy_kwargs.items()
    }


def register_algorithms() -> None:
    """Adds :data:`ALGORITHMS` to rl_zoo3's ``ALGOS``, and DPPO's Optuna sampler and the converter of its trials to
    rl_zoo3's (idempotent)."""
    rl_zoo3.utils.ALGOS.update(ALGORITHMS)
    rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["dppo"] = sample_dppo_params
    rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER["dppo"] = convert_dppo_params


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
    run's, and ``command.txt`` gets the resuming command appended. A resume reads the YAML as it is now: where its
    hyperparameters differ from the run's latest record (``config.yml``, or the newest ``config_from_*_steps.yml``),
    they are saved as ``config_from_<steps>_steps.yml`` (the steps it resumed from), and ``command.txt`` and the
    output name the keys that changed.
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

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> tuple[Any, ...]:
        """rl_zoo3's, and the classes of ``policy_kwargs`` (:data:`POLICY_CLASS_KWARGS`) may be import paths, as the
        YAMLs name code: ``activation_fn='sb3_dppo.common.activations.FastELU'``."""
        hyperparams, *rest = super()._preprocess_hyperparams(hyperparams)
        if isinstance(hyperparams.get("policy_kwargs"), dict):
            hyperparams["policy_kwargs"] = resolve_policy_classes(hyperparams["policy_kwargs"])
        return (hyperparams, *rest)

    def _save_config(self, saved_hyperparams: dict[str, Any]) -> None:
        if self.resume_dir is None:
            return super()._save_config(saved_hyperparams)
        params = Path(self.params_path)
        lines = [" ".join(getattr(sys, "orig_argv", sys.argv)), f"# rl_zoo3 train {' '.join(sys.argv[1:])}"]
        latest = recorded_config_path(params)
        recorded = read_yaml(latest)
        changed = sorted(key for key in {**recorded, **saved_hyperparams} if recorded.get(key) != saved_hyperparams.get(key))
        if changed:
            resumed = resumed_config_path(params, saved_timesteps(Path(self.trained_agent)))
            resumed.write_text(yaml.dump(saved_hyperparams))
            lines.append(f"# the hyperparameters differ from {latest.name} in {', '.join(changed)}: {resumed.name} has them")
            print(f"Resuming with hyperparameters that differ from the run's {latest.name} in {', '.join(changed)}")
        with open(params / "command.txt", "a") as f:  # the command, the zoo arguments it gave, what changed
            f.write("".join(f"\n{line}" for line in lines))

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        """rl_zoo3's final save, each file written atomically and with its pickle-free twin, and a step-tagged
        checkpoint beside it, which is what ``--resume`` continues from (the final zip and statistics are complete one
        by one, not as a pair)."""
        print(f"Saving to {self.save_path}")
        save_checkpoint(model, self.save_path, with_vecnormalize=bool(self.normalize))
        save_model_files(model, f"{self.save_path}/{self.env_name}.zip")
        if hasattr(model, "save_replay_buffer") and self.save_replay_buffer:
            model.save_replay_buffer(os.path.join(self.save_path, "replay_buffer.pkl"))
        if self.normalize:
            vec_normalize = model.get_vec_normalize_env()
            assert vec_normalize is not None
            save_statistics(vec_normalize, os.path.join(self.params_path, "vecnormalize.pkl"))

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
        run's total steps and TensorBoard folder are recorded (``run.json``) for ``--resume``; SIGTERM ends ``learn()``
        after the rollout it comes in (:class:`SigtermStop`)."""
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
        self.callbacks += [RunRecord(Path(self.params_path)), SigtermStop()]

    def _maybe_normalize(self, env: VecEnv, eval_env: bool) -> VecEnv:
        """rl_zoo3's, except that continuing from a checkpoint loads that checkpoint's statistics, and that continuing
        widens the entries those statistics saw constant (:func:`widen_constant_statistics`), which matters when the
        run goes on with other env kwargs, e.g. a varying command after a fixed one.

        (rl_zoo3 looks only for ``<env_id>/vecnormalize.pkl`` beside the zip: the run's final statistics,
        or none if the run was cut short, and then it starts fresh ones.)
        """
        stats = _checkpoint_statistics(Path(self.trained_agent)) if self.continue_training else None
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


def _checkpoint_statistics(zip_path: Path) -> Path | None:
    """``rl_model_vecnormalize_<steps>_steps.pkl`` of a checkpoint ``rl_model_<steps>_steps.zip``, if saved."""
    if not CHECKPOINT_NAME.fullmatch(zip_path.name):
        return None
    stats = vecnormalize_path(zip_path)
    return stats if stats.is_file() else None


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
    does, and rl_zoo3 then saves the model (:func:`stop_on_sigterm`)."""
    install(experiment_manager, keep_checkpoints, resume_dir)
    stop_on_sigterm()
    sys.argv = ["rl_zoo3 train", *argv]
    rl_zoo3.train.train()
