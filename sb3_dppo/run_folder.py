"""Trained runs on disk: the run folder's layout, its safe loading, its conversion, and what resumes it.

A *trained model* is an rl_zoo3 run folder (``logs/dppo/Go2Biped-v0_1``, or ``models/<name>/`` in the same
layout) or one model inside such a folder or on its own::

    <run>/<env_id>.zip                 the model, SB3's format (pickles inside)
    <run>/<env_id>.safetensors, .json  the same model in the pickle-free format (sb3_dppo.safe_format)
    <run>/<env_id>/config.yml          the hyperparameters and env kwargs the run trained with (rl_zoo3's)
    <run>/<env_id>/config_from_<steps>_steps.yml
                                       those of a resume from <steps> whose YAML had changed, in effect after it
    <run>/<env_id>/args.yml            the command-line arguments (the algorithm's name among them)
    <run>/<env_id>/vecnormalize.pkl    the observation statistics (a pickle), and vecnormalize.json (safe)
    <run>/<env_id>/run.json            the run's total steps and TensorBoard folder, which --resume continues
    <run>/rl_model_<steps>_steps.*     checkpoints: the model files, and rl_model_vecnormalize_<steps>_steps.*

:func:`load_trained` is the one loader of any of these. It reads the pickle-free files and refuses to unpickle
unless asked (``allow_pickle=True``): unpickling a file can run any code its author chose. The YAML files are read
with a loader that builds plain data only (rl_zoo3 writes ordered dicts and tuples, and nothing else is accepted).
:func:`convert_run` writes the pickle-free files of a run that has only the zip and the pickle.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import re
import shutil
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo.common.callbacks import OnlineRiskRule
from sb3_dppo.common.checkpoints import (
    CHECKPOINT_NAME,
    Checkpoint,
    atomic_write,
    checkpoints,
    is_complete,
    newest_complete_checkpoint,
    normalization_json,
    saved_gave_up,
    saved_timesteps,
    vecnormalize_path,
)
from sb3_dppo.common.risk_conditioning import conditioned_observations
from sb3_dppo.common.scalar_logs import read_scalars, write_scalars_csv
from sb3_dppo.common.stages import recorded_stages, stage_index, staged_env_kwargs
from sb3_dppo.dppo import DPPO
from sb3_dppo.ppo import PPO
from sb3_dppo.safe_format import has_model_files, load_model, load_normalization, model_files, save_model, save_normalization

#: The algorithms of this package by the name a run records (``args.yml``'s ``algo``); ``ppo`` is SB3's PPO plus
#: the ``desired_kl`` option.
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"dppo": DPPO, "ppo": PPO}


#: The help of the scripts' ``--allow-pickle``.
ALLOW_PICKLE_HELP = (
    "load a model or statistics that exist only as pickles (an SB3 zip, vecnormalize.pkl): unpickling runs any "
    "code the file's author chose, so allow it only for files you trust"
)


class PickleRefusedError(PermissionError):
    """Loading would unpickle a file, which can run any code, and the caller did not allow it."""


class _DataLoader(yaml.SafeLoader):
    """YAML's safe loader, plus the two Python tags that rl_zoo3's ``config.yml`` uses: an ordered dict (read as
    a dict) and a tuple. Any other tag is refused."""


_DataLoader.add_constructor(
    "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
    lambda loader, node: dict(*loader.construct_sequence(node, deep=True)),  # OrderedDict(pairs): one argument
)
_DataLoader.add_constructor(
    "tag:yaml.org,2002:python/tuple", lambda loader, node: tuple(loader.construct_sequence(node, deep=True))
)


def read_yaml(path: Path) -> dict[str, Any]:
    """A run's ``config.yml`` or ``args.yml`` as plain data."""
    with open(path) as file:
        try:
            return dict(yaml.load(file, Loader=_DataLoader) or {})
        except yaml.constructor.ConstructorError as error:
            raise ValueError(f"{path}: holds a YAML tag that is not plain data: {error.problem}") from error


#: The record of a resume from ``<steps>`` whose YAML had changed (written by :mod:`sb3_dppo.zoo`'s resume).
RESUMED_CONFIG = re.compile(r"config_from_(\d+)_steps\.yml")


