"""Go2Biped-v0: API checks, the model against the official one, physics, randomization, faults."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import go2_biped_env  # noqa: F401  (registers Go2Biped-v0)
from go2_biped_env import Go2BipedEnv
from go2_biped_env.core import stance_hold_action
from go2_biped_env.robot import JOINT_NAMES, NOMINAL_JOINT_POS, SensorLayout, compile_go2

MENAGERIE = os.environ.get("MENAGERIE_ROOT")
needs_menagerie = pytest.mark.skipif(
    not (MENAGERIE and (Path(MENAGERIE) / "unitree_go2").is_dir()),
    reason="set MENAGERIE_ROOT to a folder with unitree_go2/ (../shared/menagerie)",
)
QUIET = dict(randomization={"enabled": False}, perturbations={"push_force_max": 0.0})


@pytest.mark.parametrize("privileged", [False, True])
def test_env_checkers_pass(privileged: bool) -> None:
    env = Go2BipedEnv(privileged_obs=privileged)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)
    obs, _ = env.reset(seed=0)
    if privileged:
        assert obs["policy"].shape == (46,) and obs["critic"].shape == (29,)
    else:
        assert obs.shape == (46,)


def test_paper_layout_is_44() -> None:
    env = gym.make("Go2Biped-v0", gait_clock=False)
    assert env.observation_space.shape == (44,)
    assert env.spec.max_episode_steps == 1000


def _nominal_feet(model: mujoco.MjModel) -> np.ndarray:
    data = mujoco.MjData(model)
    layout = SensorLayout.from_model(model)
    data.qpos[2], data.qpos[3] = 0.27, 1.0
    data.qpos[layout.joint_qpos] = NOMINAL_JOINT_POS
    mujoco.mj_forward(model, data)
    return data.sensordata[layout.foot_pos].copy()


@needs_menagerie
def test_own_model_matches_official() -> None:
    ours, official = compile_go2("primitive"), compile_go2("menagerie")
    assert abs(ours.body_mass.sum() - official.body_mass.sum()) / official.body_mass.sum() < 0.01
    assert np.abs(_nominal_feet(ours) - _nominal_feet(official)).max() < 0.005
    for model in (ours, official):  # actuators follow JOINT_NAMES whatever the source model
        assert [model.joint(model.actuator_trnid[i, 0]).name for i in range(12)] == list(JOINT_NAMES)
    np.testing.assert_allclose(ours.actuator_forcerange[:3, 1], [23.7, 23.7, 45.43])


@needs_menagerie
def test_menagerie_model_runs_in_env() -> None:
    env = Go2BipedEnv(robot_model="menagerie", **QUIET)
    env.reset(seed=0)
    for _ in range(50):
        _, _, terminated, _, _ = env.step(np.zeros(12))
        assert not terminated


def test_missing_model_file_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.xml"
    with pytest.raises(FileNotFoundError, match=r"nope.xml"):
        Go2BipedEnv(robot_model=str(missing))


def test_menagerie_without_root_fails_clearly(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    pytest.importorskip("mujoco_menagerie")
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    monkeypatch.setenv("MENAGERIE_CACHE_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="never downloads"):
        Go2BipedEnv(robot_model="menagerie")


def test_pd_holds_the_robot_up_for_5_s() -> None:
    env = Go2BipedEnv(**QUIET)
    env.reset(seed=1)
    heights = []
    for _ in range(250):
        _, _, terminated, _, info = env.step(np.zeros(12))
        assert not terminated, info["termination"]
        heights.append(env.data.qpos[2])
    assert 0.18 < np.mean(heights[-50:]) < 0.3
    assert abs(heights[0] - np.mean(heights[-50:])) < 0.01  # it starts at rest, where the PD holds it
    assert info["front_feet_contacts"] == 2 and not info["is_upright"]  # standing on four legs
    # The PD law in the actuators: tau = kp (q* - q) - kd qdot, clipped.
    d, layout = env.data, env.task.layout
    q, qd = d.qpos[layout.joint_qpos], d.qvel[layout.joint_qvel]
    expected = np.clip(
        25.0 * (NOMINAL_JOINT_POS - q) - 0.6 * qd, -env.model.actuator_forcerange[:, 1], env.model.actuator_forcerange[:, 1]
    )
    mujoco.mj_forward(env.model, d)
    np.testing.assert_allclose(d.actuator_force, expected, atol=1e-9)


def test_projected_gravity_level_and_pitched_up() -> None:
    env = Go2BipedEnv(settled_start=False, **QUIET)  # the menagerie's level home pose
    env.reset(seed=0)
    obs = env.task.actor_observation(env._read_state())[0]
    np.testing.assert_allclose(obs[24:27], [0, 0, -1], atol=0.01)  # level (small joint noise only)
    env.data.qpos[3:7] = [math.cos(-math.pi / 4), 0, math.sin(-math.pi / 4), 0]  # nose up by 90 deg
    mujoco.mj_forward(env.model, env.data)
    state = env._read_state()
    np.testing.assert_allclose(env.task.actor_observation(state)[0, 24:27], [-1, 0, 0], atol=1e-9)
    assert state.is_upright[0] and state.pitch[0] == pytest.approx(math.pi / 2)


def test_same_seed_same_rollout() -> None:
    def rollout(seed: int) -> np.ndarray:
        env = Go2BipedEnv()
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        trace = [obs]
        for _ in range(60):
            obs, reward, terminated, _, _ = env.step(rng.uniform(-1, 1, 12))
            trace.append(np.append(obs, reward))
            if terminated:
                obs, _ = env.reset()
        return np.concatenate(trace)

    a, b = rollout(3), rollout(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, rollout(4))


def test_randomization_writes_model_and_privileged_obs() -> None:
    ranges = dict(
        friction=(0.3, 0.3),
        restitution=(0.2, 0.2),
        added_base_mass=(2.0, 2.0),
        com_shift=(0.05, 0.05),
        motor_strength=(0.9, 0.9),
        kp_factor=(1.2, 1.2),
        kd_factor=(0.5, 0.5),
        gravity_offset=(0.5, 0.5),
    )
    env = Go2BipedEnv(privileged_obs=True, randomization=ranges)
    obs, _ = env.reset(seed=0)
    m, base = env.model, env.task.layout.base_body
    assert np.all(m.geom_friction[:, 0] == 0.3)
    assert m.body_mass[base] == pytest.approx(6.921 + 2.0)
    np.testing.assert_allclose(m.body_ipos[base], np.array([0.021112, 0, -0.005366]) + 0.05)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], 25 * 0.9 * 1.2)
    np.testing.assert_allclose(m.actuator_biasprm[:, 2], -0.6 * 0.9 * 0.5)
    np.testing.assert_allclose(m.opt.gravity, [0.5, 0.5, -9.31])
    # restitution 0.2 -> damping ratio with exp(-pi z / sqrt(1 - z^2)) = 0.2
    zeta = m.geom_solref[0, 1]
    assert math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)) == pytest.approx(0.2)
    np.testing.assert_allclose(obs["critic"][:12], [0.3, 0.2, 2.0, 0.05, 0.05, 0.05, 0.9, 1.2, 0.5, 0.5, 0.5, 0.5], rtol=1e-6)


def test_foot_softness_blends_the_feet_toward_the_official_contact_and_they_sink() -> None:
    fixed = dict(friction=(1.0, 1.0), added_base_mass=(0.0, 0.0), motor_strength=(1.0, 1.0), gravity_offset=(0.0, 0.0))

    def settled(softness: float) -> tuple[mujoco.MjModel, float]:
        env = Go2BipedEnv(randomization={**fixed, "foot_softness": (softness, softness)}, perturbations=QUIET["perturbations"])
        env.reset(seed=0)
        for _ in range(100):  # 2 s on four legs with zero action: the stance settles on its feet
            env.step(np.zeros(12))
        return env.model, float(env.data.qpos[2])

    (hard, hard_z), (half, half_z), (soft, soft_z) = settled(0.0), settled(0.5), settled(1.0)
    feet = [hard.geom(leg).id for leg in ("FL", "FR", "RL", "RR")]
    others = np.setdiff1d(np.arange(hard.ngeom), feet)
    np.testing.assert_array_equal(hard.geom_solimp, compile_go2().geom_solimp)  # 0: the model's own (0.9, 0.95, 0.001)
    np.testing.assert_allclose(soft.geom_solimp[feet, :3], [[0.015, 1.0, 0.022]] * 4)  # 1: the official Go2's
    np.testing.assert_allclose(half.geom_solimp[feet, :3], [[0.4575, 0.975, 0.0115]] * 4)
    np.testing.assert_allclose(soft.geom_margin[feet], 0.001)
    np.testing.assert_allclose(half.geom_margin[feet], 0.0005)
    np.testing.assert_array_equal(soft.geom_solimp[others], hard.geom_solimp[others])
    np.testing.assert_array_equal(soft.geom_margin[others], 0.0)
    # the soft foot gives under the robot's weight: measured 0.2256, 0.2206 and 0.2099 m
    assert hard_z - soft_z > 0.01 and soft_z < half_z < hard_z


def test_foot_softness_leaves_every_other_draw_as_it_was() -> None:
    def domains(**extra: object) -> list[dict]:
        env = Go2BipedEnv(randomization=extra)
        draws = []
        for seed in range(3):
            env.reset(seed=seed)
            draws.append(env.task.domain[0].__dict__)
        return draws

    plain, softened = domains(), domains(foot_softness=(0.0, 1.0))

    def without_foot(draws: list[dict]) -> list[dict]:
        return [{k: v for k, v in d.items() if k not in ("foot_solimp", "foot_margin")} for d in draws]

    assert without_foot(softened) == without_foot(plain)
    assert all(d["foot_solimp"] is None for d in plain)
    dmins = [d["foot_solimp"][0] for d in softened]
    assert len(set(dmins)) == 3 and all(0.015 < dmin < 0.9 for dmin in dmins)
    with pytest.raises(ValueError, match=r"foot_softness=\(0.5, 1.5\)"):
        Go2BipedEnv(randomization={"foot_softness": (0.5, 1.5)})
    with pytest.raises(ValueError, match=r"soft_foot_solimp=\(0.5, 0.2, 0.01\)"):
        Go2BipedEnv(randomization={"soft_foot_solimp": (0.5, 0.2, 0.01)})


def test_randomization_off_keeps_nominal_model() -> None:
    env = Go2BipedEnv(randomization={"enabled": False})
    nominal = compile_go2()
    env.reset(seed=0)
    np.testing.assert_array_equal(env.model.geom_friction, nominal.geom_friction)
    np.testing.assert_array_equal(env.model.body_mass, nominal.body_mass)


def test_push_changes_base_velocity() -> None:
    def base_velocity(push: float) -> np.ndarray:
        env = Go2BipedEnv(
            randomization={"enabled": False},
            perturbations=dict(scheduled_push_forces=(push,), scheduled_push_period_s=0.2, scheduled_push_duration_s=0.1),
        )
        env.reset(seed=0)
        for _ in range(14):  # the push starts at step 10 and lasts 5 steps: 10-14 (0-based)
            _, _, _, _, info = env.step(np.zeros(12))
        return env.data.qvel[:2].copy(), info

    still, _ = base_velocity(0.0)
    pushed, info = base_velocity(150.0)
    # 150 N for 0.1 s on 15.2 kg: about 1 m/s, less what friction takes back
    assert np.linalg.norm(pushed - still) > 0.3
    assert np.linalg.norm(info["push_force"]) == pytest.approx(150.0)  # still pushing at the last step


def test_forearm_force_is_applied() -> None:
    env = Go2BipedEnv(randomization={"enabled": False}, perturbations={"forearm_force": (0, 0, -10)})
    env.reset(seed=0)
    calves = env.task.layout.calf_bodies
    np.testing.assert_array_equal(env.data.xfrc_applied[calves[:2], :3], [[0, 0, -10]] * 2)
    np.testing.assert_array_equal(env.data.xfrc_applied[calves[2:], :3], 0)


def test_nan_action_raises() -> None:
    env = Go2BipedEnv()
    env.reset(seed=0)
    action = np.zeros(12)
    action[4] = np.nan
    with pytest.raises(ValueError, match="0, 4"):
        env.step(action)


@pytest.mark.parametrize(
    "kwargs, error",
    [
        (dict(bogus=1), TypeError),
        (dict(sim_dt=-0.01), ValueError),
        (dict(reward_scales={"no_such_term": 1.0}), ValueError),
        (dict(commands={"lin_vel_x": (1.0, -1.0)}), ValueError),
        (dict(randomization={"frictoin": (0.1, 1.0)}), ValueError),
        (dict(randomization={"friction": 0.5}), ValueError),  # a number where a (min, max) range belongs
        (dict(commands={"lin_vel_x": "fast"}), ValueError),
        (dict(perturbations={"forearm_force": -10.0}), ValueError),
        (dict(perturbations={"scheduled_push_forces": 20.0}), ValueError),
        (dict(command=(0.5, 0.0)), ValueError),
        (dict(render_mode="window"), ValueError),
    ],
)
def test_bad_kwargs_name_the_value(kwargs: dict, error: type) -> None:
    name = next(iter(kwargs))
    value = kwargs[name]
    with pytest.raises(error) as excinfo:
        Go2BipedEnv(**kwargs)
    message = str(excinfo.value)
    assert name in message or str(next(iter(value)) if isinstance(value, dict) else value) in message


def test_diverged_physics_terminates_with_flag_and_reset_is_clean() -> None:
    env = Go2BipedEnv(**QUIET)
    env.reset(seed=0)
    env.data.qvel[:] = 1e12  # blows up the integrator
    obs, reward, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["physics_diverged"] and info["termination"] == "physics_diverged"
    assert np.all(np.isfinite(obs)) and reward == 0.0
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert not terminated and not info["physics_diverged"]


def test_fixed_command_is_kept() -> None:
    env = Go2BipedEnv(command=(0.5, 0.0, 0.0), commands={"resample_interval_s": 0.02})
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(info["command"], [0.5, 0, 0, 0.5, 2.5])
    for _ in range(3):
        obs, _, _, _, info = env.step(np.zeros(12))
    np.testing.assert_allclose(info["command"], [0.5, 0, 0, 0.5, 2.5])
    np.testing.assert_allclose(obs[27:32], [1.0, 0, 0, 1.0, 0.75], rtol=1e-6)


def test_set_command_changes_the_observed_command() -> None:
    env = Go2BipedEnv(command=(0.5, 0.0, 0.0))
    env.reset(seed=0)
    env.set_command((-0.3, 0.1, 0.5))
    obs, _, _, _, info = env.step(np.zeros(12))
    np.testing.assert_allclose(info["command"], [-0.3, 0.1, 0.5, 0.5, 2.5])
    np.testing.assert_allclose(obs[27:30], [-0.6, 0.2, 0.125], rtol=1e-6)
    with pytest.raises(ValueError, match="nan"):
        env.set_command((np.nan, 0, 0))


def test_upright_start_is_upright_on_rear_feet() -> None:
    env = Go2BipedEnv(upright_start_fraction=1.0, **QUIET)
    env.reset(seed=0)
    state = env._read_state()
    assert state.is_upright[0]
    assert not state.foot_contact[0, :2].any()
    rear_feet_z = state.foot_pos[0, 2:, 2]
    np.testing.assert_allclose(rear_feet_z, 0.022, atol=0.01)


def test_termination_on_trunk_contact() -> None:
    env = Go2BipedEnv(**QUIET)
    env.reset(seed=0)
    env.data.qpos[2] = 0.05  # drop the trunk onto the floor
    env.data.qpos[3:7] = [0, 1, 0, 0]  # upside down
    mujoco.mj_forward(env.model, env.data)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["termination"] in ("base_contact", "flipped", "low_base")


def test_rgb_array_frame_size() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    env = Go2BipedEnv(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_upright_start_pose_is_reachable_and_balanced() -> None:
    """The hind-leg stance lies within the action range and has the whole-body CoM over the rear feet."""
    from go2_biped_env.core import UPRIGHT_FRONT_LEG, UPRIGHT_REAR_LEG

    env = Go2BipedEnv(upright_start_fraction=1.0, init_joint_noise=0.0, **QUIET)
    env.reset(seed=0)
    offsets = np.array(UPRIGHT_FRONT_LEG * 2 + UPRIGHT_REAR_LEG * 2) - NOMINAL_JOINT_POS
    assert np.all(np.abs(offsets) <= env.task.action_scale + 1e-9)
    rear_feet = env.data.sensordata[env.task.layout.foot_pos[2:]]
    com = env.data.subtree_com[0]
    assert np.linalg.norm(com[:2] - rear_feet[:, :2].mean(axis=0)) < 0.01


def test_quat_to_mat_matches_mujoco() -> None:
    from go2_biped_env.kinematics import quat_to_mat

    quats = np.random.default_rng(0).normal(size=(6, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    expected = np.zeros((6, 9))
    for quat, out in zip(quats, expected, strict=True):
        mujoco.mju_quat2Mat(out, quat)
    np.testing.assert_allclose(quat_to_mat(quats).reshape(6, 9), expected, atol=1e-12)


def _thigh_step_response_s(settings_kwargs: dict) -> float:
    """Time for a front thigh, legs in the air (free fall), to reach 90 % of a 0.5 rad step of its PD target."""
    from go2_biped_env.core import TaskSettings

    s = TaskSettings.from_kwargs(**settings_kwargs)
    model = compile_go2(kp=s.kp, kd=s.kd, sim_dt=s.sim_dt, joint_dynamics=s.joint_dynamics)
    data = mujoco.MjData(model)
    layout = SensorLayout.from_model(model)
    data.qpos[2] = 2.0
    data.qpos[layout.joint_qpos] = data.ctrl[:] = NOMINAL_JOINT_POS
    thigh = JOINT_NAMES.index("FL_thigh_joint")
    data.ctrl[thigh] += 0.5
    for step in range(1, 200):
        mujoco.mj_step(model, data)
        if data.qpos[layout.joint_qpos[thigh]] - NOMINAL_JOINT_POS[thigh] >= 0.45:
            return step * s.sim_dt
    return math.inf


def test_joints_follow_their_targets_within_a_few_control_steps() -> None:
    """No passive damping on top of the PD's Kd: a 0.5 rad step takes 65 ms to 90 %, not version 1's 235 ms."""
    assert _thigh_step_response_s({}) <= 0.08
    assert _thigh_step_response_s({"task_version": 1}) >= 0.2
    assert _thigh_step_response_s({"joint_damping": 2.0}) >= 0.2  # the setting is what does it


def _feet_off_the_floor_in_a_still_stand(settings: dict) -> float:
    """Share of (env, foot, step) with a foot off the floor, 16 randomized envs standing still on four legs, over
    the 2 s after they settle (the first 1.5 s from the start pose may lift a foot for a step)."""
    from go2_biped_env.vec_env import make_go2_vec_env

    env = make_go2_vec_env(16, seed=0, perturbations={"push_force_max": 0.0}, init_joint_noise=0.0, **settings)
    env.reset()
    off = []
    for step in range(175):
        env.step(np.zeros((16, 12)))
        if step >= 75:
            off.append(env.physics.sensordata[:, env.task.layout.foot_contact] == 0)
    env.close()
    return float(np.mean(off))


def test_no_foot_leaves_the_floor_in_a_still_stand_under_any_sampled_domain() -> None:
    assert _feet_off_the_floor_in_a_still_stand({}) == 0.0
    # restitution as a contact damping ratio below 1 is what chattered: 6 % of foot-steps in version 1, 11 % at 0.3
    assert _feet_off_the_floor_in_a_still_stand({"task_version": 1}) > 0.05
    assert _feet_off_the_floor_in_a_still_stand({"randomization": {"restitution": (0.3, 0.3)}}) > 0.05


def test_imu_gyro_appends_the_base_angular_velocity() -> None:
    env = Go2BipedEnv(imu_gyro=True, **QUIET)
    assert env.observation_space.shape == (49,)
    env.reset(seed=0)
    obs, *_ = env.step(np.full(12, 0.3))
    np.testing.assert_allclose(obs[46:49], 0.25 * env.data.qvel[3:6], rtol=1e-5, atol=1e-6)
    assert np.abs(obs[46:49]).max() > 0.01
    assert Go2BipedEnv(imu_gyro=True, gait_clock=False, **QUIET).observation_space.shape == (47,)


def test_task_version_1_keeps_the_defaults_it_trained_under() -> None:
    from go2_biped_env.core import TaskSettings, action_scales

    old, new = TaskSettings.from_kwargs(task_version=1), TaskSettings.from_kwargs()
    assert new.task_version == 3 and new.front_leg_contact_terminates
    assert not TaskSettings.from_kwargs(task_version=2).front_leg_contact_terminates and not old.front_leg_contact_terminates
    np.testing.assert_array_equal(action_scales(old), np.tile([0.75, 1.5, 1.5], 4))
    assert action_scales(new)[[7, 10]].tolist() == [2.2, 2.2]
    assert (old.joint_damping, old.joint_frictionloss, new.joint_damping, new.joint_frictionloss) == (None, None, 0.0, 0.0)
    old_model = Go2BipedEnv(task_version=1).model  # None: the model's own, which are the official model's
    assert (old_model.dof_damping[6], old_model.dof_armature[6], old_model.dof_frictionloss[6]) == (2.0, 0.01, 0.2)
    assert old.randomization.restitution == (0.0, 0.4) and new.randomization.restitution == (0.0, 0.0)
    assert old.reward.angular_tracking_kernel == "multiply" and old.reward.scales["base_height"] == 1.0
    # overrides still apply on top of an old version's defaults, nested ones key by key
    tuned = TaskSettings.from_kwargs(task_version=1, reward_scales={"gait": 0.2}, randomization={"friction": (1, 1)})
    assert tuned.reward.scales["gait"] == 0.2 and tuned.reward.scales["base_height"] == 1.0
    assert tuned.randomization.restitution == (0.0, 0.4) and tuned.randomization.friction == (1, 1)
    with pytest.raises(ValueError, match="task_version=7"):
        TaskSettings.from_kwargs(task_version=7)


def test_a_start_6_cm_above_the_rest_pose_lands_on_the_thighs_which_costs_but_does_not_terminate() -> None:
    """Why four-legged episodes start at rest (``settled_start``), and why a thigh contact on four legs no longer
    ends them."""

    def drop(noise: float, **settings) -> tuple[list, list]:
        env = Go2BipedEnv(**QUIET, init_joint_noise=noise, **settings)
        env.reset(seed=1)
        steps = [env.step(np.zeros(12)) for _ in range(50)]
        return [step[4]["termination"] for step in steps], [step[4]["reward_terms"].get("collision", 0.0) for step in steps]

    causes, collisions = drop(0.1, settled_start=False)
    assert set(causes) == {None} and min(collisions) < 0  # on the floor: penalized, not ended
    causes, collisions = drop(0.0)
    assert set(causes) == {None} and min(collisions) == 0.0  # from rest, nothing touches
    causes, _ = drop(0.1, settled_start=False, thigh_contact_terminates="always")
    assert "thigh_contact" in causes


def test_a_thigh_on_the_floor_ends_an_upright_episode() -> None:
    env = Go2BipedEnv(upright_start_fraction=1.0, **QUIET)
    env.reset(seed=0)
    fold = np.zeros(12)
    fold[[8, 11]] = -1.0  # rear knees folded: it sits down on its rear thighs
    causes = [env.step(fold)[4]["termination"] for _ in range(20)]
    assert "thigh_contact" in causes
    with pytest.raises(ValueError, match="thigh_contact_terminates='sometimes'"):
        Go2BipedEnv(thigh_contact_terminates="sometimes")


def test_the_stand_deadline_ends_episodes_not_standing_by_then() -> None:
    four_legs = Go2BipedEnv(stand_deadline_s=0.5, **QUIET)
    four_legs.reset(seed=0)
    causes = [four_legs.step(np.zeros(12))[4]["termination"] for _ in range(25)]
    assert causes == [None] * 24 + ["not_standing"]  # 0.5 s = 25 control steps of 20 ms, on four legs
    upright = Go2BipedEnv(stand_deadline_s=0.0, upright_start_fraction=1.0, **QUIET)
    upright.reset(seed=0)
    _, _, terminated, _, info = upright.step(np.zeros(12))
    assert info["is_upright"] and not terminated  # standing at the deadline: goes on
    strict = Go2BipedEnv(
        stand_deadline_s=0.0,
        stand_min_height_fraction=1.0,
        upright_start_fraction=1.0,
        command=(0.0, 0.0, 0.0, 0.9, 2.0),
        **QUIET,
    )
    strict.reset(seed=0)
    assert strict.step(np.zeros(12))[4]["termination"] == "not_standing"  # upright, but below 0.9 m
    with pytest.raises(ValueError, match="stand_deadline_s=-1"):
        Go2BipedEnv(stand_deadline_s=-1)


def test_back_on_four_legs_after_standing_ends_the_episode() -> None:
    """Version 3: once upright, a front foot on the floor ends the episode; before standing up, it is where they are."""
    four_legs = Go2BipedEnv(**QUIET)
    four_legs.reset(seed=0)
    infos = [four_legs.step(np.zeros(12))[4] for _ in range(50)]
    assert all(info["front_feet_contacts"] == 2 and info["termination"] is None for info in infos)
    pulled_down = dict(QUIET, perturbations={"push_force_max": 0.0, "forearm_force": (0.0, 0.0, -40.0)})
    causes = {}
    for version in (2, 3):
        env = Go2BipedEnv(task_version=version, upright_start_fraction=1.0, **pulled_down)
        env.reset(seed=0)
        hold = stance_hold_action(env.model, env.settings)
        infos = []
        while not infos or (infos[-1]["termination"] is None and len(infos) < 26):
            infos.append(env.step(hold)[4])  # held in the hind-leg stance, the forearms pulled down
        causes[version] = [info["termination"] for info in infos]
        if version == 2:  # it tips forward: a front shank touches at step 25, the front feet at step 26, and it goes on
            assert [info["front_feet_contacts"] for info in infos] == [0] * 25 + [2] and not infos[-1]["is_upright"]
    assert causes == {2: [None] * 26, 3: [None] * 24 + ["front_leg_contact"]}
    with pytest.raises(ValueError, match="front_leg_contact_terminates='yes'"):
        Go2BipedEnv(front_leg_contact_terminates="yes")


def test_balance_assist_holds_the_stance_only_while_upright() -> None:
    """The training aid: a spring over the rear feet makes the open-loop stance stable; off, it tips over in about
    a second; in an env whose episodes start on four legs, or on four legs, it does nothing."""
    lengths = {}
    for stiffness, starts_upright in ((0.0, True), (1000.0, True), (1000.0, False)):
        env = Go2BipedEnv(
            upright_start_fraction=1.0, **dict(QUIET, perturbations={"push_force_max": 0.0, "balance_assist": stiffness})
        )
        env.reset(seed=0)
        env.task.starts_upright[0] = starts_upright  # the same upright pose, counted as a four-legged start's
        hold = stance_hold_action(env.model, env.settings)
        forces = []
        while len(forces) < 300:
            ended = env.step(hold)[2]
            forces.append(np.linalg.norm(env.task.assist_force[0]))
            if ended:
                break
        lengths[stiffness, starts_upright] = len(forces)
        acting = stiffness > 0 and starts_upright
        assert max(forces) <= 50.0 + 1e-9 and (max(forces) > 5.0) == acting  # capped at 50 N, and acting
    assert lengths[0.0, True] < 100 and lengths[1000.0, True] == 300, lengths
    assert lengths[1000.0, False] == lengths[0.0, True]
    four_legged = []
    for stiffness in (0.0, 1000.0):
        env = Go2BipedEnv(**QUIET)
        env.reset(seed=0)
        env.set_balance_assist(stiffness)
        for _ in range(20):
            env.step(np.full(12, 0.1))
        four_legged.append(env.data.qpos.copy())
    np.testing.assert_array_equal(four_legged[0], four_legged[1])
    with pytest.raises(ValueError, match=r"balance_assist=-1\.0"):
        env.set_balance_assist(-1.0)
    with pytest.raises(ValueError, match="balance_assist=nan"):
        Go2BipedEnv(perturbations={"balance_assist": float("nan")})
    with pytest.raises(ValueError, match="balance_assist_max_force=0"):
        Go2BipedEnv(perturbations={"balance_assist_max_force": 0})


def test_upright_starts_at_the_loaded_stance_begin_at_rest() -> None:
    """The fixed upright pose drops onto its feet and sags; the loaded stance is already where holding it rests."""
    drop, heading = {}, {}
    for pose in ("fixed", "loaded_stance"):
        env = Go2BipedEnv(upright_start_fraction=1.0, upright_start_pose=pose, **{**QUIET, "init_joint_noise": 0.0})
        env.reset(seed=4)
        start = env.data.qpos.copy()
        hold = stance_hold_action(env.model, env.settings)
        for _ in range(5):
            env.step(hold)
        drop[pose] = start[2] - env.data.qpos[2]
        heading[pose] = env.data.xmat[1].reshape(3, 3)[:, 2]  # body z: the chest's opposite, horizontal when upright
    assert drop["fixed"] > 0.005 and abs(drop["loaded_stance"]) < 0.001, drop  # in 0.1 s
    assert 0.490 < Go2BipedEnv(upright_start_pose="loaded_stance").task.loaded_stance[2] < 0.4995
    np.testing.assert_allclose(heading["fixed"], heading["loaded_stance"], atol=0.05)  # the same random heading
    with pytest.raises(ValueError, match="upright_start_pose='kneeling'"):
        Go2BipedEnv(upright_start_pose="kneeling")


def _render_in_a_fresh_process(gl: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    if gl is not None:
        env["MUJOCO_GL"] = gl
    code = (
        "import gymnasium as gym, go2_biped_env\n"
        "e = gym.make('Go2Biped-v0', render_mode='rgb_array'); e.reset(seed=0); frame = e.render()\n"
        "print(frame.shape, float(frame.std()) > 1)"
    )
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the headless default is Linux's")
def test_headless_rendering_works_without_mujoco_gl_and_names_the_variable_when_it_cannot() -> None:
    rendered = _render_in_a_fresh_process(None)  # no display, no MUJOCO_GL: EGL is chosen
    assert rendered.returncode == 0 and "(480, 640, 3) True" in rendered.stdout, rendered.stderr[-2000:]
    failed = _render_in_a_fresh_process("glfw")  # a display backend without a display
    assert failed.returncode != 0 and "set MUJOCO_GL=egl" in failed.stderr and "FatalError" not in failed.stderr[-300:]


@pytest.mark.parametrize("upright", [True, False])
def test_the_forearm_force_can_wait_for_the_stand_up(upright: bool) -> None:
    """With forearm_force_after_standing, the force (in the physics, the infos and the privileged observation) is
    zero until the episode's first upright step: an upright start gets it from its first step, a robot that stays
    on four legs never does; without the option it acts from the start."""
    force = (0.0, 0.0, -10.0)
    common = dict(randomization={"enabled": False}, upright_start_fraction=float(upright), privileged_obs=True)
    waits = Go2BipedEnv(
        perturbations={"push_force_max": 0.0, "forearm_force": force, "forearm_force_after_standing": True}, **common
    )
    at_once = Go2BipedEnv(perturbations={"push_force_max": 0.0, "forearm_force": force}, **common)
    for env in (waits, at_once):
        env.reset(seed=0)
    calves = waits.task.layout.calf_bodies[:2]
    for step in range(5):
        obs, *_, info = waits.step(np.zeros(12, np.float32))
        acting = -10.0 if upright and step > 0 else 0.0  # the first step stands an upright start up
        assert info["forearm_force"][2] == acting and (waits.data.xfrc_applied[calves, 2] == acting).all()
        obs_at_once, *_, info_at_once = at_once.step(np.zeros(12, np.float32))
        assert info_at_once["forearm_force"][2] == -10.0 and (at_once.data.xfrc_applied[calves, 2] == -10.0).all()
    # the critic reads the force of the next step: the same as without the wait once standing, none before
    forearm = slice(-7, -4)  # the privileged observation ends with the forearm force (3) and the foot contacts (4)
    assert (obs["critic"][forearm] == obs_at_once["critic"][forearm]).all() == upright
