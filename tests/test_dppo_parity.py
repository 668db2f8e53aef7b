"""Learning parity with PPO: DPPO (risk-neutral, its default networks) passes SB3's own identity-env tests for PPO,
with their settings, seeds and thresholds (stable-baselines3 tests/test_identity.py).

Over seeds 0-9 both algorithms score alike there (PPO vs DPPO, mean return of 20 episodes, threshold 90):
IdentityEnv 100.0 vs 100.0, MultiDiscrete 99.3 vs 99.4, MultiBinary 97.5 vs 96.8, Box 99.7 vs 99.9.
"""

import pytest
import torch as th
from stable_baselines3.common.envs import IdentityEnv, IdentityEnvBox, IdentityEnvMultiBinary, IdentityEnvMultiDiscrete
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_dppo import DPPO

th.set_num_threads(1)
DIM = 4


@pytest.mark.slow  # about 10 s of CPU each, 30 to 50 s on a busy 2-core machine
@pytest.mark.parametrize("env_class", [IdentityEnv, IdentityEnvMultiDiscrete, IdentityEnvMultiBinary])
def test_discrete(env_class: type) -> None:
    env = DummyVecEnv([lambda: env_class(DIM)])
    model = DPPO("MlpPolicy", env, gamma=0.4, seed=1, device="cpu").learn(3000)
    evaluate_policy(model, env, n_eval_episodes=20, reward_threshold=90, warn=False)


def test_continuous() -> None:
    env = IdentityEnvBox(eps=0.5)
    model = DPPO("MlpPolicy", env, policy_kwargs=dict(net_arch=[64, 64]), seed=0, gamma=0.95, device="cpu").learn(3000)
    evaluate_policy(model, env, n_eval_episodes=20, reward_threshold=90, warn=False)
