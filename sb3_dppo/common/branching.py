"""A run that starts from a trained model: its weights and observation statistics, also onto a model that reads alpha.

A risk-conditioned DPPO (``alpha_range``, :mod:`sb3_dppo.common.risk_conditioning`) reads one more observation
entry than the model it starts from: alpha, at the end of each observation. :func:`copy_policy_weights` gives the
first layers that read alpha zero weights in its columns, so that the new model acts and predicts at every alpha
exactly as the trained one did, and training then teaches it what alpha should change. Schneider et al. train
their risk-conditioned policy from scratch; starting from a policy that already walks skips the part of the
recipe (the first stage's balance) whose success is a lottery.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecNormalize, unwrap_vec_normalize

from sb3_dppo.common.risk_conditioning import append_alpha


def _sample_observation(space: spaces.Space) -> np.ndarray | dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    if isinstance(space, spaces.Dict):
        return {key: rng.standard_normal((1, *entry.shape)).astype(np.float32) for key, entry in space.spaces.items()}
    return rng.standard_normal((1, *space.shape)).astype(np.float32)


def _features(extractor: BaseFeaturesExtractor, obs: np.ndarray | dict[str, np.ndarray], space: spaces.Space) -> np.ndarray:
    tensor = {key: th.as_tensor(value) for key, value in obs.items()} if isinstance(obs, dict) else th.as_tensor(obs)
    with th.no_grad():
        return extractor(preprocess_obs(tensor, space)).numpy()[0]


def alpha_feature_columns(
    source_extractor: BaseFeaturesExtractor,
    target_extractor: BaseFeaturesExtractor,
    source_space: spaces.Space,
    target_space: spaces.Space,
) -> tuple[np.ndarray, np.ndarray]:
    """Where the target's features hold the source's (in order) and where they hold alpha, found by feeding both
    extractors one observation, with alpha 0 and 1 appended for the target. Only extractors that pass their input
    through (flatten, concatenate) have such columns; any other raises a ValueError."""
    obs = _sample_observation(source_space)
    source = _features(source_extractor, obs, source_space)
    if target_space == source_space:
        return np.arange(len(source)), np.array([], dtype=int)
    at_zero = _features(target_extractor, append_alpha(obs, np.zeros(1, np.float32)), target_space)
    at_one = _features(target_extractor, append_alpha(obs, np.ones(1, np.float32)), target_space)
    alpha_columns = np.flatnonzero(at_zero != at_one)
    kept = np.flatnonzero(at_zero == at_one)
    if len(kept) != len(source) or not np.array_equal(at_zero[kept], source) or not np.all(at_one[alpha_columns] == 1):
        raise ValueError(
            f"the target's features ({type(target_extractor).__name__}) do not hold the source's with alpha appended: "
            "a model can start from another only through extractors that flatten the observation"
        )
    return kept, alpha_columns


def _widened(old: th.Tensor, like: th.Tensor, kept: np.ndarray) -> th.Tensor:
    """``old`` (out, in) in the kept columns of a zero tensor shaped as ``like`` (out, in + the alpha columns)."""
    new = th.zeros_like(like)
    new[:, th.as_tensor(kept)] = old.to(like.dtype)
    return new


def copy_policy_weights(source: ActorCriticPolicy, target: ActorCriticPolicy) -> list[str]:
    """Copies every weight of ``source`` into ``target``, which must have the same modules; where ``target``'s
    observation also holds alpha, the first layer of its actor and of its critic gets zero weights in alpha's
    columns. The optimizer's state (Adam's moments) goes with the weights, zero in alpha's columns, so that the first
    updates are as large as the source's next ones would have been: a fresh Adam's first steps are as large as its
    rate, whatever the gradient. Returns the names of the widened weights; a ValueError names any other that does
    not fit."""
    readers = {
        "pi": alpha_feature_columns(
            source.pi_features_extractor, target.pi_features_extractor, source.observation_space, target.observation_space
        ),
        "vf": alpha_feature_columns(
            source.vf_features_extractor, target.vf_features_extractor, source.observation_space, target.observation_space
        ),
    }
    source_weights = source.state_dict()
    widened = []
    new_weights = {}
    for name, weight in target.state_dict().items():
        if name not in source_weights:
            raise ValueError(f"the source model has no weight {name!r}: its policy is not the target's")
        old = source_weights[name]
        if old.shape == weight.shape:
            new_weights[name] = old.clone()
            continue
        reader = "vf" if name.startswith(("mlp_extractor.value_net.0.", "value_net.")) else "pi"
        kept, alpha_columns = readers[reader]
        if old.ndim != 2 or weight.shape != (old.shape[0], old.shape[1] + len(alpha_columns)) or not len(alpha_columns):
            raise ValueError(f"weight {name!r} is {tuple(old.shape)} in the source and {tuple(weight.shape)} in the target")
        new_weights[name] = _widened(old, weight, kept)
        widened.append((name, reader))
    target.load_state_dict(new_weights)
    _copy_optimizer_state(source, target, {name: readers[reader][0] for name, reader in widened})
    return [name for name, _ in widened]


def _copy_optimizer_state(source: ActorCriticPolicy, target: ActorCriticPolicy, widened: dict[str, np.ndarray]) -> None:
    """The source optimizer's per-parameter state, by parameter name, in the target's optimizer (its own groups
    and rates); a widened parameter's state is widened as its weight was."""

    def names_in_order(policy: ActorCriticPolicy) -> list[str]:
        by_id = {id(parameter): name for name, parameter in policy.named_parameters()}
        return [by_id[id(parameter)] for group in policy.optimizer.param_groups for parameter in group["params"]]

    source_state = source.optimizer.state_dict()["state"]
    source_index = {name: index for index, name in enumerate(names_in_order(source))}
    target_dict = target.optimizer.state_dict()
    parameters = dict(target.named_parameters())
    state = {}
    for index, name in enumerate(names_in_order(target)):
        if name not in source_index:
            raise ValueError(f"the source model's optimizer has no state for {name!r}")
        entry = source_state.get(source_index[name])
        if entry is None:  # (never stepped)
            continue
        state[index] = {
            key: _widened(value, parameters[name], widened[name]) if name in widened and value.ndim == 2 else value.clone()
            for key, value in entry.items()
        }
    target.optimizer.load_state_dict({"state": state, "param_groups": target_dict["param_groups"]})


