"""Hand-computed advantages and quantile targets of the QuantileRolloutBuffer."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_dppo.common.buffers import QuantileDictRolloutBuffer, QuantileRolloutBuffer
from sb3_dppo.common.risk_measures import distorted_expectation

# Three steps of one environment, two quantiles (the first state's quantiles are crossed)
QUANTILES = [[2.0, 0.0], [1.0, 3.0], [4.0, 2.0]]
LAST_QUANTILES = [[6.0, 4.0]]
REWARDS = [1.0, 2.0, 3.0]
# Lowest quantile only: distorted values 0, 1, 2 and 4 for the last observation
RISK_WEIGHTS = th.tensor([1.0, 0.0])


def fill_buffer(truncated_at_step_1: bool, gae_lambda: float = 0.5, target_mode: str = "td_lambda"):
    buffer = QuantileRolloutBuffer(
        3,
        spaces.Box(-1, 1, (1,)),
        spaces.Discrete(2),
        device="cpu",
        gae_lambda=gae_lambda,
        gamma=0.5,
        n_quantiles=2,
        target_mode=target_mode,
    )
    for step, (quantiles, reward) in enumerate(zip(QUANTILES, REWARDS, strict=True)):
        quantiles = th.tensor([quantiles])
        bootstrap = np.zeros((1, 2), dtype=np.float32)
        if truncated_at_step_1 and step == 1:
            bootstrap[0] = 0.5 * np.array([20.0, 10.0])  # gamma * theta(terminal_obs), crossed
        episode_start = np.array([float(step == 0 or (truncated_at_step_1 and step == 2))])
        buffer.add(
            np.zeros((1, 1)),
            np.zeros((1, 1)),
            np.array([reward]),
            episode_start,
            distorted_expectation(quantiles, RISK_WEIGHTS),
            th.zeros(1),
            quantiles=quantiles,
            bootstrap_quantiles=bootstrap,
        )
    last_quantiles = th.tensor(LAST_QUANTILES)
    buffer.compute_returns_and_advantage(
        distorted_expectation(last_quantiles, RISK_WEIGHTS).unsqueeze(-1),
        np.array([False]),
        last_quantiles=last_quantiles,
        risk_weights=RISK_WEIGHTS,
    )
    return buffer


def test_td_lambda_targets():
    buffer = fill_buffer(truncated_at_step_1=False)
    # delta_2 = 3 + 0.5 [4, 6] - [2, 4] = [3, 2]; delta_1 = [2, 1]; delta_0 = [1.5, 0.5]
    # A_1 = [2, 1] + 0.25 [3, 2]; A_0 = [1.5, 0.5] + 0.25 A_1
    expected = [[2.1875, 2.875], [3.75, 4.5], [5.0, 6.0]]
    np.testing.assert_allclose(buffer.quantile_targets[:, 0], expected)
    # Scalar GAE of the distorted values 0, 1, 2 (last 4): deltas 1.5, 2, 3
    np.testing.assert_allclose(buffer.advantages[:, 0], [1.5 + 0.25 * (2 + 0.25 * 3), 2 + 0.25 * 3, 3])
    np.testing.assert_allclose(buffer.returns[:, 0], buffer.advantages[:, 0] + [0, 1, 2])


def test_timeout_bootstrap_per_quantile():
    buffer = fill_buffer(truncated_at_step_1=True)
    # Step 1 is truncated: target_1 = r_1 + gamma * sorted(theta(terminal_obs)) = 2 + [5, 10], no further bootstrap
    # A_0 = [1.5, 0.5] + 0.25 ([7, 12] - [1, 3])
    expected = [[3.0, 4.75], [7.0, 12.0], [5.0, 6.0]]
    np.testing.assert_allclose(buffer.quantile_targets[:, 0], expected)
    # The scalar GAE bootstraps with the distorted terminal value gamma * V_alpha = 5: delta_1 = 2 + 5 - 1
    np.testing.assert_allclose(buffer.advantages[:, 0], [1.5 + 0.25 * 6, 6, 3])
    # Rewards are stored without bootstrap
    np.testing.assert_allclose(buffer.rewards[:, 0], REWARDS)


@pytest.mark.parametrize(
    "gae_lambda, expected",
    [
        # lambda = 1: Monte Carlo samples bootstrapped at the end (step 0 continues step 1's truncated return)
        (1.0, [[4.5, 7.0], [7.0, 12.0], [5.0, 6.0]]),
        # lambda = 0: one-step targets r + gamma theta(s')
        (0.0, [[1.5, 2.5], [7.0, 12.0], [5.0, 6.0]]),
    ],
)
def test_sr_lambda_targets(gae_lambda, expected):
    buffer = fill_buffer(truncated_at_step_1=True, gae_lambda=gae_lambda, target_mode="sr_lambda")
    np.testing.assert_allclose(buffer.quantile_targets[:, 0], expected)


def test_sr_lambda_mixes_samples_and_sorts_them():
    # Each sample of step 1 continues with step 2's target (5 or 6) or bootstraps on theta(s_2) (2 or 4), so step 1's
    # targets are 2 + 0.5 x one of each pair; the buffer keeps each state's targets sorted (4.5 and 4.0 come unsorted)
    possible = [sorted([2 + 0.5 * first, 2 + 0.5 * second]) for first in (5.0, 2.0) for second in (6.0, 4.0)]
    seen = set()
    for seed in range(20):
        np.random.seed(seed)
        buffer = fill_buffer(truncated_at_step_1=False, gae_lambda=0.5, target_mode="sr_lambda")
        targets = buffer.quantile_targets[1, 0].tolist()
        assert targets in possible
        seen.add(tuple(targets))
    assert len(seen) == 4


def test_samples_and_dict_buffer():
    observation_space = spaces.Dict({"policy": spaces.Box(-1, 1, (2,)), "critic": spaces.Box(-1, 1, (3,))})
    buffer = QuantileDictRolloutBuffer(4, observation_space, spaces.Discrete(2), device="cpu", n_envs=2, n_quantiles=5)
    for step in range(4):
        quantiles = th.arange(10, dtype=th.float32).reshape(2, 5) + 10 * step
        obs = {"policy": np.full((2, 2), step), "critic": np.full((2, 3), step)}
        buffer.add(
            obs,
            np.zeros((2, 1)),
            np.ones(2),
            np.zeros(2),
            quantiles.mean(-1),
            th.zeros(2),
            quantiles=quantiles,
            bootstrap_quantiles=np.zeros((2, 5), dtype=np.float32),
        )
    buffer.compute_returns_and_advantage(
        th.zeros(2, 1), np.zeros(2), last_quantiles=th.zeros(2, 5), risk_weights=th.full((5,), 0.2)
    )
    batches = list(buffer.get(batch_size=3))
    assert [len(batch.actions) for batch in batches] == [3, 3, 2]
    for batch in batches:
        assert batch.old_quantiles.shape[1] == 5 and batch.quantile_targets.shape[1] == 5
        # Quantiles stay aligned with their observations
        th.testing.assert_close(batch.old_quantiles[:, 0] // 10, batch.observations["critic"][:, 0])


def fixed_point_of_the_targets(target_mode: str, n_envs: int = 16, n_steps: int = 1024, iterations: int = 40) -> np.ndarray:
    """A tabular critic of one state, rewards drawn from N(1, 1), gamma 0.99, lambda 0.95, 64 quantiles, iterated
    on the buffer's own targets: each iteration collects a rollout, builds its targets and sets the 64 quantiles
    to the quantile-regression minimiser over them (their empirical quantiles at the midpoint levels).

    :return: (mean, std) of the critic's distribution over the last 20 iterations, shape ``(20, 2)``
    """
    n_quantiles, gamma = 64, 0.99
    np.random.seed(0)  # SR(lambda)'s replacement draws
    rewards = np.random.default_rng(0)
    buffer = QuantileRolloutBuffer(
        n_steps,
        spaces.Box(-1, 1, (1,)),
        spaces.Box(-1, 1, (1,)),
        device="cpu",
        gae_lambda=0.95,
        gamma=gamma,
        n_envs=n_envs,
        n_quantiles=n_quantiles,
        target_mode=target_mode,
    )
    levels = (np.arange(n_quantiles) + 0.5) / n_quantiles
    theta = np.full(n_quantiles, 1.0 / (1.0 - gamma))  # the true mean, no spread
    moments = []
    for _ in range(iterations):
        buffer.reset()
        quantiles = th.as_tensor(np.tile(theta, (n_envs, 1)), dtype=th.float32)
        buffer.rewards[:] = rewards.normal(1.0, 1.0, (n_steps, n_envs))
        buffer.quantiles[:] = quantiles.numpy()
        buffer.values[:] = float(theta.mean())
        buffer.compute_returns_and_advantage(
            last_values=quantiles.mean(-1, keepdim=True),
            dones=np.zeros(n_envs),
            last_quantiles=quantiles,
            risk_weights=th.full((n_quantiles,), 1.0 / n_quantiles),
        )
        theta = np.quantile(buffer.quantile_targets.ravel(), levels)
        moments.append((theta.mean(), theta.std()))
    return np.array(moments[-20:])


@pytest.mark.parametrize("target_mode, calibrated", [("sr_lambda", True), ("td_lambda", False)])
def test_the_default_targets_keep_the_spread_of_the_return(target_mode: str, calibrated: bool) -> None:
    """The return of the reward stream N(1, 1) discounted by 0.99 has mean 100 and std 1 / sqrt(1 - 0.99^2) = 7.09.
    SR(lambda), the default, settles within 3 % of that std (issue 36 measured 6.99); TD(lambda)'s quantile-wise
    average of n-step quantile functions settles near 5.2, 27 % too narrow. Both keep the mean."""
    true_std = 1.0 / np.sqrt(1.0 - 0.99**2)
    mean, std = fixed_point_of_the_targets(target_mode).mean(axis=0)
    assert mean == pytest.approx(100.0, abs=0.5)
    assert (abs(std / true_std - 1.0) < 0.03) == calibrated
    if not calibrated:
        assert std == pytest.approx(5.2, abs=0.2)


def test_the_default_target_mode_is_sr_lambda() -> None:
    from sb3_dppo import DPPO

    assert DPPO("MlpPolicy", "CartPole-v1", n_steps=8, batch_size=8).target_mode == "sr_lambda"
    assert QuantileRolloutBuffer(2, spaces.Box(-1, 1, (1,)), spaces.Discrete(2)).target_mode == "sr_lambda"