def resumed_config_path(params: Path, steps: int) -> Path:
    """Where a resume from ``steps`` records hyperparameters that differ from the run's latest record."""
    return params / f"config_from_{steps}_steps.yml"


def recorded_config(params: Path, steps: int | None = None) -> dict[str, Any]:
    """The hyperparameters a run trained with after ``steps`` env steps (its latest when ``steps`` is None): those of
    the newest ``config_from_<s>_steps.yml`` with s < ``steps``, which a resume from s with a changed YAML wrote, else
    ``config.yml``'s; empty when ``params`` has no ``config.yml``."""
    return read_yaml(path) if (path := recorded_config_path(params, steps)) is not None else {}


def recorded_config_path(params: Path, steps: int | None = None) -> Path | None:
    """The file of :func:`recorded_config`, None when ``params`` has no ``config.yml``."""
    resumes = sorted(
        (int(match[1]), path)
        for path in params.glob("config_from_*_steps.yml")
        if (match := RESUMED_CONFIG.fullmatch(path.name))
    )
    in_effect = [path for start, path in resumes if steps is None or start < steps]
    if in_effect:
        return in_effect[-1]
    return params / "config.yml" if (params / "config.yml").is_file() else None


def saved_algorithm(model_path: str | Path) -> str:
    """``"dppo"`` when the model's saved hyperparameters have DPPO's ``n_quantiles``, else ``"ppo"`` (read from the
    safe JSON, or from the zip's ``data``, a JSON document whose pickled entries stay unread).

    The policy class cannot tell: PPO baselines use sb3_dppo's ``AsymmetricActorCriticPolicy`` too.
    """
    model_path = Path(model_path)
    json_path = model_files(model_path)[1]
    if json_path.is_file():
        return "dppo" if "n_quantiles" in json.loads(json_path.read_text()).get("data", {}) else "ppo"
    if not model_path.is_file():
        raise FileNotFoundError(f"model file {str(model_path)!r} does not exist")
    with zipfile.ZipFile(model_path) as archive:
        data = json.loads(archive.read("data"))
    return "dppo" if "n_quantiles" in data else "ppo"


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
        raise ValueError(f"{str(run_dir)!r} holds runs of several envs {found}; name the model file")
    return found[0] if found else None


def _refuse(pickle_path: Path, safe: str, run: Path) -> PickleRefusedError:
    return PickleRefusedError(
        f"{pickle_path} is a pickle, and unpickling a file can run any code its author chose; the pickle-free "
        f"{safe} is missing. For a model you trust, convert it once (python scripts/convert_model.py {run}), "
        "or load it with --allow-pickle (allow_pickle=True)"
    )


def load_statistics(path: Path, allow_pickle: bool = False) -> VecNormalize:
    """Observation statistics, frozen for inference: ``<name>.json`` (safe) when it exists beside ``path``, else the
    ``VecNormalize.save`` pickle ``path`` itself, which needs ``allow_pickle``."""
    safe = normalization_json(path)
    if safe.is_file():
        return load_normalization(safe)
    if path.suffix == ".json" or not path.is_file():
        raise FileNotFoundError(f"no statistics at {path}")
    if not allow_pickle:
        raise _refuse(path, safe.name, path.parent)
    with open(path, "rb") as file:
        vec_normalize = pickle.load(file)  # the caller allowed it
    if not isinstance(vec_normalize, VecNormalize):
        raise TypeError(f"{str(path)!r} holds a {type(vec_normalize).__name__}, not VecNormalize statistics")
    vec_normalize.training = False
    return vec_normalize


def _statistics_of(model_path: Path, params: Path | None) -> Path | None:
    """The statistics that belong to a model file: a checkpoint's own, else the run's final ones (None if none)."""
    candidates = []
    if CHECKPOINT_NAME.fullmatch(model_path.with_suffix(".zip").name):
        candidates.append(vecnormalize_path(model_path.with_suffix(".zip")))
    elif params is not None:
        candidates.append(params / "vecnormalize.pkl")
    return next((path for path in candidates if path.is_file() or normalization_json(path).is_file()), None)


