"""The Go2's left-right mirror: an involution, and a symmetry of the simulated physics and observations."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from go2_biped_env import Go2BipedEnv
from go2_biped_env.core import ACTOR_LAYOUTS, MAX_OBS_HISTORY, TaskSettings
from go2_biped_env.symmetry import (
    mirror_action,
    mirror_actor_observation,
    mirror_batch,
    mirror_command,
    mirror_joints,
    mirror_privileged_observation,
    mirror_state,
)

QUIET = dict(randomization={"enabled": False}, perturbations={"push_force_max": 0.0})


@pytest.mark.parametrize("settings", [{}, {"imu_gyro": True}, {"gait_clock": False, "imu_gyro": True}, {"gait_clock": False}])
def test_mirroring_twice_is_the_identity(settings: dict) -> None:
    s = TaskSettings.from_kwargs(**settings)
    obs = np.random.default_rng(0).normal(size=(5, s.actor_obs_dim))
    np.testing.assert_array_equal(mirror_actor_observation(mirror_actor_observation(obs, s), s), obs)
    assert not np.allclose(mirror_actor_observation(obs, s), obs)
    actions = np.random.default_rng(1).normal(size=(5, 12))
    np.testing.assert_array_equal(mirror_action(mirror_action(actions)), actions)


def test_the_mirror_swaps_left_and_right_legs_and_negates_hips() -> None:
    joints = np.arange(1.0, 13.0)  # FL hip, thigh, calf = 1, 2, 3; FR = 4, 5, 6; RL = 7...; RR = 10...
    np.testing.assert_array_equal(mirror_joints(joints), [-4, 5, 6, -1, 2, 3, -10, 11, 12, -7, 8, 9])
    np.testing.assert_array_equal(mirror_command(np.array([0.5, 0.2, 0.3, 0.5, 2.5])), [0.5, -0.2, -0.3, 0.5, 2.5])


@pytest.mark.parametrize("start_upright, history", [(0.0, 1), (1.0, 1), (1.0, 3)])
def test_a_mirrored_state_stepped_with_the_mirrored_action_gives_the_mirrored_next_state(
    start_upright: float, history: int
) -> None:
    command = np.array([0.4, 0.2, -0.5, 0.5, 2.5])
    settings = dict(QUIET, imu_gyro=True, privileged_obs=True, upright_start_fraction=start_upright, obs_history=history)
    env = Go2BipedEnv(command=command, **settings)
    mirrored = Go2BipedEnv(command=mirror_command(command), **settings)
    env.reset(seed=3)
    mirrored.reset(seed=3)
    layout = env.task.layout
    rng = np.random.default_rng(0)
    for _ in range(5):  # a state away from any symmetric pose
        env.step(rng.uniform(-0.2, 0.2, 12))
    qpos, qvel = mirror_state(env.data.qpos, env.data.qvel, layout.joint_qpos, layout.joint_qvel)
    mirrored.data.qpos[:], mirrored.data.qvel[:] = qpos, qvel
    mirrored.data.ctrl[:] = mirror_joints(env.data.ctrl)
    mirrored.task.gait_phase[:] = (env.task.gait_phase + 0.5) % 1.0
    for buffer in ("action", "last_action", "last_last_action", "last_joint_vel"):
        getattr(mirrored.task, buffer)[:] = mirror_joints(getattr(env.task, buffer))
    frames = env.task.actor_frames  # the history: each past frame mirrored
    one_frame = TaskSettings.from_kwargs(imu_gyro=True)
    mirrored.task.actor_frames[:] = mirror_actor_observation(frames.reshape(-1, frames.shape[-1]), one_frame).reshape(
        frames.shape
    )
    mirrored.task.history_starts[:] = env.task.history_starts
    mujoco.mj_forward(mirrored.model, mirrored.data)
    for _ in range(5):
        action = rng.uniform(-0.2, 0.2, 12)
        obs, reward, _, _, info = env.step(action)
        obs_m, reward_m, _, _, info_m = mirrored.step(mirror_action(action))
        expected_qpos, expected_qvel = mirror_state(env.data.qpos, env.data.qvel, layout.joint_qpos, layout.joint_qvel)
        np.testing.assert_allclose(mirrored.data.qpos, expected_qpos, atol=1e-3)  # measured: 3e-4
        np.testing.assert_allclose(mirrored.data.qvel, expected_qvel, atol=0.03)  # 8e-3; the model is not exactly
        expected_obs, expected_action = mirror_batch(obs, action)
        np.testing.assert_array_equal(expected_action, mirror_action(action))
        np.testing.assert_allclose(obs_m["policy"], expected_obs["policy"], atol=0.01)  # symmetric
        np.testing.assert_allclose(obs_m["critic"], expected_obs["critic"], atol=0.01)
        assert reward_m == pytest.approx(reward, rel=0.01)
        assert info_m["reward_terms"] == pytest.approx(info["reward_terms"], rel=0.02, abs=1e-6)
        assert max(abs(v) for v in info["reward_terms"].values()) > 1e-3  # terms worth comparing


def test_the_privileged_mirror_flips_lateral_components_and_swaps_feet() -> None:
    obs = np.arange(1.0, 30.0)
    mirrored = mirror_privileged_observation(obs)
    np.testing.assert_array_equal(mirror_privileged_observation(mirrored), obs)
    flipped = {4, 10, 13, 15, 17, 20, 23}  # CoM shift y, gravity offset y, velocity y, angular x and z, push y, forearm y
    np.testing.assert_array_equal(mirrored[:25], [-v if i in flipped else v for i, v in enumerate(obs[:25])])
    np.testing.assert_array_equal(mirrored[25:], obs[[26, 25, 28, 27]])  # FL <-> FR, RL <-> RR


def test_a_history_is_mirrored_frame_by_frame() -> None:
    with_history, one_frame = TaskSettings.from_kwargs(obs_history=4), TaskSettings.from_kwargs()
    obs = np.random.default_rng(0).normal(size=(3, with_history.actor_obs_dim))
    frames = obs.reshape(3, 4, one_frame.actor_obs_dim)
    expected = np.stack([mirror_actor_observation(frames[:, k], one_frame) for k in range(4)], axis=1).reshape(3, -1)
    np.testing.assert_array_equal(mirror_actor_observation(obs, with_history), expected)
    np.testing.assert_array_equal(mirror_batch(obs, np.zeros((3, 12)))[0], expected)  # the layout read from the size
    assert len(ACTOR_LAYOUTS) == 4 * MAX_OBS_HISTORY  # every size names one layout


def test_mirror_batch_reads_the_layout_from_the_size() -> None:
    for settings in ({}, {"gait_clock": False}, {"imu_gyro": True}):
        s = TaskSettings.from_kwargs(**settings)
        obs = np.random.default_rng(0).normal(size=(3, s.actor_obs_dim))
        np.testing.assert_array_equal(mirror_batch(obs, np.zeros((3, 12)))[0], mirror_actor_observation(obs, s))
    with pytest.raises(ValueError, match="size 45"):
        mirror_batch(np.zeros((2, 45)), np.zeros((2, 12)))
    with pytest.raises(ValueError, match="observation keys"):
        mirror_batch({"policy": np.zeros((2, 46))}, np.zeros((2, 12)))


def test_wrong_observation_size_is_named() -> None:
    with pytest.raises(ValueError, match="size 44"):
        mirror_actor_observation(np.zeros(44), TaskSettings.from_kwargs())
    with pytest.raises(ValueError, match="size 28"):
        mirror_privileged_observation(np.zeros(28))
