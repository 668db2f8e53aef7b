"""Symmetry data augmentation in DPPO and sb3_dppo's PPO: each minibatch trains with its mirror image."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo import DPPO, PPO


class GoToZero(gym.Env):
    """x' = x + 0.1 a, reward -|x'|: symmetric under x -> -x, a -> -a. Episodes start at x in [1, 2] and last 10
    steps, so x never falls below 0."""

    observation_space = spaces.Box(-10.0, 10.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.x, self.t = self.np_random.uniform(1.0, 2.0), 0
        return np.array([self.x], np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.x = float(np.clip(self.x + 0.1 * np.clip(action[0], -1, 1), -10, 10))
        self.t += 1
        return np.array([self.x], np.float32), -abs(self.x), False, self.t >= 10, {}


def negate(observations: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return -observations, -actions


KWARGS = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu", policy_kwargs=dict(net_arch=[16]))


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_each_minibatch_carries_its_mirror_image(algo: type) -> None:
    env = VecNormalize(make_vec_env(GoToZero, n_envs=2, seed=0), norm_reward=False)
    model = algo("MlpPolicy", env, symmetry_augmentation=negate, **KWARGS)
    seen = []
    evaluate = model.policy.evaluate_actions
    model.policy.evaluate_actions = lambda obs, actions: (seen.append((obs.clone(), actions.clone())), evaluate(obs, actions))[
        1
    ]
    model.learn(128)
    assert len(seen) == 2 * (2 * 64 // 32)  # two updates of 2 epochs x 4 minibatches: no extra gradient steps
    normalizer = model.get_env()
    for obs, actions in seen:
        assert len(obs) == 2 * 32
        original, mirrored = obs[:32].numpy(), obs[32:].numpy()
        # the mirror acts on raw observations: unnormalized, negated, normalized again with the same statistics
        np.testing.assert_allclose(mirrored, normalizer.normalize_obs(-normalizer.unnormalize_obs(original)), atol=1e-5)
        assert not np.allclose(mirrored, -original, atol=1e-3)  # the mean is not 0: plain negation would be wrong
        np.testing.assert_array_equal(actions[32:], -actions[:32])


def test_dict_observations_are_mirrored_key_by_key() -> None:
    env = make_vec_env(
        lambda: gym.wrappers.TransformObservation(
            GoToZero(),
            lambda obs: {"a": obs, "b": 2 * obs},
            spaces.Dict(a=GoToZero.observation_space, b=spaces.Box(-20, 20, (1,), np.float32)),
        ),
        2,
    )

    def mirror(obs: dict, actions: np.ndarray) -> tuple[dict, np.ndarray]:
        return {"a": -obs["a"], "b": -obs["b"]}, -actions

    model = DPPO("MultiInputPolicy", env, symmetry_augmentation=mirror, **KWARGS)
    batch = model._augmented(next(iter(_one_rollout(model).get(16))))
    for key in ("a", "b"):
        np.testing.assert_array_equal(batch.observations[key][16:], -batch.observations[key][:16])
    np.testing.assert_array_equal(batch.quantile_targets[16:], batch.quantile_targets[:16])
    np.testing.assert_array_equal(batch.advantages[16:], batch.advantages[:16])


def _one_rollout(model: DPPO):
    model.learn(64)
    return model.rollout_buffer


@pytest.mark.slow
@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_the_mirror_teaches_the_states_it_never_visits(algo: type) -> None:
    """x < 0 is seen only through the mirror: there the augmented policy pushes up (towards 0), while the plain
    one carries over what it learned at x > 0 and pushes down."""
    kwargs = dict(KWARGS, n_steps=128, n_epochs=10, learning_rate=3e-3, policy_kwargs=dict(net_arch=[32]))

    def action_at_minus_one_and_a_half(augment: bool) -> float:
        model = algo(
            "MlpPolicy", make_vec_env(GoToZero, n_envs=4, seed=0), symmetry_augmentation=negate if augment else None, **kwargs
        ).learn(6_000)
        return float(model.predict(np.array([[-1.5]], np.float32), deterministic=True)[0][0, 0])

    at_positive = (
        algo("MlpPolicy", make_vec_env(GoToZero, n_envs=4, seed=0), symmetry_augmentation=negate, **kwargs)
        .learn(6_000)
        .predict(np.array([[1.5]], np.float32), deterministic=True)[0][0, 0]
    )
    assert at_positive < -0.5  # it learned the task where it trains
    assert action_at_minus_one_and_a_half(augment=True) > 0.5
    assert action_at_minus_one_and_a_half(augment=False) < 0.0


def test_the_import_path_is_saved_and_resolved_again(tmp_path: Path) -> None:
    model = DPPO(
        "MlpPolicy",
        make_vec_env(GoToZero, n_envs=2),
        symmetry_augmentation="tests.test_symmetry_augmentation.negate",
        **KWARGS,
    )
    model.save(tmp_path / "model.zip")
    loaded = DPPO.load(tmp_path / "model.zip", device="cpu")
    assert loaded.symmetry_augmentation == "tests.test_symmetry_augmentation.negate"
    assert loaded._mirror(np.ones((1, 1)), np.ones((1, 1)))[0][0, 0] == -1.0


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_the_policy_change_is_measured_on_the_collected_samples(algo: type) -> None:
    """A policy that is not symmetric (its mean is 0.5 everywhere) gives its mirror images a ratio far from 1
    before any update; the clip fraction, the approx KL and DPPO's target_kl stop must not count them."""
    model = algo(
        "MlpPolicy",
        make_vec_env(GoToZero, n_envs=2, seed=0),
        symmetry_augmentation=negate,
        learning_rate=1e-8,  # the policy barely moves: only the mirror images could trip the early stop
        target_kl=0.01 if algo is DPPO else None,
        **{**KWARGS, "n_epochs": 3, "policy_kwargs": dict(net_arch=[16], log_std_init=np.log(0.1))},
    )
    with th.no_grad():
        model.policy.action_net.bias.fill_(0.5)
    model.learn(64)
    logged = model.logger.name_to_value
    assert model._n_updates == 3  # all epochs ran; counting the mirror images, DPPO would stop after the first
    assert logged["train/clip_fraction"] == 0.0 and abs(logged["train/approx_kl"]) < 1e-6
    assert logged["train/mirror_clip_fraction"] > 0.9  # a mirrored action is 10 stds from the policy's mean


