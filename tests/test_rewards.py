"""Each reward term on hand-built states gives its known value."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from go2_biped_env import rewards
from go2_biped_env.config import DEFAULT_REWARD_SCALES, RewardConfig
from go2_biped_env.kinematics import RobotState, quat_to_mat


def upright_state(**overrides) -> RobotState:
    """One env standing nose-up on its rear feet, still, facing world +x."""
    rotation = quat_to_mat(np.array([[math.cos(-math.pi / 4), 0, math.sin(-math.pi / 4), 0]]))
    # Rear feet 0.45 m below the base (body -x) and exactly under it (body z = 0).
    foot_pos_base = np.array([[[0.1, 0.14, -0.2], [0.1, -0.14, -0.2], [-0.45, 0.14, 0.0], [-0.45, -0.14, 0.0]]])
    state = RobotState(
        base_height=np.array([0.5]),
        rotation=rotation,
        projected_gravity=-rotation[:, 2, :],
        heading=np.array([[1.0, 0.0]]),
        lin_vel=np.zeros((1, 3)),
        yaw_rate=np.zeros(1),
        ang_vel=np.zeros((1, 3)),
        pitch=np.array([math.pi / 2]),
        pitch_rate=np.zeros(1),
        is_upright=np.array([True]),
        joint_pos=np.zeros((1, 12)),
        joint_vel=np.zeros((1, 12)),
        torques=np.zeros((1, 12)),
        foot_pos=np.zeros((1, 4, 3)),
        foot_vel=np.zeros((1, 4, 3)),
        foot_pos_base=foot_pos_base,
        foot_contact=np.array([[False, False, True, True]]),
        base_contact=np.array([False]),
        thigh_contact=np.zeros((1, 4), bool),
        calf_contact=np.zeros((1, 4), bool),
    )
    return replace(state, **overrides)


def inputs(state: RobotState | None = None, command=(0.5, 0.0, 0.0, 0.5, 2.5), **overrides) -> rewards.RewardInputs:
    fields = dict(
        state=state or upright_state(),
        command=np.array([command], dtype=float),
        action=np.zeros((1, 12)),
        last_action=np.zeros((1, 12)),
        last_last_action=np.zeros((1, 12)),
        last_joint_vel=np.zeros((1, 12)),
        gait_phase=np.array([0.25]),
        joint_limits=np.tile([-1.0, 1.0], (12, 1)),
        dt=0.02,
        config=RewardConfig(),
        target_pitch=math.pi / 2,
    )
    fields.update(overrides)
    return rewards.RewardInputs(**fields)


def test_every_term_has_a_default_weight() -> None:
    assert set(rewards.REWARD_TERMS) | {"termination"} == set(DEFAULT_REWARD_SCALES)


def test_base_height() -> None:
    assert rewards.base_height(inputs(upright_state(base_height=np.array([0.4]))))[0] == pytest.approx(-0.01)


def test_base_pitch_is_minus_cos_of_pitch_error() -> None:
    assert rewards.base_pitch(inputs())[0] == pytest.approx(-1.0)
    on_four_legs = upright_state(pitch=np.array([0.0]))
    assert rewards.base_pitch(inputs(on_four_legs))[0] == pytest.approx(0.0, abs=1e-12)
    assert rewards.base_pitch(inputs(upright_state(pitch=np.array([math.pi / 3]))))[0] == pytest.approx(-math.cos(math.pi / 6))


def test_upright_balance_and_gating() -> None:
    sigma = RewardConfig().tracking_sigma
    state = upright_state(lin_vel=np.array([[0.0, 0.0, 0.3]]), pitch_rate=np.array([0.5]))
    expected = math.exp(-0.09 / sigma) + math.exp(-0.25 / sigma)
    assert rewards.upright_balance(inputs(state))[0] == pytest.approx(expected)
    assert rewards.upright_balance(inputs(replace(state, is_upright=np.array([False]))))[0] == 0.0


def test_linear_and_angular_tracking() -> None:
    state = upright_state(lin_vel=np.array([[0.3, 0.1, 0.0]]), yaw_rate=np.array([0.4]))
    x = inputs(state, command=(0.5, 0.0, 0.2, 0.5, 2.5))
    assert rewards.linear_tracking(x)[0] == pytest.approx(math.exp(-(0.04 + 0.01) / 0.25))
    assert rewards.angular_tracking(x)[0] == pytest.approx(math.exp(-0.04 / 0.25))  # walk-these-ways' kernel
    printed = inputs(state, command=(0.5, 0.0, 0.2, 0.5, 2.5), config=RewardConfig(angular_tracking_kernel="multiply"))
    assert rewards.angular_tracking(printed)[0] == pytest.approx(math.exp(-0.04 * 0.25))  # Table I as printed
    down = replace(state, is_upright=np.array([False]))
    assert rewards.linear_tracking(inputs(down))[0] == 0.0 and rewards.angular_tracking(inputs(down))[0] == 0.0


def _with_rear_feet_at(body_z: float) -> RobotState:
    """Rear feet 0.45 m below the base, shifted along body z (+z is behind the chest when upright)."""
    feet = upright_state().foot_pos_base.copy()
    feet[0, 2:, 2] = body_z
    return upright_state(foot_pos_base=feet)


def test_support_polygon_zero_when_com_leads_negative_when_it_lags() -> None:
    lean = math.atan(0.1 / 0.45)
    com_leads = _with_rear_feet_at(+0.1)  # feet behind the base: the CoM is ahead, forward command
    com_lags = _with_rear_feet_at(-0.1)  # feet ahead of the base
    assert rewards.support_lead_angle(com_leads)[0] == pytest.approx(math.pi / 2 - lean)
    assert rewards.support_polygon(inputs(com_leads, command=(0.5, 0, 0, 0.5, 2.5)))[0] == 0.0
    assert rewards.support_polygon(inputs(com_lags, command=(0.5, 0, 0, 0.5, 2.5)))[0] == pytest.approx(-0.25 * lean**2)
    # backwards: the roles swap
    assert rewards.support_polygon(inputs(com_leads, command=(-0.8, 0, 0, 0.5, 2.5)))[0] == pytest.approx(-0.64 * lean**2)
    assert rewards.support_polygon(inputs(com_lags, command=(-0.8, 0, 0, 0.5, 2.5)))[0] == 0.0


def test_auxiliary_terms() -> None:
    state = upright_state(
        foot_contact=np.array([[True, False, True, False]]),
        thigh_contact=np.array([[True, False, False, False]]),
        calf_contact=np.array([[False, False, True, True]]),
        torques=np.full((1, 12), 2.0),
        joint_vel=np.full((1, 12), 1.0),
        joint_pos=np.array([[1.5] + [0.0] * 10 + [-1.25]]),
        foot_vel=np.tile([0.3, 0.4, 1.0], (1, 4, 1)),
    )
    x = inputs(
        state,
        action=np.full((1, 12), 0.5),
        last_action=np.full((1, 12), 0.2),
        last_last_action=np.full((1, 12), 0.1),
        last_joint_vel=np.full((1, 12), 0.5),
    )
    assert rewards.front_feet_contact(x)[0] == 1
    assert rewards.gait(x)[0] == 1.0  # phase 0.25: RL in stance, RR in swing, as the clock wants
    assert rewards.action_rate(x)[0] == pytest.approx(12 * 0.09)
    assert rewards.action_smoothness(x)[0] == pytest.approx(12 * 0.04)
    assert rewards.torques(x)[0] == pytest.approx(48.0)
    assert rewards.joint_vel(x)[0] == pytest.approx(12.0)
    assert rewards.joint_acc(x)[0] == pytest.approx(12 * (0.5 / 0.02) ** 2)
    assert rewards.joint_limits(x)[0] == pytest.approx(0.75)
    assert rewards.collision(x)[0] == 3
    assert rewards.foot_slip(x)[0] == pytest.approx(2 * 0.25)  # two feet in contact, |v_xy|^2 = 0.25


def test_total_is_positive_times_exp_of_negative() -> None:
    config = RewardConfig(scales={name: 0.0 for name in DEFAULT_REWARD_SCALES} | {"linear_tracking": 1.0, "torques": -1e-3})
    state = upright_state(torques=np.full((1, 12), 3.0))
    total, terms = rewards.compute_reward(inputs(state, config=config))
    r_plus = 0.02 * math.exp(-0.25 / 0.25)
    r_minus = -0.02 * 1e-3 * 108
    assert set(terms) == {"linear_tracking", "torques"}
    assert total[0] == pytest.approx(r_plus * math.exp(r_minus / 0.02))
    unscaled = RewardConfig(scales=config.scales, scale_by_dt=False)
    total, _ = rewards.compute_reward(inputs(state, config=unscaled))
    assert total[0] == pytest.approx(r_plus / 0.02 * math.exp(r_minus / 0.02 / 0.02))


def test_terms_are_vectorized_per_env() -> None:
    one, two = _with_rear_feet_at(0.1), _with_rear_feet_at(-0.1)
    batch = RobotState(**{k: np.concatenate([getattr(one, k), getattr(two, k)]) for k in one.__dataclass_fields__})
    x = inputs(batch, command=(0.5, 0, 0, 0.5, 2.5))
    x.command = np.repeat(x.command, 2, axis=0)
    for name in ("action", "last_action", "last_last_action", "last_joint_vel"):
        setattr(x, name, np.repeat(getattr(x, name), 2, axis=0))
    x.gait_phase = np.repeat(x.gait_phase, 2)
    total, _ = rewards.compute_reward(x)
    singles = [rewards.compute_reward(inputs(s, command=(0.5, 0, 0, 0.5, 2.5)))[0][0] for s in (one, two)]
    np.testing.assert_allclose(total, singles)


def test_default_weights_rank_biped_over_exploits_and_walking_over_standing() -> None:
    """Three exploits that training found with earlier weights, ranked out by the defaults.

    - A tripod (pitch 55 degrees, just past the upright threshold, one forearm down) took about
      0.56 of a biped's reward with the old front-feet weight (-0.5).
    - A sitter (pitch 45 degrees, just below the threshold, both front feet down) took 0.16 of it,
      at no risk of falling, when the front-feet penalty applied only when upright.
    - Standing still under a 0.5 m/s command kept 0.82 of walking's reward with walk-these-ways'
      tracking weights.
    """
    tripod = upright_state(pitch=np.array([math.radians(55)]), foot_contact=np.array([[True, False, True, True]]))
    sitter = upright_state(
        pitch=np.array([math.radians(45)]), is_upright=np.array([False]), foot_contact=np.array([[True, True, True, True]])
    )
    walking = upright_state(lin_vel=np.array([[0.5, 0.0, 0.0]]))
    total = {
        name: rewards.compute_reward(inputs(state))[0][0]
        for name, state in (("tripod", tripod), ("sitter", sitter), ("still", upright_state()), ("walking", walking))
    }
    assert total["tripod"] < 0.2 * total["still"]
    assert total["sitter"] < 0.05 * total["still"]
    assert total["still"] < 0.75 * total["walking"]


def _step_reward(state: RobotState, command=(0.5, 0.0, 0.0, 0.5, 2.5), config: RewardConfig = RewardConfig()) -> float:
    return float(rewards.compute_reward(inputs(state, command=command, config=config))[0][0])


def test_turning_at_the_command_clearly_beats_standing_still() -> None:
    """Under Table I's printed kernel, turning at 0.8 rad/s scored 2 % more than standing still; now 15 % or more."""
    command = (0.0, 0.0, 0.8, 0.5, 2.5)
    turning, still = upright_state(yaw_rate=np.array([0.8])), upright_state()
    assert _step_reward(turning, command) > 1.15 * _step_reward(still, command)
    printed = RewardConfig(angular_tracking_kernel="multiply")
    assert _step_reward(turning, command, printed) < 1.03 * _step_reward(still, command, printed)


