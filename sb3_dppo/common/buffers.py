"""Rollout buffers: the action distribution that collected each sample, and the quantiles of a distributional critic."""

from collections.abc import Generator
from typing import ClassVar, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo.common.risk_measures import distorted_expectation

TARGET_MODES = ("td_lambda", "sr_lambda")


class DistributionRolloutBufferSamples(NamedTuple):
    observations: th.Tensor | TensorDict
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_distribution: th.Tensor


class QuantileRolloutBufferSamples(NamedTuple):
    observations: th.Tensor | TensorDict
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_distribution: th.Tensor
    old_quantiles: th.Tensor
    quantile_targets: th.Tensor


class DistributionRolloutBuffer(RolloutBuffer):
    """
    SB3's ``RolloutBuffer`` that also keeps the parameters of the action distribution that collected each sample
    (``sb3_dppo.common.adaptive_lr.distribution_parameters``: a Gaussian's mean and std, a categorical's logits),
    shape ``(T, E, P)``, and hands them out with each minibatch as ``old_distribution``.

    The KL-adaptive learning rate reads them to measure how far the policy has moved without evaluating the
    collection policy again. The algorithm fills them with :meth:`store_distribution` before the first ``get``;
    until then they have no columns (``P = 0``).
    """

    old_distribution: np.ndarray
    #: The per-sample arrays beyond SB3's, by their samples' field: flattened with SB3's and handed out after them.
    extra_fields: ClassVar[dict[str, str]] = {"old_distribution": "old_distribution"}
    samples_type: ClassVar[type] = DistributionRolloutBufferSamples

    def reset(self) -> None:
        self.old_distribution = np.zeros((self.buffer_size, self.n_envs, 0), dtype=np.float32)
        super().reset()

    def store_distribution(self, parameters: np.ndarray) -> None:
        """:param parameters: The collection policy's distribution parameters of every sample, shape ``(T, E, P)``"""
        if self.generator_ready:
            raise RuntimeError("store_distribution() after get(): the buffer is already flattened")
        expected = (self.buffer_size, self.n_envs)
        if parameters.shape[:2] != expected:
            raise ValueError(f"distribution parameters of shape {parameters.shape}; the buffer holds {expected} samples")
        self.old_distribution = np.asarray(parameters, dtype=np.float32)

    def get(self, batch_size: int | None = None) -> Generator[NamedTuple, None, None]:  # type: ignore[override]
        if not self.generator_ready:
            for name in self.extra_fields.values():
                setattr(self, name, self.swap_and_flatten(getattr(self, name)))
        yield from super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> NamedTuple:  # type: ignore[override]
        samples = super()._get_samples(batch_inds, env)
        extras = {field: self.to_torch(getattr(self, name)[batch_inds]) for field, name in self.extra_fields.items()}
        return self.samples_type(*samples, **extras)


class DistributionDictRolloutBuffer(DistributionRolloutBuffer, DictRolloutBuffer):
    """``DistributionRolloutBuffer`` for ``Dict`` observation spaces."""