def test_ppo_refuses_target_kl_with_the_augmentation() -> None:
    with pytest.raises(ValueError, match=r"target_kl=0\.02 with symmetry_augmentation"):
        PPO("MlpPolicy", make_vec_env(GoToZero, n_envs=2), symmetry_augmentation=negate, target_kl=0.02, **KWARGS)


@pytest.mark.parametrize(
    "mirror, message",
    [
        ("no_such_module.mirror", "symmetry_augmentation 'no_such_module.mirror' names nothing importable"),
        (lambda obs, actions: (2 * obs, -actions), "applied twice does not give back the observations"),
        (lambda obs, actions: (obs[:, :0], actions), "turns observations of shape"),
    ],
)
def test_a_bad_mirror_is_named(mirror, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        DPPO("MlpPolicy", make_vec_env(GoToZero, n_envs=2), symmetry_augmentation=mirror, **KWARGS)


def test_go2_mirror_batch_passes_the_check_on_the_privileged_layout() -> None:
    from go2_biped_env.vec_env import make_go2_vec_env

    env = make_go2_vec_env(2, privileged_obs=True)
    model = DPPO(
        "MultiInputPolicy",
        env,
        symmetry_augmentation="go2_biped_env.symmetry.mirror_batch",
        n_steps=8,
        batch_size=8,
        n_epochs=1,
        device="cpu",
        policy_kwargs=dict(net_arch=[16]),
    )
    model.learn(16)
    assert th.isfinite(next(model.policy.parameters())).all()