@dataclass
class TrainedModel:
    """A trained model with what it needs to act: the env settings its run recorded and frozen observation
    normalization. ``env_kwargs`` are as recorded (an env package may know defaults of runs that recorded none),
    updated by the settings of the stage the model was in when its run trains in stages (:class:`sb3_dppo.EnvStages`).

    A risk-conditioned model (DPPO with ``alpha_range``, :mod:`sb3_dppo.common.risk_conditioning`) reads its risk
    parameter as its last observation entry: set ``alpha`` to deploy it at one, and :meth:`act` appends it to the
    env's observations (before the normalization when the run normalized it, after it otherwise). Or set
    ``alpha_rule`` (:class:`sb3_dppo.common.callbacks.OnlineRiskRule`, eq. (8) at the end of training): each state
    then gets the alpha that the rule sets from the CV of the model's own predicted quantiles there, the critic
    reading the rule's risk-neutral ``alpha_0``; :attr:`rule_alphas` and :attr:`rule_cvs` keep what it set and read.
    """

    model: BaseAlgorithm
    env_kwargs: dict[str, Any]
    obs_normalization: VecNormalize | None
    alpha: float | None = None
    alpha_rule: OnlineRiskRule | None = None
    rule_alphas: list[float] = field(default_factory=list)
    rule_cvs: list[float] = field(default_factory=list)

    @property
    def alpha_range(self) -> tuple[float, float] | None:
        """The range of alpha a risk-conditioned model trained over; None for any other model."""
        return getattr(self.model, "alpha_range", None)

    def normalize(self, obs: Any) -> Any:
        """Raw env observations (one or a batch, Box or Dict) as the model saw them in training, with alpha appended
        for a risk-conditioned model."""
        normalization = self.obs_normalization
        if self.alpha_range is None:
            return obs if normalization is None else normalization.normalize_obs(obs)
        if self.alpha is None and self.alpha_rule is None:
            raise ValueError(
                f"the model is risk-conditioned (alpha_range={self.alpha_range!r}): set the alpha to act with "
                "(TrainedModel.alpha or alpha_rule, scripts' --alpha)"
            )
        batch = obs if not isinstance(obs, dict) else next(iter(obs.values()))
        single = np.ndim(batch) == 1
        if single:
            obs = {key: value[None] for key, value in obs.items()} if isinstance(obs, dict) else obs[None]
        rows = np.shape(batch)[0] if not single else 1
        alphas = self._rule(obs, rows) if self.alpha_rule is not None else np.full(rows, self.alpha, dtype=np.float32)
        normalized = conditioned_observations(obs, alphas, self.model.observation_space, normalization)
        if single:
            return {key: value[0] for key, value in normalized.items()} if isinstance(normalized, dict) else normalized[0]
        return normalized

    def _rule(self, obs: Any, rows: int) -> np.ndarray:
        """Each row's alpha by ``alpha_rule``, from the quantiles that the critic predicts at the rule's ``alpha_0``."""
        neutral = np.full(rows, self.alpha_rule.alpha_0, dtype=np.float32)
        critic_obs = conditioned_observations(obs, neutral, self.model.observation_space, self.obs_normalization)
        with th.no_grad():
            quantiles = self.model.policy.predict_quantiles(self.model.policy.obs_to_tensor(critic_obs)[0]).cpu().numpy()
        alphas, cvs = self.alpha_rule.batch(quantiles)
        self.rule_alphas.extend(alphas.tolist())
        self.rule_cvs.extend(cvs.tolist())
        return alphas.astype(np.float32)

    def act(self, obs: Any) -> np.ndarray:
        """Deterministic actions for raw observations."""
        return self.model.predict(self.normalize(obs), deterministic=True)[0]

    def fingerprint(self) -> str:
        """A SHA-256 digest of what decides this model's actions: the policy (its modules and weights), the frozen
        observation statistics, the env settings and the alpha. Loads of the same files give the same digest;
        a change to any of these gives another (settings that ``repr`` prints with an address never match)."""
        digest = hashlib.sha256(repr(self.model.policy).encode())
        for name, tensor in sorted(self.model.policy.state_dict().items()):
            array = tensor.detach().cpu().numpy()
            digest.update(f"{name}{array.dtype}{array.shape}".encode())
            digest.update(np.ascontiguousarray(array).tobytes())
        normalization = self.obs_normalization
        if normalization is not None:
            statistics = normalization.obs_rms
            for key, rms in sorted(statistics.items()) if isinstance(statistics, dict) else [("", statistics)]:
                digest.update(key.encode())
                digest.update(np.asarray(rms.mean, dtype=np.float64).tobytes())
                digest.update(np.asarray(rms.var, dtype=np.float64).tobytes())
            options = (normalization.norm_obs, normalization.norm_obs_keys, normalization.clip_obs, normalization.epsilon)
            digest.update(repr(options).encode())
        settings = {"env_kwargs": self.env_kwargs, "alpha": self.alpha}
        if self.alpha_rule is not None:
            settings["alpha_rule"] = asdict(self.alpha_rule)
        digest.update(json.dumps(settings, sort_keys=True, default=repr).encode())
        return digest.hexdigest()


