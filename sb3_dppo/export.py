"""Export of the deterministic actor of an SB3 actor-critic policy (PPO's, or DPPO's quantile policy) to ONNX and
TorchScript, with the observation normalization folded in.

The exported module maps a batch of raw observations (float32, ``(batch, obs_dim)``) to the action that
``model.predict(normalized_obs, deterministic=True)`` returns:

1. observation normalization of the VecNormalize statistics, when given:
   ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``;
2. the actor: features extractor, ``mlp_extractor.forward_actor``, ``action_net``; the
   deterministic action is the mean of the Gaussian;
3. as SB3's ``predict``: clipped to the action-space bounds, or, for a policy with ``squash_output``
   (gSDE), squashed by tanh and rescaled to the bounds.

For Dict observations (the asymmetric DPPO ``MultiInputPolicy``, whose actor reads only ``obs["policy"]``,
and PPO with :class:`~sb3_dppo.AsymmetricActorCriticPolicy`), the exported input is that actor vector alone.

A risk-conditioned policy (DPPO with ``alpha_range``, whose last observation entry is its risk parameter) is
exported with two inputs, ``obs`` (the env's observation, without alpha) and ``alpha`` (``(batch, 1)``), so that
a deployment chooses its attitude to risk at run time.

DPPO's quantile critic exports too (:class:`QuantileCritic`): raw observations to the sorted predicted quantiles of
the return, ``(batch, N)``, for a deployment that sets alpha from the critic's uncertainty
(:class:`~sb3_dppo.common.callbacks.OnlineRiskRule`). Its inputs are the observation (``obs``), or one per key of
a ``Dict`` observation (the asymmetric critic reads every key), and ``alpha`` for a risk-conditioned model.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn


def actor_obs_key(policy: ActorCriticPolicy) -> str | None:
    """The observation key that the actor reads (Dict observations), None for a Box observation."""
    if not isinstance(policy.observation_space, spaces.Dict):
        return None
    key = getattr(policy, "actor_obs_key", None)
    if key is None:
        keys = getattr(policy, "actor_obs_keys", None) or list(policy.observation_space.spaces)
        raise ValueError(
            f"the actor reads the keys {list(keys)} of the Dict observation; export needs an actor that reads one "
            "vector (actor_obs_keys=[one key] in DPPO's MultiInputPolicy, or AsymmetricActorCriticPolicy's actor_obs_key)"
        )
    return key


def normalization(
    vec_normalize: VecNormalize | None, key: str | None, dim: int, risk_input: bool
) -> tuple[th.Tensor, th.Tensor, float]:
    """VecNormalize's ``(mean, 1 / sqrt(var + epsilon), clip_obs)`` for the observation (``key`` of a Dict one) of
    size ``dim``; the identity for none, or for a key it does not normalize. With ``risk_input``, statistics one
    entry short (without alpha) leave alpha as it is."""
    mean, inv_std, clip_obs = np.zeros(dim), np.ones(dim), np.inf
    if vec_normalize is not None and vec_normalize.norm_obs:
        stats = vec_normalize.obs_rms
        if key is not None:
            stats = stats[key] if key in vec_normalize.norm_obs_keys else None
        if stats is not None:
            fitting = [(dim,)] + ([(dim - 1,)] if risk_input else [])
            if stats.mean.shape not in fitting:
                raise ValueError(
                    f"VecNormalize statistics of shape {stats.mean.shape} do not fit the observation"
                    f"{'' if key is None else f' {key!r}'} ({dim},)"
                )
            n = stats.mean.shape[0]
            mean[:n], inv_std[:n] = stats.mean, 1.0 / np.sqrt(stats.var + vec_normalize.epsilon)
            clip_obs = vec_normalize.clip_obs
    return th.as_tensor(mean, dtype=th.float32), th.as_tensor(inv_std, dtype=th.float32), float(clip_obs)


class DeterministicActor(nn.Module):
    """Raw observation (batch, obs_dim) -> the action of ``predict(..., deterministic=True)``, normalization folded in.

    Args:
        policy: an SB3 ``ActorCriticPolicy`` (PPO's, or DPPO's quantile policy) with a Gaussian actor.
        vec_normalize: VecNormalize statistics of the training env, or None for raw observations.
        risk_input: the policy's last observation entry is its risk parameter alpha (a risk-conditioned DPPO):
            it becomes the second input, and statistics without that entry leave it as it is.
    """

    def __init__(self, policy: ActorCriticPolicy, vec_normalize: VecNormalize | None = None, risk_input: bool = False) -> None:
        super().__init__()
        if not isinstance(policy.action_space, spaces.Box):
            raise ValueError(f"only Box action spaces can be exported, got {policy.action_space}")
        self.obs_key = actor_obs_key(policy)
        obs_space = policy.observation_space[self.obs_key] if self.obs_key else policy.observation_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(f"the actor's observation must be a vector Box, got {obs_space}")
        self.risk_input = risk_input
        self.obs_dim = obs_space.shape[0] - int(risk_input)  # of the "obs" input
        policy_dim = obs_space.shape[0]
        self.features_extractor = policy.pi_features_extractor
        self.mlp_extractor = policy.mlp_extractor
        self.action_net = policy.action_net
        self.squash_output = bool(policy.squash_output)
        self.register_buffer("action_low", th.as_tensor(policy.action_space.low, dtype=th.float32))
        self.register_buffer("action_high", th.as_tensor(policy.action_space.high, dtype=th.float32))
        mean, inv_std, self.clip_obs = normalization(vec_normalize, self.obs_key, policy_dim, risk_input)
        self.register_buffer("obs_mean", mean)
        self.register_buffer("obs_inv_std", inv_std)
        self.input_names = ["obs", "alpha"] if risk_input else ["obs"]
        self.output_name = "action"

    def example_inputs(self) -> tuple[th.Tensor, ...]:
        return (th.zeros(1, self.obs_dim), th.zeros(1, 1)) if self.risk_input else (th.zeros(1, self.obs_dim),)

    def forward(self, obs: th.Tensor, alpha: th.Tensor | None = None) -> th.Tensor:
        if self.risk_input:
            obs = th.cat([obs, alpha], dim=-1)  # type: ignore[list-item]
        normalized = th.clamp((obs - self.obs_mean) * self.obs_inv_std, -self.clip_obs, self.clip_obs)
        features = self.features_extractor({self.obs_key: normalized} if self.obs_key else normalized)
        mean_action = self.action_net(self.mlp_extractor.forward_actor(features))
        if self.squash_output:  # gSDE's tanh bijector, then SB3's unscale_action to the bounds
            return self.action_low + 0.5 * (th.tanh(mean_action) + 1.0) * (self.action_high - self.action_low)
        return th.maximum(th.minimum(mean_action, self.action_high), self.action_low)


class QuantileCritic(nn.Module):
    """Raw observations -> the critic's predicted quantiles of the return, sorted, ``(batch, N)``, normalization
    folded in (DPPO's quantile policies).

    Args:
        policy: a DPPO policy (:class:`~sb3_dppo.dppo.policies.QuantileActorCriticPolicy` or its multi-input form).
        vec_normalize: VecNormalize statistics of the training env, or None for raw observations.
        risk_input: the model is risk-conditioned: alpha, appended to every observation entry in training, becomes
            an input of its own.
    """

    def __init__(self, policy: ActorCriticPolicy, vec_normalize: VecNormalize | None = None, risk_input: bool = False) -> None:
        super().__init__()
        if not hasattr(policy, "predict_quantiles"):
            raise ValueError(f"{type(policy).__name__} has no quantile critic (a DPPO policy has)")
        space = policy.observation_space
        entries = dict(space.spaces) if isinstance(space, spaces.Dict) else {None: space}
        if not all(isinstance(entry, spaces.Box) and len(entry.shape) == 1 for entry in entries.values()):
            raise ValueError(f"the critic's observation must be vector Boxes, got {space}")
        self.keys = list(entries)
        self.risk_input = risk_input
        self.dims = [entry.shape[0] - int(risk_input) for entry in entries.values()]
        self.clip_obs = []
        for i, (key, entry) in enumerate(entries.items()):
            mean, inv_std, clip_obs = normalization(vec_normalize, key, entry.shape[0], risk_input)
            self.register_buffer(f"obs_mean_{i}", mean)
            self.register_buffer(f"obs_inv_std_{i}", inv_std)
            self.clip_obs.append(clip_obs)
        self.features_extractor = policy.vf_features_extractor
        self.mlp_extractor = policy.mlp_extractor
        self.value_net = policy.value_net
        self.input_names = ["obs" if key is None else key for key in self.keys] + (["alpha"] if risk_input else [])
        self.output_name = "quantiles"

    def example_inputs(self) -> tuple[th.Tensor, ...]:
        return tuple(th.zeros(1, dim) for dim in self.dims) + ((th.zeros(1, 1),) if self.risk_input else ())

    def forward(self, *inputs: th.Tensor) -> th.Tensor:
        normalized = []
        for i, obs in enumerate(inputs[: len(self.keys)]):
            if self.risk_input:
                obs = th.cat([obs, inputs[-1]], dim=-1)
            mean, inv_std = getattr(self, f"obs_mean_{i}"), getattr(self, f"obs_inv_std_{i}")
            normalized.append(th.clamp((obs - mean) * inv_std, -self.clip_obs[i], self.clip_obs[i]))
        obs = normalized[0] if self.keys == [None] else dict(zip(self.keys, normalized, strict=True))
        features = self.features_extractor(obs)
        quantiles = self.value_net(self.mlp_extractor.forward_critic(features))
        return th.sort(quantiles, dim=-1).values


def export(module: DeterministicActor | QuantileCritic, out_dir: str | Path, name: str = "policy") -> tuple[Path, Path]:
    """Writes ``name.onnx`` and ``name.pt`` (TorchScript) of an actor or a critic into ``out_dir``; returns their
    paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    onnx_path, torchscript_path = out_dir / f"{name}.onnx", out_dir / f"{name}.pt"
    module = module.eval()
    example, names = module.example_inputs(), module.input_names
    # The legacy (TorchScript-based) ONNX exporter needs no onnxscript; both it and torch.jit warn that
    # they are deprecated in favour of torch.export, which is not what deployment runtimes load.
    with th.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        th.onnx.export(
            module,
            example,
            str(onnx_path),
            dynamo=False,
            input_names=names,
            output_names=[module.output_name],
            dynamic_axes={**{name: {0: "batch"} for name in names}, module.output_name: {0: "batch"}},
        )
        th.jit.trace(module, example).save(str(torchscript_path))
    return onnx_path, torchscript_path
