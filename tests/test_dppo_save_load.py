"""Saving, loading and resuming DPPO, and the asymmetric actor-critic MultiInputPolicy."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_dppo import DPPO, RiskAdaptiveCallback, WangRiskMeasure
from sb3_dppo.dppo.policies import MultiInputQuantileActorCriticPolicy, QuantileActorCriticPolicy


class ConstantObsEnv(gym.Env):
    """Constant observation, reward 1 or 3 with probability 1/2, episodes of 5 steps (truncated)."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.steps = 0
        return np.full(2, 0.5, dtype=np.float32), {}

    def step(self, action):
        self.steps += 1
        reward = 1.0 + 2.0 * float(self.np_random.random() < 0.5)
        return np.full(2, 0.5, dtype=np.float32), reward, False, self.steps == 5, {}


class PrivilegedObsEnv(gym.Env):
    """Dict observations: the actor's "policy" key and the critic's privileged "critic" key."""

    observation_space = spaces.Dict({"policy": spaces.Box(-1.0, 1.0, shape=(3,)), "critic": spaces.Box(-1.0, 1.0, shape=(2,))})
    action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.steps = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self.steps += 1
        obs = self.observation_space.sample()
        return obs, float(obs["critic"][0] + (action == 1)), False, self.steps == 8, {}


def test_save_load_identical_predictions(tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = DPPO(
        "MlpPolicy", env, n_steps=64, batch_size=64, n_quantiles=16, alpha=0.3, policy_kwargs=dict(net_arch=[16]), seed=0
    )
    model.learn(256)
    model.alpha = 0.4
    model.save(tmp_path / "dppo")
    loaded = DPPO.load(tmp_path / "dppo", env=env)

    assert loaded.alpha == 0.4
    assert loaded.n_quantiles == 16
    assert isinstance(loaded.risk_measure, WangRiskMeasure)
    assert isinstance(loaded.policy, QuantileActorCriticPolicy)
    observations = np.stack([env.observation_space.sample() for _ in range(8)])
    np.testing.assert_array_equal(
        model.predict(observations, deterministic=True)[0], loaded.predict(observations, deterministic=True)[0]
    )
    obs_tensor = th.as_tensor(observations)
    with th.no_grad():
        th.testing.assert_close(model.policy.predict_quantiles(obs_tensor), loaded.policy.predict_quantiles(obs_tensor))
        th.testing.assert_close(model.policy.predict_values(obs_tensor), loaded.policy.predict_values(obs_tensor))
    # The risk weights of the last rollout (alpha = 0.3) are part of the policy
    th.testing.assert_close(loaded.policy.risk_weights, WangRiskMeasure().weights(16, 0.3))
    # The policy alone can be saved and loaded too
    model.policy.save(tmp_path / "policy")
    policy = QuantileActorCriticPolicy.load(tmp_path / "policy")
    with th.no_grad():
        th.testing.assert_close(policy.predict_values(obs_tensor), model.policy.predict_values(obs_tensor))


def run_alpha_schedule(segments: list[int], tmp_path) -> list[float]:
    """Alphas used by every rollout, training in ``segments`` with save and load between them."""
    used_alphas: list[float] = []

    class RecordAlpha(RiskAdaptiveCallback):
        def _on_rollout_start(self) -> None:
            used_alphas.append(self.model.alpha)

    env = make_vec_env(ConstantObsEnv, n_envs=2, seed=0)
    # No learning: the critic, hence CV, stays fixed and the schedule only depends on the time step
    model = DPPO("MlpPolicy", env, n_steps=8, batch_size=16, learning_rate=0.0, n_quantiles=8, seed=0)
    with th.no_grad():
        model.policy.value_net.bias.copy_(th.linspace(5.0, 15.0, 8))  # CV about 0.3
    for index, segment in enumerate(segments):
        if index > 0:
            model.save(tmp_path / "dppo")
            model = DPPO.load(tmp_path / "dppo", env=env)
        callback = RecordAlpha(alpha_0=0.2, alpha_T=-0.2, total_timesteps=sum(segments))
        model.learn(segment, callback=callback, reset_num_timesteps=index == 0)
    used_alphas.append(model.alpha)
    return used_alphas


def test_resume_continues_alpha_schedule(tmp_path):
    uninterrupted = run_alpha_schedule([160], tmp_path)
    resumed = run_alpha_schedule([64, 96], tmp_path)
    assert len(uninterrupted) == 11
    assert uninterrupted[0] == 0.2 and uninterrupted[-1] < 0.0
    assert np.all(np.diff(uninterrupted) < 0)
    np.testing.assert_array_equal(resumed, uninterrupted)


def test_asymmetric_actor_critic(tmp_path):
    env = make_vec_env(PrivilegedObsEnv, n_envs=2, seed=0)
    model = DPPO("MultiInputPolicy", env, n_steps=32, batch_size=32, n_quantiles=8, policy_kwargs=dict(net_arch=[16]), seed=0)
    assert isinstance(model.policy, MultiInputQuantileActorCriticPolicy)
    model.learn(128)

    def evaluate(policy_obs: th.Tensor, critic_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        obs = {"policy": policy_obs, "critic": critic_obs}
        with th.no_grad():
            _, values, _, _ = model.policy.forward_with_quantiles(obs)
            return model.policy.get_distribution(obs).distribution.probs, values

    generator = th.Generator().manual_seed(0)
    policy_obs, critic_obs = th.rand(16, 3, generator=generator), th.rand(16, 2, generator=generator)
    probs, values = evaluate(policy_obs, critic_obs)
    perturbed_probs, perturbed_values = evaluate(policy_obs, -critic_obs)
    th.testing.assert_close(perturbed_probs, probs, rtol=0, atol=0)
    assert th.all(th.abs(perturbed_values - values) > 1e-6)
    assert not th.allclose(evaluate(-policy_obs, critic_obs)[0], probs)
    # The actor's first layer only has the inputs of the "policy" key
    assert model.policy.mlp_extractor.policy_net[0].in_features == 3
    assert model.policy.mlp_extractor.value_net[0].in_features == 5

    model.save(tmp_path / "dppo")
    loaded = DPPO.load(tmp_path / "dppo", env=env)
    assert loaded.policy.actor_obs_key == "policy"
    obs = {"policy": policy_obs, "critic": critic_obs}
    with th.no_grad():
        th.testing.assert_close(loaded.policy.predict_values(obs), model.policy.predict_values(obs))


def test_policy_argument_errors():
    env = make_vec_env(PrivilegedObsEnv, n_envs=1, seed=0)
    with pytest.raises(ValueError, match="'privileged'"):
        DPPO("MultiInputPolicy", env, policy_kwargs=dict(actor_obs_key="privileged"))
    with pytest.raises(ValueError, match="share_features_extractor"):
        DPPO("MultiInputPolicy", env, policy_kwargs=dict(share_features_extractor=True))
    # Symmetric multi-input policy
    model = DPPO("MultiInputPolicy", env, n_steps=8, batch_size=8, policy_kwargs=dict(actor_obs_key=None, net_arch=[8]))
    model.learn(16)
    with pytest.raises(ValueError, match="'l2'"):
        DPPO("MlpPolicy", "CartPole-v1", quantile_loss="l2")
    with pytest.raises(ValueError, match="'gae'"):
        DPPO("MlpPolicy", "CartPole-v1", target_mode="gae")
    with pytest.raises(ValueError, match="'nope'"):
        DPPO("MlpPolicy", "CartPole-v1", risk_measure="nope")