def load_trained(
    path: str | Path,
    algo: str | None = None,
    vecnormalize: str | Path | None = None,
    allow_pickle: bool = False,
    allow_imports: bool = False,
) -> TrainedModel:
    """A model from a zoo run folder, or a model file (``.zip``, ``.safetensors`` or its ``.json``) inside one or on
    its own, on the CPU, without running code from the files unless asked.

    The model is read from its pickle-free pair (``<stem>.safetensors`` and ``<stem>.json``) when it has one;
    otherwise from the zip, which unpickles and so needs ``allow_pickle``. The same holds for the statistics
    (``vecnormalize.json`` before ``vecnormalize.pkl``).

    In a run folder, the env settings are the ``env_kwargs`` that it recorded for the model's step count
    (:func:`recorded_config`: ``config.yml``'s, or a later resume's) and the statistics its final ones; a
    checkpoint ``rl_model_<steps>_steps`` uses its own ``rl_model_vecnormalize_<steps>_steps`` statistics. A model
    on its own has no settings and no statistics unless ``vecnormalize`` names them (which overrides a run's too).
    The algorithm is ``algo`` (a name of :data:`ALGORITHMS`), else the run's recorded one (``args.yml``), else the
    one the saved hyperparameters show (:func:`saved_algorithm`). ``allow_imports`` imports the symmetry mirror that
    a safe file names, which only training on needs.
    """
    path = Path(path)
    is_file = path.suffix in (".zip", ".safetensors", ".json")
    run_dir = path.parent if is_file else path
    env_id = run_env_id(run_dir)
    if not is_file and env_id is None:
        raise FileNotFoundError(
            f"{str(path)!r} is neither a model file nor a zoo run folder (<env_id>.zip beside <env_id>/config.yml)"
        )
    stem = path.with_suffix("") if is_file else path / env_id
    zip_path = stem.with_name(f"{stem.name}.zip")
    safe = has_model_files(stem)
    if not safe and not zip_path.is_file():
        raise FileNotFoundError(f"no model at {stem} (neither {zip_path.name} nor {model_files(stem)[0].name})")
    params = run_dir / env_id if env_id is not None else None
    args = read_yaml(params / "args.yml") if params is not None and (params / "args.yml").is_file() else {}
    name = algo or args.get("algo") or saved_algorithm(zip_path if not safe else stem)
    if name not in ALGORITHMS:
        raise ValueError(f"algo={name!r} must be one of {sorted(ALGORITHMS)}")
    if safe:
        model = load_model(stem, algorithm=ALGORITHMS[name], allow_imports=allow_imports)
    elif allow_pickle:
        model = ALGORITHMS[name].load(zip_path, device="cpu")
    else:
        raise _refuse(zip_path, f"{model_files(stem)[0].name} and {model_files(stem)[1].name}", run_dir)
    stats = Path(vecnormalize) if vecnormalize is not None else _statistics_of(stem, params)
    normalization = load_statistics(stats, allow_pickle) if stats is not None else None
    config = recorded_config(params, model.num_timesteps) if params is not None else {}
    return TrainedModel(model, trained_stage_env_kwargs(config, model), normalization)


