"""Reward terms of Go2Biped-v0: Table I of the paper, and auxiliary terms from walk-these-ways.

One small function per term, vectorized over envs: ``term(x: RewardInputs) -> (N,) array``.
The weighted sum is combined as the paper does (section IV-A):

    total = r+ * exp(r- / sigma-),   sigma- = 0.02,

where r+ (r-) sums the weighted terms whose value is >= 0 (< 0) in that env at that step. The
termination term alone is added after that combination, as walk-these-ways does, so that a crash
costs something although r+ * exp(r- / sigma-) is never negative (:func:`add_termination`). This is
walk-these-ways' rule (it splits by the sign of each term's batch sum), taken per env so that a
batched env and N single envs give the same rewards. With ``scale_by_dt`` every weight is
multiplied by the control dt first, as walk-these-ways does. The paper's text writes "exp(c r-), c = 0.02",
which is sigma- = 50, a penalty 2500 times weaker in the exponent; we follow walk-these-ways' code, on which
the paper builds (``negative_sigma`` sets it).
The frames (heading frame, pitch, "is upright") are defined in :mod:`go2_biped_env.kinematics`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from go2_biped_env.config import RewardConfig
from go2_biped_env.kinematics import RobotState


@dataclass
class RewardInputs:
    """Everything a reward term may read, for N envs."""

    state: RobotState
    command: np.ndarray  # (N, 5): vx, vy, wyaw, z^c, f^c
    action: np.ndarray  # (N, 12) this step's (clipped) action
    last_action: np.ndarray  # (N, 12)
    last_last_action: np.ndarray  # (N, 12)
    last_joint_vel: np.ndarray  # (N, 12)
    gait_phase: np.ndarray  # (N,) in [0, 1)
    joint_limits: np.ndarray  # (12, 2) soft limits
    dt: float
    config: RewardConfig
    target_pitch: float


# Table I -------------------------------------------------------------------------------------


def base_height(x: RewardInputs) -> np.ndarray:
    """Base Height: ``-(z - z^c)^2``."""
    return -np.square(x.state.base_height - x.command[:, 3])


def base_pitch(x: RewardInputs) -> np.ndarray:
    """Base Pitch: ``-cos(p^c - p)``, with ``p^c = target_pitch`` (default pi/2, nose up)."""
    return -np.cos(x.target_pitch - x.state.pitch)


def upright_balance(x: RewardInputs) -> np.ndarray:
    """Upright Balance: ``exp(-v_z^2 / sigma) + exp(-pdot^2 / sigma_yaw)`` if upright, else 0."""
    c = x.config
    value = np.exp(-np.square(x.state.lin_vel[:, 2]) / c.tracking_sigma) + np.exp(
        -np.square(x.state.pitch_rate) / c.tracking_sigma_yaw
    )
    return np.where(x.state.is_upright, value, 0.0)


def linear_tracking(x: RewardInputs) -> np.ndarray:
    """Linear Tracking: ``exp(-|v_xy - v^c_xy|^2 / sigma)`` if upright, else 0 (heading frame)."""
    error = np.sum(np.square(x.state.lin_vel[:, :2] - x.command[:, :2]), axis=1)
    return np.where(x.state.is_upright, np.exp(-error / x.config.tracking_sigma), 0.0)


def angular_tracking(x: RewardInputs) -> np.ndarray:
    """Angular Tracking: ``exp(-|w_yaw - w^c_yaw|^2 / sigma_yaw)`` if upright, else 0.

    Table I prints ``exp(-e^2 * sigma_yaw)``, where every other kernel divides; with sigma_yaw 0.25 that
    kernel gives 0.85 at an error of 0.8 rad/s, so turning earns almost nothing over standing still. We
    follow walk-these-ways (the paper's code base), which divides; ``angular_tracking_kernel="multiply"``
    restores the printed form.
    """
    error = np.square(x.state.yaw_rate - x.command[:, 2])
    sigma = x.config.tracking_sigma_yaw
    exponent = error * sigma if x.config.angular_tracking_kernel == "multiply" else error / sigma
    return np.where(x.state.is_upright, np.exp(-exponent), 0.0)


def support_lead_angle(state: RobotState) -> np.ndarray:
    """``atan(dx_b / dz_b)`` of Table I, signed so that it is > 0 when the CoM leads the support.

    ``(dx_b, dz_b)`` is the base relative to the mean of the two rear feet, taken along body x and,
    for the lead, along the chest direction body -z: upright, body x is vertical, so ``dx_b`` is the
    height of the base over the feet and ``dz_b`` how far the base is ahead of them. The paper
    expects the angle "positive when the robot needs to accelerate"; with the feet-relative-to-base
    vector of our body frame it would come out negative, hence this sign convention. Balanced
    (feet right under the base) it is +-pi/2; ``pi/2 - |angle|`` is the lean of the support line.
    """
    rear = state.foot_pos_base[:, 2:4].mean(axis=1)
    dx_b = -rear[:, 0]
    dz_b = rear[:, 2]
    return np.arctan(dx_b / np.where(np.abs(dz_b) < 1e-9, 1e-9, dz_b))


def support_polygon(x: RewardInputs) -> np.ndarray:
    """Support Polygon: ``-|v^c_x|^2 (pi/2 - |atan(dx_b/dz_b)|)^2`` if ``atan(dx_b/dz_b) v^c_x < 0``, else 0.

    Zero when the CoM leads the rear feet in the commanded direction; negative when it lags.
    """
    angle = support_lead_angle(x.state)
    vx = x.command[:, 0]
    value = -np.square(vx) * np.square(np.pi / 2 - np.abs(angle))
    return np.where(angle * vx < 0, value, 0.0)


# Auxiliary terms (walk-these-ways), magnitudes >= 0 ------------------------------------------


def front_feet_contact(x: RewardInputs) -> np.ndarray:
    """Number of front feet touching the floor (they should be in the air).

    Not gated on "is upright": gated, the penalty fell off just below the upright threshold, and
    training found a sitting pose there (pitch about 50 degrees, front feet down) that kept most of
    Base Pitch at no risk.
    """
    return x.state.foot_contact[:, :2].sum(axis=1)


def gait(x: RewardInputs) -> np.ndarray:
    """Fraction of rear feet whose contact matches the gait clock, if upright.

    The clock phase advances at f^c; RL should be in stance while ``sin(2 pi phase) > 0``, RR while it is < 0.
    """
    rl_stance = np.sin(2 * np.pi * x.gait_phase) > 0
    desired = np.stack([rl_stance, ~rl_stance], axis=1)
    match = (x.state.foot_contact[:, 2:4] == desired).mean(axis=1)
    return np.where(x.state.is_upright, match, 0.0)


def action_rate(x: RewardInputs) -> np.ndarray:
    """``|a_t - a_{t-1}|^2``."""
    return np.sum(np.square(x.action - x.last_action), axis=1)


def action_smoothness(x: RewardInputs) -> np.ndarray:
    """``|a_t - 2 a_{t-1} + a_{t-2}|^2``."""
    return np.sum(np.square(x.action - 2 * x.last_action + x.last_last_action), axis=1)


def torques(x: RewardInputs) -> np.ndarray:
    """``|tau|^2``, the applied joint torques."""
    return np.sum(np.square(x.state.torques), axis=1)


def joint_vel(x: RewardInputs) -> np.ndarray:
    """``|qdot|^2``."""
    return np.sum(np.square(x.state.joint_vel), axis=1)


def joint_acc(x: RewardInputs) -> np.ndarray:
    """``|(qdot_t - qdot_{t-1}) / dt|^2``."""
    return np.sum(np.square((x.state.joint_vel - x.last_joint_vel) / x.dt), axis=1)


def joint_limits(x: RewardInputs) -> np.ndarray:
    """Sum of joint excursions past the soft limits [rad]."""
    q = x.state.joint_pos
    return np.sum(np.clip(x.joint_limits[:, 0] - q, 0, None) + np.clip(q - x.joint_limits[:, 1], 0, None), axis=1)


def collision(x: RewardInputs) -> np.ndarray:
    """Number of thighs and calf shanks touching the floor."""
    return x.state.thigh_contact.sum(axis=1) + x.state.calf_contact.sum(axis=1)


def foot_slip(x: RewardInputs) -> np.ndarray:
    """``sum over feet in contact of |v_foot,xy|^2``."""
    speed2 = np.sum(np.square(x.state.foot_vel[:, :, :2]), axis=2)
    return np.sum(np.where(x.state.foot_contact, speed2, 0.0), axis=1)


REWARD_TERMS: dict[str, Callable[[RewardInputs], np.ndarray]] = {
    f.__name__: f
    for f in (
        base_height,
        base_pitch,
        upright_balance,
        linear_tracking,
        angular_tracking,
        support_polygon,
        front_feet_contact,
        gait,
        action_rate,
        action_smoothness,
        torques,
        joint_vel,
        joint_acc,
        joint_limits,
        collision,
        foot_slip,
    )
}


def compute_reward(x: RewardInputs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Total reward (N,) and each weighted term (N,), skipping zero-weight terms; the termination term comes after,
    from :func:`add_termination`."""
    config = x.config
    factor = x.dt if config.scale_by_dt else 1.0
    terms = {
        name: weight * factor * REWARD_TERMS[name](x)
        for name, weight in config.scales.items()
        if weight != 0.0 and name != "termination"
    }
    values = np.stack(list(terms.values())) if terms else np.zeros((1, len(x.command)))
    positive = np.where(values >= 0, values, 0.0).sum(axis=0)
    negative = np.where(values < 0, values, 0.0).sum(axis=0)
    return positive * np.exp(negative / config.negative_sigma), terms


def add_termination(
    reward: np.ndarray, terms: dict[str, np.ndarray], crashed: np.ndarray, config: RewardConfig, dt: float
) -> np.ndarray:
    """``reward + w * crashed`` (times dt with ``scale_by_dt``), after the r+ * exp(r- / sigma-) combination, with
    ``w`` the ``"termination"`` weight (<= 0; 0 by default, which leaves the reward as it was). Adds the term to
    ``terms`` when its weight is not 0."""
    weight = config.scales["termination"] * (dt if config.scale_by_dt else 1.0)
    if weight == 0.0:
        return reward
    terms["termination"] = weight * crashed.astype(np.float64)
    return reward + terms["termination"]
