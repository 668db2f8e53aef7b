"""How much a risk parameter changes the advantages that train the policy, on recorded rollouts.

DPPO's risk measure acts on the policy only through the advantages: GAE over the distorted values
``V_alpha(s) = sum_i w_i(alpha) theta_(i)(s)`` of the critic's quantiles. :func:`advantage_sensitivity` computes the
advantages of the same rollout (rewards, episode ends and predicted quantiles) at two values of alpha, with SB3's own
GAE, and says how far apart they are: a direct reading of how much the risk parameter can change an update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

from sb3_dppo.common.risk_measures import DistortionRiskMeasure, distorted_expectation


@dataclass(frozen=True)
class AdvantageSensitivity:
    """The advantages of one rollout at ``alpha`` against those at ``reference_alpha``.

    ``value_shift_mean``/``_std``: ``V_alpha - V_reference`` over the rollout's states (mean, and std over states);
    ``advantage_std``: the std of the reference advantages; ``difference_std``: the std of their difference;
    ``correlation``: between the two; ``sign_flips``: the fraction of samples whose advantage, normalized per batch as
    PPO does, changes sign; ``spread_correlation``: between the difference and the states' quantile std. A
    correlation with a constant is NaN.
    """

    alpha: float
    reference_alpha: float
    value_shift_mean: float
    value_shift_std: float
    advantage_std: float
    difference_std: float
    correlation: float
    sign_flips: float
    spread_correlation: float


def gae(
    values: np.ndarray, rewards: np.ndarray, episode_starts: np.ndarray, dones: np.ndarray, gamma: float, gae_lambda: float
) -> np.ndarray:
    """SB3's GAE (``RolloutBuffer.compute_returns_and_advantage``) of a rollout: ``values`` (T + 1, n_envs) with the
    state after the last step, ``rewards`` and ``episode_starts`` (T, n_envs), ``dones`` (n_envs,) of the last step.
    Truncations are not bootstrapped: the rollout must hold none."""
    steps, n_envs = rewards.shape
    buffer = RolloutBuffer(steps, spaces.Box(-1, 1, (1,)), spaces.Box(-1, 1, (1,)), "cpu", gae_lambda, gamma, n_envs)
    zeros = np.zeros((n_envs, 1), dtype=np.float32)
    for t in range(steps):
        buffer.add(zeros, zeros, rewards[t], episode_starts[t], th.as_tensor(values[t]), th.zeros(n_envs))
    buffer.compute_returns_and_advantage(th.as_tensor(values[-1]), dones)
    return buffer.advantages.copy()


def advantage_sensitivity(
    quantiles: np.ndarray,
    rewards: np.ndarray,
    episode_starts: np.ndarray,
    dones: np.ndarray,
    risk_measure: DistortionRiskMeasure,
    alpha: float,
    reference_alpha: float = 0.0,
    gamma: float = 0.99,
    gae_lambda: float = 0.95,
) -> AdvantageSensitivity:
    """
    :param quantiles: The critic's quantiles of every state of the rollout and of the one after its last step,
        shape ``(T + 1, n_envs, N)``
    :param rewards: Shape ``(T, n_envs)``
    :param episode_starts: Whether each step's state began an episode, ``(T, n_envs)`` (SB3's ``episode_starts``)
    :param dones: Whether the last step ended an episode, ``(n_envs,)``
    :param risk_measure: The distortion (DPPO's ``risk_measure``)
    :param alpha: The risk parameter to compare
    :param reference_alpha: The one to compare it with (0: Wang's risk-neutral mean)
    :param gamma: Discount factor
    :param gae_lambda: GAE's lambda
    """
    if quantiles.ndim != 3 or quantiles.shape[:2] != (rewards.shape[0] + 1, rewards.shape[1]):
        raise ValueError(
            f"quantiles of shape {quantiles.shape} must be (T + 1, n_envs, N) for rewards of shape {rewards.shape}"
        )
    predicted = th.as_tensor(quantiles, dtype=th.float32)

    def values(param: float) -> np.ndarray:
        return distorted_expectation(predicted, risk_measure.weights(predicted.shape[-1], param)).numpy()

    value, reference_value = values(alpha), values(reference_alpha)
    advantages = gae(value, rewards, episode_starts, dones, gamma, gae_lambda)
    reference = gae(reference_value, rewards, episode_starts, dones, gamma, gae_lambda)
    difference = advantages - reference
    shift = value[:-1] - reference_value[:-1]

    def correlation(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.corrcoef(a.ravel(), b.ravel())[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan")

    def normalized(a: np.ndarray) -> np.ndarray:
        return (a - a.mean()) / (a.std() + 1e-8)  # PPO's per-batch advantage normalization

    return AdvantageSensitivity(
        alpha=alpha,
        reference_alpha=reference_alpha,
        value_shift_mean=float(shift.mean()),
        value_shift_std=float(shift.std()),
        advantage_std=float(reference.std()),
        difference_std=float(difference.std()),
        correlation=correlation(advantages, reference),
        sign_flips=float(np.mean(np.sign(normalized(advantages)) != np.sign(normalized(reference)))),
        spread_correlation=correlation(difference, quantiles[:-1].std(axis=-1)),
    )
