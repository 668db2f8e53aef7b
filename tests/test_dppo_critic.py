"""The quantile critic learns known return distributions, and alpha steers the policy's risk preference."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_dppo import DPPO
from sb3_dppo.common.utils import quantile_midpoints


class TwoPointRewardEnv(gym.Env):
    """One step, constant observation, reward 0 or 10 with probability 1/2 each."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        reward = 10.0 * float(self.np_random.random() < 0.5)
        return np.zeros(1, dtype=np.float32), reward, True, False, {}


class SafeOrRiskyEnv(gym.Env):
    """
    Two steps. At the start, action 0 leads to a "safe" state paying 0, action 1 to a "risky" state paying
    ``risky_mean - 5`` or ``risky_mean + 5`` with probability 1/2 each. The second action is irrelevant.
    Observations are one-hot: [start, safe, risky].
    """

    observation_space = spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, risky_mean: float):
        self.risky_mean = risky_mean

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = 0
        return np.eye(3, dtype=np.float32)[0], {}

    def step(self, action):
        if self.state == 0:
            self.state = 1 + int(action)
            return np.eye(3, dtype=np.float32)[self.state], 0.0, False, False, {}
        if self.state == 1:
            reward = 0.0
        else:
            reward = self.risky_mean + (5.0 if self.np_random.random() < 0.5 else -5.0)
        return np.eye(3, dtype=np.float32)[self.state], reward, True, False, {}


def test_critic_learns_two_point_distribution():
    env = make_vec_env(TwoPointRewardEnv, n_envs=4, seed=0)
    model = DPPO(
        "MlpPolicy",
        env,
        n_steps=64,
        batch_size=64,
        n_epochs=4,
        learning_rate=1e-3,
        n_quantiles=32,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
    )
    model.learn(8_000)
    with th.no_grad():
        learned = th.sort(model.policy.predict_quantiles(th.zeros(1, 1))[0]).values
    true = th.where(quantile_midpoints(32) < 0.5, 0.0, 10.0)
    # W1 between two distributions with N equally weighted atoms: mean distance of the sorted atoms
    wasserstein_1 = th.mean(th.abs(learned - true)).item()
    assert wasserstein_1 <= 0.05 * 10.0
    # The learned value is the mean, 5, and the lowest/highest quantiles are at the two atoms
    assert learned.mean().item() == pytest.approx(5.0, abs=0.5)
    assert abs(learned[0].item()) < 1.0 and abs(learned[-1].item() - 10.0) < 1.0


SAFE, RISKY = 0, 1


@pytest.mark.parametrize(
    "alpha, risky_mean, preferred_action",
    [
        # Wang's value of the risky return is risky_mean - 3.83 alpha, the safe one's is 0
        (0.5, 1.0, SAFE),
        (0.0, 1.0, RISKY),
        (-0.5, -1.0, RISKY),
        (0.0, -1.0, SAFE),
    ],
)
def test_risk_preference(alpha, risky_mean, preferred_action):
    env = make_vec_env(SafeOrRiskyEnv, n_envs=4, seed=1, env_kwargs=dict(risky_mean=risky_mean))
    model = DPPO(
        "MlpPolicy",
        env,
        n_steps=64,
        batch_size=128,
        n_epochs=4,
        # With lambda = 1 the advantage of the first action would be the (undistorted) Monte Carlo return
        gae_lambda=0.0,
        gamma=1.0,
        learning_rate=1e-3,
        n_quantiles=32,
        alpha=alpha,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=1,
    )
    model.learn(12_000)
    start = th.as_tensor(np.eye(3, dtype=np.float32)[:1])
    with th.no_grad():
        probs = model.policy.get_distribution(start).distribution.probs[0]
    assert probs[preferred_action].item() > 0.9
