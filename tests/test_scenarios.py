"""Scenario envs (cart, probe, payload): API checks, scene placement and physics, metrics."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import go2_biped_env  # noqa: F401  (registers the envs)
from go2_biped_env import Go2BipedEnv
from go2_biped_env.robot import SensorLayout, compile_go2
from go2_biped_env.scenarios import (
    SCENARIO_DEFAULTS,
    CartPushEnv,
    ObstacleProbeEnv,
    PayloadEnv,
    run_scenario_episodes,
    scenario_env_kwargs,
)

SCENARIOS = ("Go2BipedCart-v0", "Go2BipedProbe-v0", "Go2BipedPayload-v0")


@pytest.mark.parametrize("env_id", SCENARIOS)
def test_checkers_pass_and_spaces_equal_go2biped(env_id: str) -> None:
    env = gym.make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    for privileged in (False, True):
        scenario, plain = gym.make(env_id, privileged_obs=privileged), gym.make("Go2Biped-v0", privileged_obs=privileged)
        assert scenario.observation_space == plain.observation_space
        assert scenario.action_space == plain.action_space


def test_scene_bodies_come_after_the_base_in_qpos() -> None:
    env = CartPushEnv()
    assert env.model.jnt_qposadr[env.model.joint("cart_root").id] == 19  # after the base (7) and the legs (12)
    plain = SensorLayout.from_model(compile_go2())
    np.testing.assert_array_equal(env.task.layout.joint_qpos, plain.joint_qpos)
    np.testing.assert_array_equal(env.task.layout.torque, plain.torque)


def test_layout_rejects_a_model_whose_first_joint_is_not_the_base_free_joint() -> None:
    spec = mujoco.MjSpec()
    for name in ("cart", "base"):  # a free scene body before the robot
        body = spec.worldbody.add_body(name=name)
        body.add_freejoint()
        body.add_geom(size=(0.1, 0, 0))
    with pytest.raises(ValueError, match="free joint must be the first joint"):
        SensorLayout.from_model(spec.compile())


@pytest.mark.parametrize("seed", [0, 1])
def test_cart_starts_ahead_with_its_handle_at_forearm_height(seed: int) -> None:
    env = CartPushEnv(cart_distance=0.4, handle_height=0.6)
    env.reset(seed=seed)
    heading = env._read_state().heading[0]
    handle = env.data.geom("cart_handle").xpos
    assert (handle[:2] - env.data.qpos[:2]) @ heading == pytest.approx(0.4)
    assert (handle[:2] - env.data.qpos[:2]) @ np.array([-heading[1], heading[0]]) == pytest.approx(0.0, abs=1e-9)
    assert handle[2] == pytest.approx(0.6)
    assert env.model.body_subtreemass[env.model.body("cart").id] == pytest.approx(5.0)


def test_cart_rolls_when_pushed_and_stays_otherwise() -> None:
    def displacement(force: float) -> tuple[float, float]:
        env = CartPushEnv(cart_distance=1.5)  # out of the robot's reach
        env.reset(seed=2)
        cart = env.model.body("cart").id
        env.data.xfrc_applied[cart, :2] = force * env._read_state().heading[0]
        for _ in range(25):  # 0.5 s
            _, _, _, _, info = env.step(np.zeros(12))
        wheel_speed = env.data.qvel[env.model.joint("cart_wheel_fl").dofadr[0]]
        return info["cart_displacement"], wheel_speed

    pushed, wheel_speed = displacement(20.0)  # 20 N on 5 kg: about 0.5 m in 0.5 s without losses
    assert 0.3 < pushed < 0.55
    assert wheel_speed > 10  # it rolls, not slides: 2 m/s on 5 cm wheels is 40 rad/s
    assert abs(displacement(0.0)[0]) < 1e-3


def test_probe_reports_the_force_of_the_robot_on_the_wall() -> None:
    env = ObstacleProbeEnv(obstacle_distance=0.2)  # the upright start's forearms reach 0.19 m
    _, info = env.reset(seed=0)
    heading = env._read_state().heading[0]
    m, d = env.model, env.data
    wall = m.geom("obstacle").id
    expected = np.zeros(3)
    for i, contact in enumerate(d.contact[: d.ncon]):
        if wall in (contact.geom1, contact.geom2):
            force = np.zeros(6)
            mujoco.mj_contactForce(m, d, i, force)  # contact frame, on geom2 from geom1
            world = contact.frame.reshape(3, 3).T @ force[:3]
            expected += world if contact.geom2 == wall else -world
    np.testing.assert_allclose(info["obstacle_force"], expected, rtol=1e-9, atol=1e-9)
    assert info["obstacle_force_norm"] > 10.0
    assert info["obstacle_force"][:2] @ heading > 0  # the legs push the wall away
    _, far = ObstacleProbeEnv(obstacle_distance=1.0).reset(seed=0)
    assert far["obstacle_force_norm"] == 0.0


def test_payload_adds_exactly_its_mass_and_shifts_the_com() -> None:
    plain = compile_go2()
    env = PayloadEnv(payload_mass=2.5, payload_pos=(-0.1, 0.0, 0.08))
    assert env.model.body_mass.sum() - plain.body_mass.sum() == pytest.approx(2.5, abs=1e-12)
    com = [mujoco.MjData(model) for model in (plain, env.model)]
    for model, data in zip((plain, env.model), com, strict=True):
        data.qpos[3] = 1.0
        mujoco.mj_forward(model, data)
    base = env.task.layout.base_body
    shift = com[1].subtree_com[base] - com[0].subtree_com[base]
    assert shift[0] < -0.005 and shift[2] > 0.005


@pytest.mark.parametrize(
    "kwargs, bad",
    [
        (dict(payload_mass=5.0), "payload_mass=5.0"),
        (dict(payload_mass=0.1), "payload_mass=0.1"),
        (dict(payload_pos=(0, 0)), "payload_pos=(0, 0)"),
    ],
)
def test_payload_rejects_bad_settings(kwargs: dict, bad: str) -> None:
    with pytest.raises(ValueError, match=bad.replace("(", r"\(").replace(")", r"\)")):
        PayloadEnv(**kwargs)


@pytest.mark.parametrize(
    "env_id, kwargs, bad",
    [
        ("Go2BipedCart-v0", dict(cart_mass=0.5), "cart_mass=0.5"),
        ("Go2BipedCart-v0", dict(handle_height=0.05), "handle_height=0.05"),
        ("Go2BipedProbe-v0", dict(obstacle_distance=-1.0), "obstacle_distance=-1.0"),
    ],
)
def test_scenarios_reject_bad_settings(env_id: str, kwargs: dict, bad: str) -> None:
    with pytest.raises(ValueError, match=bad):
        gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", ["Go2BipedCart-v0", "Go2BipedProbe-v0", "Go2BipedPayload-v0"])
def test_the_loaded_stance_is_the_robots_alone(env_id: str) -> None:
    # settled with the scene, the cart at the origin knocked the robot over and the wall kept it moving
    scenario = gym.make(env_id, upright_start_pose="loaded_stance").unwrapped
    plain = Go2BipedEnv(upright_start_pose="loaded_stance")
    np.testing.assert_array_equal(scenario.task.loaded_stance, plain.task.loaded_stance)
    scenario.reset(seed=0)
    robot = scenario.data.qpos[: plain.task.loaded_stance.size]
    assert robot[2] == pytest.approx(plain.task.loaded_stance[2])  # starts at the stance's height, upright


def test_a_trained_run_keeps_its_task_but_not_its_curriculum() -> None:
    # what a run of the zoo YAMLs records: half the starts upright, its own randomization, a stage's fixed command
    recorded = {
        "task_version": 3,
        "privileged_obs": True,
        "upright_start_fraction": 0.5,
        "randomization": {"added_base_mass": (-0.5, 0.5)},
        "command": (0.0, 0.0, 0.0),
        "backend": "warp",
    }
    settings = scenario_env_kwargs(recorded)
    assert settings == {"task_version": 3, "privileged_obs": True, **SCENARIO_DEFAULTS}
    assert scenario_env_kwargs(None)["task_version"] == 1  # a run that recorded no version trained on version 1
    assert scenario_env_kwargs(recorded, payload_mass=2.0)["payload_mass"] == 2.0


def test_run_scenario_episodes_reports_success_and_metrics() -> None:
    def zero(obs: np.ndarray) -> np.ndarray:
        return np.zeros(12, dtype=np.float32)

    # The PD law alone holds the four-legged start: every episode lasts to the time limit.
    held = run_scenario_episodes("Go2BipedCart-v0", zero, n_episodes=2, upright_start_fraction=0.0, max_episode_steps=20)
    assert held["success_rate"] == 1.0 and held["mean_length"] == 20
    assert [set(e) for e in held["episodes"]] == [{"success", "length", "cart_displacement"}] * 2
    # Zero actions give the same motion whatever the command, so the mean squared x errors (vx - c)^2
    # of c = +-0.3 m/s sum to twice that of c = 0 plus 2 x 0.3^2.
    squared = {
        vx: run_scenario_episodes(
            "Go2BipedCart-v0", zero, n_episodes=1, upright_start_fraction=0.0, max_episode_steps=20, command=(vx, 0.0, 0.0)
        )["x_rmse"]
        ** 2
        for vx in (-0.3, 0.0, 0.3)
    }
    assert squared[0.3] + squared[-0.3] == pytest.approx(2 * squared[0.0] + 2 * 0.09, rel=1e-9)
    # Upright, with the rear knees folded, the robot sits down on its thighs: no success.
    fold = np.zeros(12, dtype=np.float32)
    fold[[8, 11]] = -1.0
    fallen = run_scenario_episodes("Go2BipedProbe-v0", lambda obs: fold, n_episodes=2, max_episode_steps=50)
    assert fallen["success_rate"] == 0.0 and all(e["length"] < 50 for e in fallen["episodes"])
    assert {"mean_max_obstacle_force", "mean_obstacle_contact_fraction", "x_rmse", "y_rmse"} <= set(fallen)
    mixed = run_scenario_episodes("Go2BipedPayload-v0", zero, n_episodes=4, upright_start_fraction=0.5, max_episode_steps=30)
    assert 0 < mixed["success_rate"] == np.mean([e["success"] for e in mixed["episodes"]]) < 1
    with pytest.raises(ValueError, match="n_episodes=0"):
        run_scenario_episodes("Go2BipedPayload-v0", zero, n_episodes=0)