def _widened_statistics(source: RunningMeanStd, target_size: int, alpha_range: tuple[float, float] | None) -> RunningMeanStd:
    statistics = RunningMeanStd(shape=(target_size,))
    statistics.count = source.count
    extra = target_size - len(source.mean)
    if extra not in (0, 1) or (extra and alpha_range is None):
        raise ValueError(f"statistics of {len(source.mean)} entries cannot become {target_size} (alpha_range={alpha_range})")
    statistics.mean[: len(source.mean)] = source.mean
    statistics.var[: len(source.var)] = source.var
    if extra:  # alpha is drawn uniformly from its range
        low, high = alpha_range
        statistics.mean[-1], statistics.var[-1] = (low + high) / 2, max((high - low) ** 2 / 12, 1e-8)
    return statistics


def copy_observation_statistics(
    source: VecNormalize, target: VecNormalize, alpha_range: tuple[float, float] | None = None
) -> None:
    """``target`` normalizes as ``source`` did; an alpha appended in ``target``'s observations gets the mean and
    variance of its uniform draw from ``alpha_range``."""
    if source.norm_obs != target.norm_obs:
        raise ValueError(f"the source normalizes observations: {source.norm_obs}, the target: {target.norm_obs}")
    if not target.norm_obs:
        return
    if isinstance(target.obs_rms, dict):
        if set(target.obs_rms) != set(source.obs_rms):
            raise ValueError(f"the source normalizes {sorted(source.obs_rms)}, the target {sorted(target.obs_rms)}")
        target.obs_rms = {
            key: _widened_statistics(source.obs_rms[key], len(rms.mean), alpha_range) for key, rms in target.obs_rms.items()
        }
    else:
        target.obs_rms = _widened_statistics(source.obs_rms, len(target.obs_rms.mean), alpha_range)


class StartFrom(BaseCallback):
    """Starts a new run from a trained model (a zoo run folder or a model file, read without pickle): its policy's
    weights and optimizer state (:func:`copy_policy_weights`), its observation statistics
    (:func:`copy_observation_statistics`) and, where both adapt it to the KL (``desired_kl``), its learning rate.
    Its step count and schedules are not copied: the new run counts from 0. A run that resumes (at a step count
    above 0) keeps its own.

    :param model: The trained model's run folder or model file (``.safetensors``/``.json`` pair)
    :param verbose: 1 prints what was copied
    """

    def __init__(self, model: str | Path, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.source = Path(model)

    def _on_training_start(self) -> None:
        if self.model.num_timesteps > 0:
            return
        from sb3_dppo.run_folder import load_trained  # (run_folder reads models of every algorithm of this package)

        trained = load_trained(self.source)
        widened = copy_policy_weights(trained.model.policy, self.model.policy)
        # the KL rule's rate goes on from where the source left it (a trained policy's is at its floor, not at the start)
        rate = getattr(trained.model, "current_learning_rate", None)
        if rate is not None and getattr(self.model, "desired_kl", None) is not None:
            self.model._set_learning_rate(rate)  # type: ignore[attr-defined]
        normalization = unwrap_vec_normalize(self.training_env)
        if (normalization is None) != (trained.obs_normalization is None):
            raise ValueError(f"{self.source} and the new run must both normalize observations, or neither")
        if normalization is not None:
            copy_observation_statistics(trained.obs_normalization, normalization, getattr(self.model, "alpha_range", None))
            self.model._last_obs = normalization.normalize_obs(normalization.get_original_obs())  # type: ignore[assignment]
        if self.verbose:
            print(
                f"Started from {self.source} ({trained.model.num_timesteps} steps, the KL rule's rate {rate}); "
                f"alpha's columns added to {widened}"
            )

    def _on_step(self) -> bool:
        return True
