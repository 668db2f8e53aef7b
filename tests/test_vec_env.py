"""The batched VecEnv equals N single Go2Biped-v0 envs, and follows SB3's VecEnv contract."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import go2_biped_env  # noqa: F401
from go2_biped_env.vec_env import Go2BipedVecEnv, make_go2_vec_env

# Pushes every 0.4 s, randomization on (default), short episodes: resets, truncations and pushes all happen.
SETTINGS = dict(
    perturbations=dict(push_interval_s=0.4, push_duration_s=0.1, push_force_max=120.0, forearm_force=(0.0, 0.0, -10.0)),
    commands=dict(resample_interval_s=0.5),
    upright_start_fraction=0.3,
    randomization=dict(com_shift=(-0.03, 0.03), kp_factor=(0.8, 1.3), gravity_resample_interval_s=0.3),
)


def _flat(obs):
    return np.concatenate([obs["policy"], obs["critic"]], axis=1) if isinstance(obs, dict) else obs


@pytest.mark.parametrize("privileged, history", [(False, 1), (True, 1), (True, 3)])
def test_batched_env_equals_independent_envs(privileged: bool, history: int) -> None:
    n, steps, horizon = 4, 240, 30
    kwargs = dict(SETTINGS, privileged_obs=privileged, noise=dict(enabled=True), obs_history=history)
    batched = make_go2_vec_env(n, seed=7, max_episode_steps=horizon, **kwargs)
    reference = DummyVecEnv([lambda: gym.make("Go2Biped-v0", max_episode_steps=horizon, **kwargs) for _ in range(n)])
    reference.seed(7)
    for env in (batched, reference):  # a command curriculum on two of the envs, a balance assist on two others
        env.env_method("set_command_velocity_scale", 0.5, indices=[1, 3])
        env.env_method("set_balance_assist", 800.0, indices=[0, 2])
    obs_b, obs_r = batched.reset(), reference.reset()
    np.testing.assert_allclose(_flat(obs_b), _flat(obs_r), atol=1e-6)
    rng = np.random.default_rng(0)
    dones_seen = truncations_seen = pushes_seen = 0
    for step in range(steps):
        if step == steps // 2:  # seeding again mid-run draws the start kinds anew, in both alike
            batched.seed(8)
            reference.seed(8)
            obs_b, obs_r = batched.reset(), reference.reset()
            np.testing.assert_allclose(_flat(obs_b), _flat(obs_r), atol=1e-6)
        action = rng.uniform(-1, 1, size=(n, 12)).astype(np.float32)
        obs_b, rew_b, done_b, info_b = batched.step(action)
        obs_r, rew_r, done_r, info_r = reference.step(action)
        np.testing.assert_allclose(_flat(obs_b), _flat(obs_r), atol=1e-5)
        np.testing.assert_allclose(rew_b, rew_r, rtol=1e-5, atol=1e-7)
        np.testing.assert_array_equal(done_b, done_r)
        for ib, ir in zip(info_b, info_r, strict=True):
            assert ib["termination"] == ir["termination"] and ib["is_upright"] == ir["is_upright"]
            assert ib["reward_terms"].keys() == ir["reward_terms"].keys()
            np.testing.assert_allclose(
                list(ib["reward_terms"].values()), list(ir["reward_terms"].values()), rtol=1e-5, atol=1e-7
            )
            np.testing.assert_allclose(ib["tracking_error"], ir["tracking_error"], atol=1e-6)
            np.testing.assert_allclose(ib["push_force"], ir["push_force"])
            pushes_seen += bool(np.any(ib["push_force"]))
            if "terminal_observation" in ir:
                np.testing.assert_allclose(
                    _flat({k: v[None] for k, v in ib["terminal_observation"].items()})
                    if privileged
                    else ib["terminal_observation"],
                    _flat({k: v[None] for k, v in ir["terminal_observation"].items()})
                    if privileged
                    else ir["terminal_observation"],
                    atol=1e-5,
                )
                assert ib["TimeLimit.truncated"] == ir["TimeLimit.truncated"]
                truncations_seen += ir["TimeLimit.truncated"]
        dones_seen += done_r.sum()
    assert dones_seen > n and truncations_seen > 0 and pushes_seen > 0


def test_vec_env_contract() -> None:
    env = Go2BipedVecEnv(3, privileged_obs=True)
    assert isinstance(env.observation_space, gym.spaces.Dict) and env.action_space.shape == (12,)
    env.seed(1)
    first = env.reset()
    assert first["policy"].shape == (3, 46) and first["critic"].shape == (3, 29)
    assert env.observation_space.contains({k: v[0] for k, v in first.items()})
    _obs, rewards, dones, infos = env.step(np.zeros((3, 12), np.float32))
    assert rewards.shape == (3,) and dones.shape == (3,) and len(infos) == 3
    env.seed(1)
    np.testing.assert_array_equal(env.reset()["policy"], first["policy"])  # seeding reproduces
    env.seed(2)
    assert not np.array_equal(env.reset()["policy"], first["policy"])
    assert env.get_attr("kp") == [25.0] * 3
    with pytest.raises(AttributeError, match="bogus"):
        env.get_attr("bogus")
    env.close()


def test_vec_env_works_under_vecnormalize() -> None:
    env = VecNormalize(make_go2_vec_env(2, seed=0), norm_reward=True)
    env.reset()
    obs, rewards, _, _ = env.step(np.zeros((2, 12), np.float32))
    assert obs.shape == (2, 46) and np.all(np.isfinite(rewards))


def test_command_velocity_scale_shrinks_sampled_velocities_only() -> None:
    """The curriculum hook, reached through SB3 wrappers: scale 0 zeroes (vx, vy, wyaw) of env 1 alone."""
    env = VecNormalize(make_go2_vec_env(2, seed=0, commands=dict(resample_interval_s=0.1)))
    env.env_method("set_command_velocity_scale", 0.0, indices=[1])
    env.reset()
    task = env.venv.task
    for _ in range(12):  # resamples every 5 steps
        env.step(np.zeros((2, 12), np.float32))
        assert np.all(task.command[1, :3] == 0.0)
        assert 0.45 <= task.command[1, 3] <= 0.55 and 2.0 <= task.command[1, 4] <= 3.0  # z^c, f^c: full ranges
    assert np.all(task.command[0, :3] != 0.0)
    env.env_method("set_command_velocity_scale", 0.25)
    env.reset()
    assert np.all(np.abs(task.command[:, :3]) <= [0.2, 0.1, 0.25]) and np.all(task.command[:, :3] != 0.0)
    with pytest.raises(ValueError, match=r"1.5"):
        env.env_method("set_command_velocity_scale", 1.5)
    with pytest.raises(AttributeError, match="'set_command'"):
        env.env_method("set_command", (0.5, 0.0, 0.0))


def test_single_env_command_velocity_scale_through_dummy_vec_env() -> None:
    env = DummyVecEnv([lambda: gym.make("Go2Biped-v0")])
    env.env_method("set_command_velocity_scale", 0.0)
    env.reset()
    assert np.all(env.envs[0].unwrapped.task.command[0, :3] == 0.0)


def _starts_upright(obs: np.ndarray) -> np.ndarray:
    return obs[..., 24] < -0.5  # projected gravity along body x: nose up


def test_each_env_keeps_its_start_kind_across_crashes() -> None:
    """Per-episode draws let a crash re-roll a four-legged start into an upright one (training exploited it)."""
    n_envs = 32
    env = make_go2_vec_env(n_envs, seed=0, max_episode_steps=10, upright_start_fraction=0.5)
    obs = env.reset()
    kinds = _starts_upright(obs)
    assert 8 <= kinds.sum() <= 24
    rng = np.random.default_rng(0)
    resets = np.zeros(n_envs, dtype=int)
    for _ in range(45):
        obs, _, dones, _ = env.step(rng.uniform(-1, 1, (n_envs, 12)).astype(np.float32))
        assert np.all(_starts_upright(obs[dones]) == kinds[dones])  # the fresh episodes' first observations
        resets += dones
    assert np.all(resets >= 4)
    env.seed(1)  # a new seeding draws the kinds anew
    assert np.any(_starts_upright(env.reset()) != kinds)


def test_single_env_draws_its_start_kind_per_seeding() -> None:
    env = gym.make("Go2Biped-v0", upright_start_fraction=0.5)
    seeded = [bool(_starts_upright(env.reset(seed=seed)[0])) for seed in range(12)]
    assert 0 < sum(seeded) < 12
    assert {bool(_starts_upright(env.reset()[0])) for _ in range(6)} == {seeded[-1]}


def test_gymnasium_make_vec_steps_the_batched_env_as_sync_vector_env_of_single_envs() -> None:
    """gymnasium.make_vec reaches the batched physics (its vector entry point) and, in Gymnasium's SAME_STEP autoreset
    mode, gives what SyncVectorEnv of gymnasium.make envs gives: observations, rewards, terminations, truncations and
    the ended episodes' final observations, from the same seeds and actions."""
    from gymnasium.vector import AutoresetMode

    from go2_biped_env.gym_vector import Go2BipedVectorEnv

    kwargs = dict(num_envs=3, max_episode_steps=25, randomization={"enabled": False})
    ours = gym.make_vec("Go2Biped-v0", **kwargs)
    sync = gym.make_vec(
        "Go2Biped-v0", vectorization_mode="sync", vector_kwargs=dict(autoreset_mode=AutoresetMode.SAME_STEP), **kwargs
    )
    assert isinstance(ours, Go2BipedVectorEnv) and ours.observation_space == sync.observation_space
    np.testing.assert_array_equal(ours.reset(seed=5)[0], sync.reset(seed=5)[0])
    rng = np.random.default_rng(0)
    ended = {"terminated": 0, "truncated": 0}
    for _ in range(60):
        actions = rng.uniform(-1, 1, (3, 12)).astype(np.float32) * rng.choice([0.0, 1.0])  # some still, some wild
        (obs, reward, terminated, truncated, info), expected = ours.step(actions), sync.step(actions)
        np.testing.assert_array_equal(obs, expected[0])
        np.testing.assert_allclose(reward, expected[1], rtol=1e-6)
        np.testing.assert_array_equal(terminated, expected[2])
        np.testing.assert_array_equal(truncated, expected[3])
        for k in np.flatnonzero(terminated | truncated):
            np.testing.assert_array_equal(info["final_obs"][k], expected[4]["final_obs"][k])
        ended["terminated"] += int(terminated.sum())
        ended["truncated"] += int(truncated.sum())
    assert ended["terminated"] > 0 and ended["truncated"] > 0
    ours.close()
    sync.close()


def test_the_actor_history_shifts_each_step_and_starts_afresh_with_each_episode() -> None:
    env = make_go2_vec_env(2, seed=0, max_episode_steps=3, obs_history=3)
    frame = env.settings.actor_frame_dim
    first = env.reset().reshape(2, 3, frame)
    assert (first == first[:, :1]).all()  # an episode's first observation repeats its frame
    second = env.step(np.zeros((2, 12)))[0].reshape(2, 3, frame)
    np.testing.assert_array_equal(second[:, 1:], first[:, :2])  # newest first, the oldest dropped
    assert not np.array_equal(second[:, 0], second[:, 1])
    env.step(np.zeros((2, 12)))
    obs, _, dones, infos = env.step(np.zeros((2, 12)))  # the time limit: both episodes end
    assert dones.all()
    for i in range(2):
        terminal, fresh = infos[i]["terminal_observation"].reshape(3, frame), obs[i].reshape(3, frame)
        assert not np.array_equal(terminal[0], terminal[1]) and (fresh == fresh[:1]).all()
    assert env.observation_space.shape == (3 * frame,)