class QuantileRolloutBuffer(DistributionRolloutBuffer):
    """
    Rollout buffer for distributional PPO.

    Besides PPO's data and the collection policy's distribution (``DistributionRolloutBuffer``), it stores the ``N``
    predicted quantiles ``theta_j(s_t)`` of every state, shape ``(T, E, N)``,
    and computes

    - the scalar GAE(lambda) advantages from the distorted values ``V_alpha(s_t)`` (as ``RolloutBuffer`` does),
    - quantile-wise targets from the sorted quantiles, with ``target_mode``:

      * ``"td_lambda"``: ``delta_{t,j} = r_t + gamma (1 - d_t) theta_j(s_{t+1}) - theta_j(s_t)``,
        ``A_{t,j} = delta_{t,j} + gamma lambda (1 - d_t) A_{t+1,j}`` and ``target_{t,j} = A_{t,j} + theta_j(s_t)``.
      * ``"sr_lambda"``: sample replacement SR(lambda) (Nam et al. 2021, used by Schneider et al. 2024):
        ``target_t = r_t + gamma (1 - d_t) Z_{t+1}``, where each sample of ``Z_{t+1}`` is the corresponding
        sample of ``target_{t+1}`` with probability lambda and ``theta_j(s_{t+1})`` otherwise.

    Timeouts: SB3 bootstraps a truncated episode by adding ``gamma * V(terminal_obs)`` to the reward. Since the
    reward is shared by all quantiles, the distributional equivalent is to add ``gamma * theta_j(terminal_obs)``
    to quantile ``j`` only. The rewards are therefore stored unchanged, together with these per-quantile
    bootstrap terms ``bootstrap_quantiles`` (zero where there is no timeout). The scalar GAE uses their distorted
    expectation, which equals ``gamma * V_alpha(terminal_obs)`` because the distortion is positively homogeneous.

    :param buffer_size: Number of steps per environment
    :param observation_space: Observation space
    :param action_space: Action space
    :param device: PyTorch device
    :param gae_lambda: Lambda of GAE and of the quantile targets
    :param gamma: Discount factor
    :param n_envs: Number of parallel environments
    :param n_quantiles: Number ``N`` of quantiles predicted by the critic
    :param target_mode: How the quantile targets are built, ``"td_lambda"`` or ``"sr_lambda"``
    """

    quantiles: np.ndarray
    bootstrap_quantiles: np.ndarray
    quantile_targets: np.ndarray
    extra_fields: ClassVar[dict[str, str]] = {
        "old_distribution": "old_distribution",
        "old_quantiles": "quantiles",
        "quantile_targets": "quantile_targets",
    }
    samples_type: ClassVar[type] = QuantileRolloutBufferSamples

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        n_quantiles: int = 64,
        target_mode: str = "sr_lambda",
    ):
        if target_mode not in TARGET_MODES:
            raise ValueError(f"Unknown target_mode {target_mode!r}, expected one of {TARGET_MODES}")
        self.n_quantiles = n_quantiles
        self.target_mode = target_mode
        super().__init__(buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        shape = (self.buffer_size, self.n_envs, self.n_quantiles)
        self.quantiles = np.zeros(shape, dtype=np.float32)
        self.bootstrap_quantiles = np.zeros(shape, dtype=np.float32)
        self.quantile_targets = np.zeros(shape, dtype=np.float32)
        self.risk_weights: np.ndarray | None = None  # per sample, when each env distorts with its own alpha
        super().reset()

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray | dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        episode_start: np.ndarray,
        value: th.Tensor,
        log_prob: th.Tensor,
        *,
        quantiles: th.Tensor,
        bootstrap_quantiles: np.ndarray,
        risk_weights: th.Tensor | None = None,
    ) -> None:
        """
        :param obs: Observation
        :param action: Action
        :param reward: Reward, without timeout bootstrap
        :param episode_start: Start of episode signal
        :param value: Distorted value ``V_alpha`` of the current states
        :param log_prob: Log probability of the action
        :param quantiles: Predicted quantiles of the current states, shape ``(n_envs, N)``
        :param bootstrap_quantiles: ``gamma * theta(terminal_obs)`` for truncated episodes, zero otherwise,
            shape ``(n_envs, N)``
        :param risk_weights: The weights each env distorted ``value`` with, shape ``(n_envs, N)``, when they differ
            between envs (risk conditioning); None when one set of weights serves the whole rollout
        """
        if risk_weights is not None:
            if self.risk_weights is None:
                self.risk_weights = np.zeros((self.buffer_size, self.n_envs, self.n_quantiles), dtype=np.float32)
            self.risk_weights[self.pos] = risk_weights.cpu().numpy()
        self.quantiles[self.pos] = quantiles.cpu().numpy()
        self.bootstrap_quantiles[self.pos] = bootstrap_quantiles
        super().add(obs, action, reward, episode_start, value, log_prob)  # type: ignore[arg-type]

    def compute_returns_and_advantage(  # type: ignore[override]
        self,
        last_values: th.Tensor,
        dones: np.ndarray,
        *,
        last_quantiles: th.Tensor,
        risk_weights: th.Tensor | None,
    ) -> None:
        """
        Compute the GAE(lambda) advantages of ``V_alpha`` and the quantile targets.

        :param last_values: Distorted values of the observations following the last step, shape ``(n_envs, 1)``
        :param dones: Whether the last step ended an episode, shape ``(n_envs,)``
        :param last_quantiles: Quantiles of the observations following the last step, shape ``(n_envs, N)``
        :param risk_weights: The weights used to distort the quantiles during this rollout, shape ``(N,)``, or None
            for the per-sample weights given to ``add``
        """
        if risk_weights is None and self.risk_weights is None:
            raise ValueError("compute_returns_and_advantage needs risk_weights, or per-sample ones given to add()")
        weights = th.as_tensor(self.risk_weights) if risk_weights is None else risk_weights.cpu()
        bootstrap_values = distorted_expectation(th.as_tensor(self.bootstrap_quantiles), weights).numpy()
        # Quantile j of a state is paired with quantile j of its successor, so all quantiles are sorted
        sorted_quantiles = np.sort(self.quantiles, axis=-1)
        sorted_bootstrap_quantiles = np.sort(self.bootstrap_quantiles, axis=-1)
        next_values = last_values.cpu().numpy().flatten()
        next_quantiles = np.sort(last_quantiles.cpu().numpy(), axis=-1)
        next_targets = next_quantiles
        last_gae_lam = np.zeros(self.n_envs, dtype=np.float32)
        last_quantile_gae_lam = np.zeros_like(next_quantiles)
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                next_non_terminal = 1.0 - dones.astype(np.float32)
            else:
                next_non_terminal = 1.0 - self.episode_starts[step + 1]
                next_values = self.values[step + 1]
                next_quantiles = sorted_quantiles[step + 1]
            # Scalar GAE(lambda) of the distorted value, as in RolloutBuffer
            rewards = self.rewards[step] + bootstrap_values[step]
            delta = rewards + self.gamma * next_non_terminal * next_values - self.values[step]
            last_gae_lam = delta + self.gamma * self.gae_lambda * next_non_terminal * last_gae_lam
            self.advantages[step] = last_gae_lam
            # Quantile-wise targets, broadcast over the quantile axis
            next_non_terminal = next_non_terminal[:, None]
            quantile_rewards = self.rewards[step][:, None] + sorted_bootstrap_quantiles[step]
            if self.target_mode == "td_lambda":
                quantile_delta = quantile_rewards + self.gamma * next_non_terminal * next_quantiles - sorted_quantiles[step]
                last_quantile_gae_lam = (
                    quantile_delta + self.gamma * self.gae_lambda * next_non_terminal * last_quantile_gae_lam
                )
                self.quantile_targets[step] = last_quantile_gae_lam + sorted_quantiles[step]
            else:
                keep_target = np.random.random_sample(next_quantiles.shape) < self.gae_lambda
                next_samples = np.where(keep_target, next_targets, next_quantiles)
                self.quantile_targets[step] = quantile_rewards + self.gamma * next_non_terminal * next_samples
                next_targets = self.quantile_targets[step]
        # The quantile loss is invariant to the order of a state's targets; sorted once here, its minibatches need not
        self.quantile_targets.sort(axis=-1)
        self.returns = self.advantages + self.values


class QuantileDictRolloutBuffer(QuantileRolloutBuffer, DictRolloutBuffer):
    """``QuantileRolloutBuffer`` for ``Dict`` observation spaces (see ``QuantileRolloutBuffer`` for the parameters)."""