def _share_lost(bad: RobotState, command=(0.5, 0.0, 0.0, 0.5, 2.5), config: RewardConfig = RewardConfig()) -> float:
    return 1.0 - _step_reward(bad, command, config) / _step_reward(upright_state(), command, config)


def test_height_error_and_support_lag_each_cost_a_visible_share() -> None:
    """A 5 cm height error and a 10 degree support lag at 0.5 m/s each cost 5-20 % of the step reward
    (0.25 % and 0.8 % with Table I's terms at weight 1, invisible through exp(r- / 0.02))."""
    low = upright_state(base_height=np.array([0.45]))
    lag = math.radians(10)
    feet = upright_state().foot_pos_base.copy()
    feet[0, 2:, 2] = -0.45 * math.tan(lag)  # feet ahead of the base along the chest: the CoM lags
    lagging = upright_state(foot_pos_base=feet)
    assert rewards.support_polygon(inputs(lagging))[0] == pytest.approx(-0.25 * lag**2)
    for bad in (low, lagging):
        assert 0.05 <= _share_lost(bad) <= 0.2
        assert _share_lost(bad, config=RewardConfig(scales={"base_height": 1.0, "support_polygon": 1.0})) < 0.01


def test_termination_term_is_added_after_the_combination() -> None:
    """A crash costs w * dt on top of r+ * exp(r- / sigma-), which alone is never negative; 0 leaves it as it was."""
    from go2_biped_env import Go2BipedEnv

    fold = np.zeros(12)
    fold[[8, 11]] = -1.0  # an upright start that sits down: a thigh contact ends it

    def rollout(**settings) -> tuple[list[float], list[dict]]:
        env = Go2BipedEnv(
            upright_start_fraction=1.0, randomization={"enabled": False}, perturbations={"push_force_max": 0.0}, **settings
        )
        env.reset(seed=0)
        steps = [env.step(fold) for _ in range(20)]
        return [step[1] for step in steps], [step[4] for step in steps]

    plain, _ = rollout()
    costly, infos = rollout(reward_scales={"termination": -10.0})
    crash = next(i for i, info in enumerate(infos) if info["termination"] is not None)
    np.testing.assert_allclose(costly[:crash], plain[:crash])
    assert "termination" not in infos[0]["reward_terms"] or infos[0]["reward_terms"]["termination"] == 0.0
    assert costly[crash] == pytest.approx(plain[crash] - 10.0 * 0.02) and costly[crash] < 0
    assert infos[crash]["reward_terms"]["termination"] == pytest.approx(-0.2)
    with pytest.raises(ValueError, match=r"termination=1.0"):
        RewardConfig(scales={"termination": 1.0})