def trained_stage_env_kwargs(config: dict[str, Any], model: BaseAlgorithm) -> dict[str, Any]:
    """A run's recorded ``env_kwargs``; for a run in stages (:class:`sb3_dppo.EnvStages`), updated by the settings of the
    stage that ``model`` was in (its saved ``env_stage``, else the stage of its step count)."""
    env_kwargs = dict(config.get("env_kwargs") or {})
    stages = recorded_stages(config.get("callback"))
    if not stages:
        return env_kwargs
    index = getattr(model, "env_stage", None)
    return staged_env_kwargs(env_kwargs, stages, stage_index(stages, model.num_timesteps) if index is None else index)


def _convert_model(zip_path: Path, stats: Path | None, algo: str) -> list[Path]:
    model = ALGORITHMS[algo].load(zip_path, device="cpu")
    written = list(save_model(model, zip_path, write=atomic_write))
    if stats is not None and stats.is_file():
        safe = normalization_json(stats)
        atomic_write(lambda temporary: save_normalization(load_statistics(stats, allow_pickle=True), temporary), safe)
        written.append(safe)
    return written


def convert_run(path: str | Path, algo: str | None = None) -> list[Path]:
    """Writes the pickle-free files of a run folder's final model and checkpoints (or of one model zip), with
    their statistics; returns the files written. It unpickles the run's files: convert only runs you trust."""
    path = Path(path)
    run_dir = path.parent if path.suffix == ".zip" else path
    env_id = run_env_id(run_dir)
    params = run_dir / env_id if env_id is not None else None
    args = read_yaml(params / "args.yml") if params is not None and (params / "args.yml").is_file() else {}
    if path.suffix == ".zip":
        models = [path]
    elif env_id is not None:
        models = [run_dir / f"{env_id}.zip", *(checkpoint.model for checkpoint in checkpoints(run_dir))]
    else:
        raise FileNotFoundError(f"{str(path)!r} is neither a model .zip nor a zoo run folder")
    written = []
    for zip_path in models:
        if zip_path.is_file():
            written += _convert_model(
                zip_path, _statistics_of(zip_path, params), algo or args.get("algo") or saved_algorithm(zip_path)
            )
    if not written:
        raise FileNotFoundError(f"{str(path)!r} holds no model zip to convert")
    return written


# -- resuming -------------------------------------------------------------------------------------------------------


def read_run_record(params_path: Path) -> dict[str, Any]:
    """The run's ``run.json`` (its total steps and TensorBoard folder), or {} for a run recorded before it existed."""
    path = params_path / "run.json"
    return json.loads(path.read_text()) if path.is_file() else {}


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


def _newest_complete_save(run_dir: Path) -> Checkpoint:
    """The newest complete save of the zoo run in ``run_dir``; ``FileNotFoundError`` if it is not one or has none."""
    env_id = run_env_id(run_dir)
    if env_id is None or not (run_dir / env_id / "args.yml").is_file():
        raise FileNotFoundError(f"--resume {run_dir}: no <env_id>/args.yml, not a zoo run folder")
    normalized = bool(read_yaml(run_dir / env_id / "config.yml").get("normalize"))
    saved = newest_saved_model(run_dir, env_id, with_vecnormalize=normalized)
    if saved is None:
        raise FileNotFoundError(f"--resume {run_dir}: no complete checkpoint (model zip and its statistics)")
    return saved


def run_gave_up(run_dir: Path) -> dict[str, Any] | None:
    """Whether the zoo run in ``run_dir`` gave up: what its newest complete save's model recorded as ``gave_up`` (a
    callback that ends the run for good sets it, e.g. ``go2_biped_env.sb3.HoldMilestone``: the reason and the steps),
    or None. Such a run is over short of its total steps; ``FileNotFoundError`` as :func:`resume_arguments`."""
    return saved_gave_up(_newest_complete_save(run_dir).model)


