"""DPPO on SB3's goal and image Dict observations, and the explicit actor-critic split (``actor_obs_keys``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv, SimpleMultiObsEnv

from sb3_dppo import DPPO
from tests.test_dppo_general import TwoKeyEnv

TINY = dict(n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu", n_quantiles=8)


def _learn_save_load_predict(model: DPPO, tmp_path: Path) -> DPPO:
    """Learns briefly, then checks that the reloaded model predicts the same actions on fresh observations."""
    model.learn(64)
    model.save(tmp_path / "model.zip")
    loaded = DPPO.load(tmp_path / "model.zip", device="cpu")
    obs = model.get_env().reset()
    for _ in range(5):
        actions = model.predict(obs, deterministic=True)[0]
        np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], actions, rtol=1e-5, atol=1e-6)
        obs = model.get_env().step(actions)[0]
    return loaded


@pytest.mark.parametrize(
    "env_kwargs",
    [dict(), dict(continuous=True), dict(discrete_obs_space=True), dict(image_obs_space=True)],
    ids=["multibinary", "continuous", "discrete_obs", "image_obs"],
)
def test_goal_env(env_kwargs: dict, tmp_path: Path) -> None:
    env = make_vec_env(lambda: BitFlippingEnv(n_bits=4, **env_kwargs), n_envs=2, seed=0)
    model = DPPO("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16]), **TINY)
    assert model.policy.actor_obs_keys is None  # a goal env has no actor/critic layout: the actor reads all keys
    loaded = _learn_save_load_predict(model, tmp_path)
    assert set(loaded.policy.features_extractor.extractors) == {"observation", "achieved_goal", "desired_goal"}


@pytest.mark.parametrize("actor_obs_keys, actor_features", [(None, 8 + 5), (["vec"], 5), (["img"], 8)])
def test_dict_with_an_image_and_a_vector(actor_obs_keys: list[str] | None, actor_features: int, tmp_path: Path) -> None:
    env = make_vec_env(SimpleMultiObsEnv, n_envs=2, seed=0)
    policy_kwargs = dict(net_arch=[16], features_extractor_kwargs=dict(cnn_output_dim=8), actor_obs_keys=actor_obs_keys)
    model = DPPO("MultiInputPolicy", env, policy_kwargs=policy_kwargs, **TINY)
    # CombinedExtractor: a NatureCNN of cnn_output_dim=8 features for the (64, 64, 1) image, the 5-vector flattened
    assert model.policy.pi_features_extractor.features_dim == actor_features
    assert model.policy.vf_features_extractor.features_dim == 8 + 5
    loaded = _learn_save_load_predict(model, tmp_path)
    assert loaded.policy.actor_obs_keys == actor_obs_keys


class ThreeKeyEnv(TwoKeyEnv):
    """A Dict observation of three vectors; the reward depends on "a" and "b"."""

    observation_space = spaces.Dict({"a": spaces.Box(-1, 1, (2,)), "b": spaces.Box(-1, 1, (3,)), "c": spaces.Box(-1, 1, (4,))})


def test_actor_reads_the_listed_keys_and_the_critic_all(tmp_path: Path) -> None:
    model = DPPO("MultiInputPolicy", ThreeKeyEnv(), policy_kwargs=dict(net_arch=[16], actor_obs_keys=["b", "a"]), **TINY)
    policy = model.policy
    assert policy.actor_obs_keys == ["a", "b"]  # in the order of the observation space
    assert policy.pi_features_extractor.features_dim == 5 and policy.mlp_extractor.policy_net[0].in_features == 5
    assert policy.vf_features_extractor.features_dim == 9 and policy.mlp_extractor.value_net[0].in_features == 9

    generator = th.Generator().manual_seed(0)
    obs = {key: th.rand(16, *space.shape, generator=generator) * 2 - 1 for key, space in ThreeKeyEnv.observation_space.items()}
    changed_c = {**obs, "c": -obs["c"]}
    changed_b = {**obs, "b": -obs["b"]}
    with th.no_grad():
        mean = policy.get_distribution(obs).distribution.mean
        th.testing.assert_close(policy.get_distribution(changed_c).distribution.mean, mean, rtol=0, atol=0)
        assert not th.allclose(policy.get_distribution(changed_b).distribution.mean, mean)
        assert th.all(th.abs(policy.predict_values(changed_c) - policy.predict_values(obs)) > 1e-7)
    np.testing.assert_array_equal(
        model.predict({k: v.numpy() for k, v in changed_c.items()}, deterministic=True)[0],
        model.predict({k: v.numpy() for k, v in obs.items()}, deterministic=True)[0],
    )

    model.learn(64)
    model.save(tmp_path / "model.zip")
    loaded = DPPO.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.actor_obs_keys == ["a", "b"]
    with th.no_grad():
        th.testing.assert_close(loaded.policy.predict_values(obs), model.policy.predict_values(obs))
        th.testing.assert_close(
            loaded.policy.get_distribution(obs).distribution.mean, policy.get_distribution(obs).distribution.mean
        )


def test_the_single_key_form_is_a_one_key_list() -> None:
    env = ThreeKeyEnv()
    old = DPPO("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16], actor_obs_key="c"), **TINY).policy
    new = DPPO("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16], actor_obs_keys=["c"]), **TINY).policy
    assert old.actor_obs_keys == new.actor_obs_keys == ["c"] and old.actor_obs_key == "c"
    assert old.state_dict().keys() == new.state_dict().keys()
    symmetric = DPPO("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16], actor_obs_key=None), **TINY).policy
    assert symmetric.actor_obs_keys is None and symmetric.share_features_extractor
    two_keys = DPPO("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16], actor_obs_keys=["a", "c"]), **TINY).policy
    assert two_keys.actor_obs_key is None


@pytest.mark.parametrize(
    "policy_kwargs, message",
    [
        (dict(actor_obs_keys="a"), "non-empty list .* got 'a'"),
        (dict(actor_obs_keys=[]), r"non-empty list .* got \[\]"),
        (dict(actor_obs_keys=["a", "z"]), r"\['z'\] are not observation keys"),
        (dict(actor_obs_keys=["a", "a"]), r"\['a', 'a'\] has repeated keys"),
        (dict(actor_obs_keys=["a"], actor_obs_key="b"), r"actor_obs_keys=\['a'\] or actor_obs_key='b', not both"),
        (dict(actor_obs_keys=["a"], share_features_extractor=True), "share_features_extractor=False"),
    ],
)
def test_bad_actor_obs_keys_are_named(policy_kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        DPPO("MultiInputPolicy", ThreeKeyEnv(), policy_kwargs=policy_kwargs, **TINY)
