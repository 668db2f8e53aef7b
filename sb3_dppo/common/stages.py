"""A curriculum of env settings in stages by step count, for any SB3 algorithm on a VecEnv whose envs can be
reconfigured, so that a method's whole multi-stage recipe is one YAML (issue 31).

Each stage names the settings its envs take (through the envs' ``configure(**settings)``, relative to the settings
they were created with) and the callbacks that run during it alone. At a stage's first step, between two rollouts,
:class:`EnvStages` reconfigures the envs and starts every episode anew. At a fresh run's first step it also starts
the observation statistics afresh: those of the envs' creation settings would blur what the first stage holds
constant. At a new stage (not at a resume within one) it widens the statistics that the stage before saw constant
(:func:`widen_constant_statistics`: a command or a randomization that was fixed). Then the stage's callbacks start.
The current stage follows from the step count alone, so a resumed run (or one continued from a checkpoint with
``-i``) takes up the stage it is in; a stage's callbacks that keep state on the model find ``model.env_stage``, the
stage's index, to tell a resume within their stage from a new stage.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo.common.imports import import_object


def widen_constant_statistics(vec_normalize: VecNormalize, min_var: float = 1e-6) -> dict[str, list[int]]:
    """Sets to 1 the variance of every observation entry that the statistics never saw vary (``var < min_var``), and
    returns those entries' indices by observation key (``""`` for a Box observation).

    VecNormalize divides by ``sqrt(var + epsilon)``: an entry that was constant in a run (a fixed command, a
    randomization switched off) is scaled by 1e4 and clipped as soon as a run continued from it on another task
    varies it, which saturates inputs that the network never learned to read. Widened, such an entry passes
    unscaled, centred on its old value, until the running statistics learn it; where it stays constant, its
    normalized value stays 0.
    """
    if not min_var > 0:
        raise ValueError(f"min_var={min_var!r} must be > 0")
    by_key = vec_normalize.obs_rms.items() if isinstance(vec_normalize.obs_rms, dict) else [("", vec_normalize.obs_rms)]
    widened = {}
    for key, statistics in by_key:
        constant = np.flatnonzero(statistics.var < min_var)
        statistics.var[constant] = 1.0
        if constant.size:
            widened[key] = constant.tolist()
    return widened


def forget_statistics(vec_normalize: VecNormalize) -> None:
    """Fresh observation statistics (VecNormalize's prior): at a run's first step, those of the first reset came from
    the envs' creation settings, not the first stage's, and would keep an entry that the stage holds constant from
    ever reading as constant."""
    if isinstance(vec_normalize.obs_rms, dict):
        vec_normalize.obs_rms = {key: RunningMeanStd(shape=rms.mean.shape) for key, rms in vec_normalize.obs_rms.items()}
    else:
        vec_normalize.obs_rms = RunningMeanStd(shape=vec_normalize.obs_rms.mean.shape)


def make_callback(spec: str | Mapping[str, Any]) -> BaseCallback:
    """A callback from its import path, or from ``{path: kwargs}``, as rl_zoo3's YAMLs name callbacks."""
    if isinstance(spec, str):
        path, kwargs = spec, {}
    elif isinstance(spec, Mapping) and len(spec) == 1:
        path, kwargs = next(iter(spec.items()))
    else:
        raise ValueError(f"a stage's callback {spec!r} must be an import path or {{path: kwargs}}")
    return import_object(path, "a stage's callback")(**(kwargs or {}))


#: The import paths under which a run's recorded ``callback`` hyperparameter names :class:`EnvStages`.
ENV_STAGES_PATHS = ("sb3_dppo.EnvStages", "sb3_dppo.common.stages.EnvStages")


def recorded_stages(callbacks: Any) -> list[dict[str, Any]] | None:
    """The stages of the :class:`EnvStages` in a run's recorded ``callback`` hyperparameter (rl_zoo3's: an import
    path, ``{path: kwargs}``, or a list of them), read as data: nothing is imported. None when it has none."""
    for spec in callbacks if isinstance(callbacks, list | tuple) else [callbacks]:
        if isinstance(spec, Mapping) and len(spec) == 1:
            path, kwargs = next(iter(spec.items()))
            if path in ENV_STAGES_PATHS:
                return [dict(stage) for stage in (kwargs or {}).get("stages", [])]
    return None


def stage_index(stages: Sequence[Mapping[str, Any]], num_timesteps: int) -> int:
    """The index of the stage that step ``num_timesteps`` is in (as :meth:`EnvStages.stage_at`)."""
    return sum(num_timesteps >= int(float(stage["until"])) for stage in stages if "until" in stage)


def staged_env_kwargs(env_kwargs: Mapping[str, Any], stages: Sequence[Mapping[str, Any]], index: int) -> dict[str, Any]:
    """The env settings of stage ``index``: the creation settings ``env_kwargs`` updated by the stage's ``env``, as
    the envs' ``configure`` takes them (each stage relative to the creation settings)."""
    if not 0 <= index < len(stages):
        raise ValueError(f"stage index {index!r} is not one of the {len(stages)} stages")
    return {**env_kwargs, **dict(stages[index].get("env") or {})}


class EnvStages(BaseCallback):
    """
    Trains through stages of env settings, switched at step counts (module docstring).

    :param stages: The stages in order, each a mapping with ``env`` (the settings, for the envs' ``configure``;
        default none: the creation settings), ``callbacks`` (import paths or ``{path: kwargs}``, run during the
        stage only; default none) and ``until`` (the step count at which it ends; the last stage has none)
    :param configure_method: The env method that takes a stage's settings as keywords
    :param verbose: Verbosity level: 1 prints each stage as it starts
    """

    def __init__(self, stages: Sequence[Mapping[str, Any]], configure_method: str = "configure", verbose: int = 0) -> None:
        super().__init__(verbose)
        if not stages:
            raise ValueError("EnvStages needs at least one stage")
        ends = []
        for index, stage in enumerate(stages):
            unknown = sorted(set(stage) - {"env", "callbacks", "until"})
            if unknown:
                raise ValueError(f"stage {index} has unknown keys {unknown}; a stage takes env, callbacks and until")
            last = index == len(stages) - 1
            if last != ("until" not in stage):
                raise ValueError(f"stage {index}: every stage but the last needs 'until', and the last has none")
            if not last:
                ends.append(int(float(stage["until"])))
        if any(later <= earlier for earlier, later in itertools.pairwise(ends)) or (ends and ends[0] <= 0):
            raise ValueError(f"the stages' 'until' step counts {ends} must be positive and increasing")
        self.stages, self.ends, self.configure_method = [dict(stage) for stage in stages], ends, configure_method
        for stage in self.stages:  # bad callback specs fail here, not at a stage switch hours into training
            for spec in stage.get("callbacks", []):
                make_callback(spec)
        self._index = -1
        self._active = CallbackList([])

    def stage_at(self, num_timesteps: int) -> int:
        """The index of the stage that step ``num_timesteps`` is in."""
        return stage_index(self.stages, num_timesteps)

    def _start_stage(self, index: int) -> None:
        self._active.on_training_end()
        self._index = index
        stage = self.stages[index]
        previous = getattr(self.model, "env_stage", None)  # the stage the model was in, saved with it
        self.model.env_stage = index
        env = self.training_env
        env.env_method(self.configure_method, **dict(stage.get("env") or {}))
        vec_normalize = self.model.get_vec_normalize_env()
        widened = {}
        if vec_normalize is not None and self.model.num_timesteps == 0:
            forget_statistics(vec_normalize)  # a fresh run's statistics start with its first stage's episodes
        elif vec_normalize is not None and previous != index:  # a new stage, not a resume within one
            widened = widen_constant_statistics(vec_normalize)
        self.model._last_obs = env.reset()  # every episode starts anew, in the stage's settings
        self.model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
        self._active = CallbackList([make_callback(spec) for spec in stage.get("callbacks", [])])
        self._active.init_callback(self.model)
        self._active.on_training_start(self.locals, self.globals)
        self.logger.record("train/env_stage", index)
        if self.verbose >= 1:
            print(f"stage {index} from step {self.num_timesteps}: {stage.get('env')}; widened statistics {widened}")

    def _on_training_start(self) -> None:
        self._start_stage(self.stage_at(self.model.num_timesteps))

    def _on_rollout_start(self) -> None:
        self._active.on_rollout_start()

    def update_child_locals(self, locals_: dict[str, Any]) -> None:
        self._active.update_locals(locals_)

    def _on_step(self) -> bool:
        return self._active.on_step()

    def _on_rollout_end(self) -> None:
        self._active.on_rollout_end()
        self.logger.record("train/env_stage", self._index)
        if self.stage_at(self.model.num_timesteps) > self._index:
            self._start_stage(self.stage_at(self.model.num_timesteps))

    def _on_training_end(self) -> None:
        self._active.on_training_end()
