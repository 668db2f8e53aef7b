"""DPPO as a general SB3 algorithm: policy aliases beyond the Go2's, plain Dict observations, clear errors."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.envs import FakeImageEnv

from go2_biped_env import Go2BipedEnv
from sb3_dppo import DPPO

TINY = dict(n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu", n_quantiles=8)


class TwoKeyEnv(gym.Env):
    """A Dict observation without the "policy"/"critic" layout; the reward depends on both keys."""

    observation_space = spaces.Dict({"a": spaces.Box(-1, 1, (2,)), "b": spaces.Box(-1, 1, (3,))})
    action_space = spaces.Box(-1, 1, (1,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._obs = {
            k: self.np_random.uniform(-1, 1, s.shape).astype(np.float32) for k, s in self.observation_space.spaces.items()
        }
        return self._obs, {}

    def step(self, action):
        reward = -float((action[0] - self._obs["a"][0] - self._obs["b"][0]) ** 2)
        return self.reset()[0], reward, False, False, {}


def _roundtrip(model: DPPO, obs, tmp_path: Path) -> None:
    model.learn(64)
    model.save(tmp_path / "model.zip")
    loaded = DPPO.load(tmp_path / "model.zip", device="cpu")
    np.testing.assert_allclose(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0], rtol=1e-5, atol=1e-6
    )


def test_multi_input_policy_on_a_plain_dict_env_reads_every_key(tmp_path: Path) -> None:
    env = TwoKeyEnv()
    model = DPPO("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16]), **TINY)
    assert model.policy.actor_obs_key is None and model.policy.share_features_extractor  # SB3's behaviour
    obs, _ = env.reset(seed=1)
    _roundtrip(model, obs, tmp_path)


def test_the_go2_layout_picks_the_asymmetric_actor() -> None:
    model = DPPO("MultiInputPolicy", Go2BipedEnv(privileged_obs=True), policy_kwargs=dict(net_arch=[16]), **TINY)
    assert model.policy.actor_obs_key == "policy" and not model.policy.share_features_extractor


def test_cnn_policy_on_images(tmp_path: Path) -> None:
    env = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=False)
    model = DPPO("CnnPolicy", env, policy_kwargs=dict(net_arch=[16], features_extractor_kwargs=dict(features_dim=16)), **TINY)
    assert type(model.policy.features_extractor).__name__ == "NatureCNN"
    obs, _ = env.reset(seed=0)
    _roundtrip(model, obs, tmp_path)


@pytest.mark.parametrize(
    "kwargs, bad",
    [
        (dict(n_quantiles=0), "n_quantiles=0"),
        (dict(n_quantiles=2.5), "n_quantiles=2.5"),
        (dict(huber_kappa=0.0), "huber_kappa=0.0"),
        (dict(n_epochs=0), "n_epochs=0"),
        (dict(target_kl=-0.1), "target_kl=-0.1"),
        (dict(quantile_loss="l2"), "'l2'"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, bad: str) -> None:
    with pytest.raises(ValueError, match=bad):
        DPPO("MlpPolicy", "Pendulum-v1", **kwargs)


def test_wrong_action_shape_is_named() -> None:
    env = Go2BipedEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of shape \(11,\): Go2Biped takes \(12,\)"):
        env.step(np.zeros(11))


@pytest.mark.parametrize("env_class", ["IdentityEnv", "IdentityEnvBox", "IdentityEnvMultiDiscrete", "IdentityEnvMultiBinary"])
def test_every_action_space_learns_saves_loads_and_predicts_alike(env_class: str, tmp_path: Path) -> None:
    from stable_baselines3.common import envs

    env = getattr(envs, env_class)(**({"dim": 3} if env_class != "IdentityEnvBox" else {}))
    model = DPPO("MlpPolicy", env, policy_kwargs=dict(net_arch=[16]), **TINY)
    obs, _ = env.reset(seed=0)
    _roundtrip(model, obs, tmp_path)
    params = model.get_parameters()
    fresh = DPPO("MlpPolicy", env, policy_kwargs=dict(net_arch=[16]), **{**TINY, "seed": 5})
    fresh.set_parameters(params)
    np.testing.assert_allclose(fresh.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_vec_env_wrappers_and_subprocesses() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecFrameStack, VecNormalize

    stacked = VecNormalize(VecFrameStack(make_vec_env("CartPole-v1", n_envs=2, seed=0), n_stack=3))
    model = DPPO("MlpPolicy", stacked, policy_kwargs=dict(net_arch=[16]), **TINY).learn(64)
    assert model.observation_space.shape == (12,)
    subprocesses = make_vec_env("CartPole-v1", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        DPPO("MlpPolicy", subprocesses, policy_kwargs=dict(net_arch=[16]), **TINY).learn(64)
    finally:
        subprocesses.close()
