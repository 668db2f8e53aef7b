"""The vertical hind-leg stance lies inside the action range, with a margin, for every commanded height."""

from __future__ import annotations

import numpy as np
import pytest

from go2_biped_env.config import CommandConfig
from go2_biped_env.core import TaskSettings, stance_hold_action
from go2_biped_env.robot import FOOT_RADIUS, compile_go2
from go2_biped_env.stance import balanced_stance

HEIGHTS = np.linspace(*CommandConfig().base_height, 5)


def stance_actions(settings: TaskSettings, base_height: float) -> np.ndarray:
    model = compile_go2(
        settings.robot_model, kp=settings.kp, kd=settings.kd, sim_dt=settings.sim_dt, joint_dynamics=settings.joint_dynamics
    )
    return stance_hold_action(model, settings, base_height)


@pytest.mark.parametrize("base_height", HEIGHTS)
def test_balanced_vertical_stance_needs_at_most_0_8_of_any_action(base_height: float) -> None:
    actions = stance_actions(TaskSettings.from_kwargs(), base_height)
    assert np.max(np.abs(actions)) <= 0.8, actions


def test_the_old_action_map_could_not_reach_the_low_stances() -> None:
    """Version 1's uniform 1.5 rad needed a rear-thigh action past 1 below z^c of about 0.505 m."""
    old = TaskSettings.from_kwargs(task_version=1)
    rear_thigh = [stance_actions(old, z)[7] for z in HEIGHTS]
    np.testing.assert_allclose(rear_thigh[0], 1.11, atol=0.01)  # z^c = 0.45
    assert rear_thigh[0] > 1.0 > rear_thigh[-1]


def test_stance_is_balanced_and_its_targets_hold_it_in_the_simulator() -> None:
    import mujoco

    settings = TaskSettings.from_kwargs()
    model = compile_go2(joint_dynamics=settings.joint_dynamics)
    stance = balanced_stance(model, 0.5, settings.kp)
    data = mujoco.MjData(model)
    data.qpos[:] = stance.qpos
    mujoco.mj_forward(model, data)
    rear = [data.site(f"{leg}_foot").xpos for leg in ("RL", "RR")]
    assert all(abs(foot[2] - FOOT_RADIUS) < 1e-6 for foot in rear)
    assert abs(data.subtree_com[0, 0] - np.mean([foot[0] for foot in rear])) < 1e-6
    # the floor carries the whole weight, split between the rear feet
    weight = model.body_subtreemass[0] * 9.81
    np.testing.assert_allclose(stance.rear_foot_forces[:, 2], weight / 2, rtol=1e-6)
    # held by these PD targets, the robot stays near the pose for 0.3 s (it is an unstable equilibrium)
    data.ctrl[:] = stance.joint_targets
    for _ in range(60):
        mujoco.mj_step(model, data)
    assert abs(data.qpos[2] - 0.5) < 0.01
    assert np.max(np.abs(data.qpos[7:] - stance.qpos[7:])) < 0.05


def test_unreachable_height_is_named() -> None:
    with pytest.raises(ValueError, match=r"base_height=0.9"):
        balanced_stance(compile_go2(), 0.9, 25.0)
