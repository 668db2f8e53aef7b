"""SB3 PPO with the asymmetric actor-critic policy: the actor ignores the privileged key."""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO

from sb3_dppo import AsymmetricActorCriticPolicy


class DictObsEnv:
    """Minimal ``Dict`` observation space with a ``"policy"`` and a ``"critic"`` key."""

    observation_space = spaces.Dict({"policy": spaces.Box(-1, 1, (3,)), "critic": spaces.Box(-1, 1, (2,))})
    action_space = spaces.Box(-1, 1, (2,))


def test_ppo_actor_reads_only_policy_key() -> None:
    th.manual_seed(0)
    policy = AsymmetricActorCriticPolicy(DictObsEnv.observation_space, DictObsEnv.action_space, lambda _: 1e-3, net_arch=[16])
    obs = {"policy": th.rand(4, 3), "critic": th.rand(4, 2)}
    shifted = {"policy": obs["policy"], "critic": obs["critic"] + 1.0}
    with th.no_grad():
        assert th.equal(policy.get_distribution(obs).distribution.mean, policy.get_distribution(shifted).distribution.mean)
        assert not th.allclose(policy.predict_values(obs), policy.predict_values(shifted))
    assert policy.mlp_extractor.policy_net[0].in_features == 3  # the actor MLP is fed the 3 policy inputs only


def test_ppo_learns_with_it_and_reloads(tmp_path) -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.envs import SimpleMultiObsEnv

    env = make_vec_env(lambda: SimpleMultiObsEnv(), n_envs=2)
    model = PPO(
        AsymmetricActorCriticPolicy,
        env,
        n_steps=16,
        batch_size=32,
        seed=0,
        policy_kwargs=dict(actor_obs_key="vec", net_arch=[16]),
    )
    model.learn(64)
    model.save(tmp_path / "m")
    loaded = PPO.load(tmp_path / "m", env=env)
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.policy.actor_obs_key == "vec"
