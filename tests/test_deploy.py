"""go2_biped_env.deploy, scripts/deploy_sim.py and scripts/teleop.py: the sensor-only 50 Hz loop, headless."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from stable_baselines3 import PPO

from go2_biped_env import Go2BipedEnv
from go2_biped_env.deploy import Deployment, HardwareSensors, add_hardware_sensors
from go2_biped_env.kinematics import quat_to_mat
from go2_biped_env.robot import compile_go2
from sb3_dppo.export import DeterministicActor, export

pytest.importorskip("onnxruntime")
ROOT = Path(__file__).resolve().parents[1]
MENAGERIE = os.environ.get("MENAGERIE_ROOT")
needs_menagerie = pytest.mark.skipif(
    not (MENAGERIE and (Path(MENAGERIE) / "unitree_go2").is_dir()),
    reason="set MENAGERIE_ROOT to a folder with unitree_go2/ (../shared/menagerie)",
)


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory: pytest.TempPathFactory) -> str:
    """An untrained tiny PPO actor exported to ONNX."""
    model = PPO("MlpPolicy", Go2BipedEnv(), n_steps=16, batch_size=16, policy_kwargs=dict(net_arch=[16]), seed=0, device="cpu")
    onnx_path, _ = export(DeterministicActor(model.policy), tmp_path_factory.mktemp("p"))
    return str(onnx_path)


def test_deploy_loop_runs_headless_and_reports(tiny_policy: str, run_main) -> None:
    report = Deployment(tiny_policy, command=(0.3, 0.0, 0.0)).run(300)
    assert report.steps == 300
    assert 0 < report.latency_median_ms <= report.latency_p99_ms < 50
    assert 0.1 < report.tracking_rmse < 1.0  # a near-standing robot commanded 0.3 m/s
    turning = Deployment(tiny_policy, command=(0.0, 0.0, 1.0)).run(100)  # commanded 1 rad/s, it does not turn
    assert turning.yaw_rate_rmse == pytest.approx(1.0, abs=0.3) and report.yaw_rate_rmse < 0.5
    printed = run_main("deploy_sim", tiny_policy, "--steps", "20", "--command", "0.3", "0", "0")
    assert "20 control steps: policy latency median" in printed and "yaw rate RMSE" in printed


@pytest.mark.parametrize("settings", [{}, {"imu_gyro": True}, {"task_version": 1}, {"obs_history": 3}])
def test_deploy_loop_reproduces_the_env_step_for_step(tmp_path: Path, settings: dict) -> None:
    command = (0.3, 0.1, 0.2, 0.5, 2.5)
    env = Go2BipedEnv(randomization={"enabled": False}, perturbations={"push_force_max": 0.0}, command=command, **settings)
    obs, _ = env.reset(seed=3)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, policy_kwargs=dict(net_arch=[4]), device="cpu")
    onnx_path, _ = export(DeterministicActor(model.policy), tmp_path)
    deployment = Deployment(str(onnx_path), command=command, task_version=env.settings.task_version)
    deployment.data.qpos[:], deployment.data.ctrl[:] = env.data.qpos, env.data.ctrl  # the env's random start
    actions = np.random.default_rng(0).uniform(-1.5, 1.5, size=(30, 12))  # clipping included
    seen: list[np.ndarray] = []

    def scripted(observation: np.ndarray) -> np.ndarray:
        seen.append(observation)
        return actions[len(seen) - 1]

    deployment.policy = scripted
    for action in actions:
        deployment.step()
        np.testing.assert_allclose(seen[-1], obs, atol=1e-5)  # sensor-built observation == the env's
        obs, *_ = env.step(action)
    np.testing.assert_allclose(deployment.data.qpos[:19], env.data.qpos, atol=1e-5)


def test_the_privileged_observation_is_the_one_the_env_builds(tiny_policy: str) -> None:
    """What an exported critic reads in deployment (``--alpha cv``): the env's privileged observation with the
    randomization off and no pushes, assembled from the simulator's state, here at a random start and then step
    for step (foot contacts, base height and velocities included)."""
    env = Go2BipedEnv(
        privileged_obs=True, randomization={"enabled": False}, perturbations={"push_force_max": 0.0}, command=(0.3, 0.0, 0.0)
    )
    obs, _ = env.reset(seed=3)
    deployment = Deployment(tiny_policy, command=(0.3, 0.0, 0.0))
    deployment.data.qpos[:], deployment.data.ctrl[:] = env.data.qpos, env.data.ctrl
    mujoco.mj_forward(deployment.model, deployment.data)
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, size=(15, 12))
    deployment.policy = lambda observation: actions[deployment.steps]
    seen = []
    for action in actions:
        np.testing.assert_allclose(deployment.privileged_observation(), obs["critic"], atol=1e-5)
        seen.append(obs["critic"])
        deployment.step()
        obs, *_ = env.step(action)
    seen = np.array(seen)
    assert seen[:, 25:29].any() and seen[:, 12:15].any()  # feet on the floor, the base moving


def test_gravity_and_body_rates_come_from_a_rotated_imu() -> None:
    def pitched_imu(spec: mujoco.MjSpec) -> None:
        spec.site("imu").quat = (np.cos(0.3), 0.0, np.sin(0.3), 0.0)  # mounted pitched by 0.6 rad
        add_hardware_sensors(spec)

    model = compile_go2(scene=pitched_imu)
    data = mujoco.MjData(model)
    data.qpos[2], data.qpos[3:7] = 1.0, [np.cos(0.4), np.sin(0.4), 0.0, 0.0]  # base rolled by 0.8 rad
    mujoco.mj_forward(model, data)
    gravity = HardwareSensors(model).projected_gravity(data)
    np.testing.assert_allclose(gravity, -quat_to_mat(data.qpos[3:7])[2], atol=1e-12)
    assert gravity[1] < -0.5  # the left side up: gravity points to the body's right (-y)
    data.qvel[3:6] = (0.3, -0.7, 1.1)  # body-frame angular velocity of the base
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(HardwareSensors(model).base_angular_velocity(data), data.qvel[3:6], atol=1e-12)


def test_missing_or_wrong_size_policy_is_rejected(tmp_path: Path) -> None:
    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16, policy_kwargs=dict(net_arch=[4]), device="cpu")
    onnx_path, _ = export(DeterministicActor(model.policy), tmp_path)
    with pytest.raises(ValueError, match="takes 3 inputs"):
        Deployment(str(onnx_path))
    with pytest.raises(FileNotFoundError, match=r"nope.onnx"):
        Deployment(str(tmp_path / "nope.onnx"))
    script = Path(__file__).resolve().parents[1] / "scripts" / "deploy_sim.py"
    refused = subprocess.run([sys.executable, str(script), str(tmp_path / "nope.onnx")], capture_output=True, text=True)
    assert refused.returncode == 2 and "nope.onnx' does not exist" in refused.stderr  # one line, no traceback
    assert "Traceback" not in refused.stderr


@needs_menagerie
def test_deploy_loop_runs_the_official_model(tiny_policy: str) -> None:
    assert Deployment(tiny_policy, robot_model="menagerie").run(50).steps == 50


def test_teleop_without_a_display_exits_with_a_message(tiny_policy: str) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "teleop.py"), tiny_policy],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert result.returncode != 0
    assert "needs a display" in result.stderr


def test_deployment_ends_where_the_env_would(tiny_policy: str) -> None:
    """Deployment's fall detection is the task's own termination rule: sitting down from the hind-leg stance
    ends both at the same step, for the same cause."""
    env = Go2BipedEnv(
        randomization={"enabled": False},
        perturbations={"push_force_max": 0.0},
        upright_start_fraction=1.0,
        command=(0.0, 0.0, 0.0),
    )
    env.reset(seed=0)
    deployment = Deployment(tiny_policy, command=(0.0, 0.0, 0.0))
    deployment.data.qpos[:], deployment.data.ctrl[:] = env.data.qpos, env.data.ctrl
    mujoco.mj_forward(deployment.model, deployment.data)  # its sensors, as the env's after the reset
    assert deployment.termination() is None
    fold = np.zeros(12)
    fold[[8, 11]] = -1.0  # rear knees folded: it sits down on its rear thighs
    deployment.policy = lambda observation: fold
    causes = []
    for _ in range(20):
        deployment.step()
        info = env.step(fold)[4]
        assert deployment.termination() == info["termination"]
        causes.append(info["termination"])
        if info["termination"] is not None:
            break
    assert causes[-1] == "thigh_contact" and causes[:-1] == [None] * (len(causes) - 1)