def resume_arguments(run_dir: Path) -> list[str] | None:
    """rl_zoo3 train arguments that continue the run in ``run_dir`` from its newest complete save to its total steps.

    The total is the T that the run's ``run.json`` recorded at its start, so the alpha schedule and the command
    curriculum keep it; a run from before ``run.json`` uses its ``-n`` (or the YAML's ``n_timesteps`` without one).
    Returns None when the run is over: it has reached that total, or it gave up short of it (:func:`run_gave_up`);
    raises ``FileNotFoundError`` when the folder is not a zoo run or holds no complete save, and ``ValueError``
    when its total cannot be known. (rl_zoo3 continues from the zip and the pickled statistics: resume runs you
    trust, such as your own.)
    """
    saved = _newest_complete_save(run_dir)
    env_id = run_env_id(run_dir)
    args = read_yaml(run_dir / env_id / "args.yml")
    config = read_yaml(run_dir / env_id / "config.yml")
    total = read_run_record(run_dir / env_id).get("total_timesteps")
    if total is None:
        if args.get("trained_agent"):
            raise ValueError(
                f"--resume {run_dir}: the run continued {args['trained_agent']} before run.json existed, "
                "so its total steps are unknown; continue it with -i CHECKPOINT -n STEPS"
            )
        total = int(args["n_timesteps"]) if int(args["n_timesteps"]) > 0 else int(config["n_timesteps"])
    if saved.steps >= total or saved_gave_up(saved.model) is not None:
        return None
    argv = [str(item) for flag, key in _RESUMED_ARGS if args.get(key) not in (None, "") for item in (flag, args[key])]
    argv += ["--progress"] if args.get("progress") else []
    for flag, key in _RESUMED_DICTS:
        if args.get(key):
            argv += [flag, *(f"{name}:{value!r}" for name, value in args[key].items())]
    return [*argv, "-n", str(total - saved.steps), "-i", str(saved.model)]


# -- keeping a run between sessions ---------------------------------------------------------------------------------

#: A run's kept scalar log, beside its run.json (:mod:`sb3_dppo.common.scalar_logs`).
SCALARS_NAME = "scalars.csv"
#: The records of ``<env_id>/`` that a kept run carries: what resumes it, what evaluates it, how it was started, and
#: the hyperparameters of each resume that read a changed YAML (``sb3_dppo.zoo``).
_KEPT_RECORDS = ("args.yml", "config.yml", "run.json", "command.txt", "config_from_*_steps.yml")


def keep_run(run_dir: str | Path, dest: str | Path, bin_steps: int = 50_000) -> Checkpoint:
    """Copy what resumes and evaluates a zoo run to ``dest``, a small run folder of the same layout: its newest
    complete save as ``<env_id>.zip`` with its statistics (the pickle and the pickle-free JSON), its records, and its
    scalars as a binned CSV (``<env_id>/scalars.csv``), which replaces the TensorBoard folder's 50 MB.

    The scalar log is first brought up to date in ``run_dir`` itself: its earlier ``scalars.csv`` (a run resumed from
    a kept copy) followed by the TensorBoard folder its ``run.json`` names, where that exists. So a run kept, copied
    back, resumed and kept again carries its whole curve. ``bin_steps``: env steps per bin of the scalar log.
    Returns the save that was kept.
    """
    run_dir, dest = Path(run_dir), Path(dest)
    saved = _newest_complete_save(run_dir)
    env_id = run_env_id(run_dir)
    params = run_dir / env_id
    record = read_run_record(params)
    sources = [str(params / SCALARS_NAME)] if (params / SCALARS_NAME).is_file() else []
    if record.get("tensorboard") and Path(record["tensorboard"]).is_dir():
        sources.append(record["tensorboard"])
    if sources:
        curves = read_scalars("+".join(sources))
        if curves:
            atomic_write(lambda path: write_scalars_csv(path, curves, bin_steps), params / SCALARS_NAME)
    (dest / env_id).mkdir(parents=True, exist_ok=True)
    for pattern in (*_KEPT_RECORDS, SCALARS_NAME):
        for path in params.glob(pattern):
            shutil.copyfile(path, dest / env_id / path.name)
    shutil.copyfile(saved.model, dest / f"{env_id}.zip")
    if saved.vecnormalize is not None:
        shutil.copyfile(saved.vecnormalize, dest / env_id / "vecnormalize.pkl")
        if normalization_json(saved.vecnormalize).is_file():
            shutil.copyfile(normalization_json(saved.vecnormalize), dest / env_id / "vecnormalize.json")
    return saved
