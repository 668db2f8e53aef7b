"""Robot state features, vectorized over a leading batch axis of envs.

Frames and conventions used by the observation, the rewards, the evaluation and the privileged
observation alike:

- **Body frame**: MuJoCo's base frame, x forward (nose), y left, z up through the back. On the hind
  legs the body x-axis points at the sky and the chest (body -z) faces the way the robot walks.
- **Heading frame**: yaw-only, z up, x along ``normalize(xy(body_x - body_z))``. That is the nose
  direction on four legs, the chest direction upright, and a smooth blend in between, so commands
  keep their meaning through the stand-up. ``vx``, ``vy`` and ``wyaw`` are measured in it.
- **Pitch** ``p = asin(body_x . z_world)``: 0 on four legs, pi/2 nose-up. ``pitch_rate`` is the
  angular velocity about body y, with nose-up positive.
- **Upright**: ``body_x . z_world >= upright_threshold``, i.e. ``p >= asin(upright_threshold)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from go2_biped_env.robot import SensorLayout


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3), body to world, of unit quaternions (..., 4) in MuJoCo's (w, x, y, z)."""
    w, x, y, z = np.moveaxis(quat, -1, 0)
    matrix = np.empty((*quat.shape[:-1], 3, 3))
    matrix[..., 0, 0], matrix[..., 0, 1], matrix[..., 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    matrix[..., 1, 0], matrix[..., 1, 1], matrix[..., 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    matrix[..., 2, 0], matrix[..., 2, 1], matrix[..., 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return matrix


def nose_up_quat(yaw: float = 0.0) -> np.ndarray:
    """The base orientation (w, x, y, z) pitched 90 degrees nose-up, its chest (body -z) facing world ``yaw``."""
    half_pitch, half_yaw = -math.pi / 4, yaw / 2
    # turn about world z, times nose-up about body y: (cos y, 0, 0, sin y) * (cos p, 0, sin p, 0)
    return np.array(
        [
            math.cos(half_yaw) * math.cos(half_pitch),
            -math.sin(half_yaw) * math.sin(half_pitch),
            math.cos(half_yaw) * math.sin(half_pitch),
            math.sin(half_yaw) * math.cos(half_pitch),
        ]
    )


@dataclass
class RobotState:
    """What the observation and the rewards need, for a batch of N envs (arrays with leading N)."""

    base_height: np.ndarray  # (N,) m
    rotation: np.ndarray  # (N, 3, 3) body to world
    projected_gravity: np.ndarray  # (N, 3) unit gravity direction in the body frame
    heading: np.ndarray  # (N, 2) unit x-axis of the heading frame, in world xy
    lin_vel: np.ndarray  # (N, 3) base velocity in the heading frame (vx, vy, vz)
    yaw_rate: np.ndarray  # (N,) world-z angular velocity
    ang_vel: np.ndarray  # (N, 3) base angular velocity in the body frame
    pitch: np.ndarray  # (N,) rad
    pitch_rate: np.ndarray  # (N,) rad/s, nose-up positive
    is_upright: np.ndarray  # (N,) bool
    joint_pos: np.ndarray  # (N, 12)
    joint_vel: np.ndarray  # (N, 12)
    torques: np.ndarray  # (N, 12) applied actuator torques
    foot_pos: np.ndarray  # (N, 4, 3) world
    foot_vel: np.ndarray  # (N, 4, 3) world
    foot_pos_base: np.ndarray  # (N, 4, 3) body frame
    foot_contact: np.ndarray  # (N, 4) bool
    base_contact: np.ndarray  # (N,) bool, trunk or head touches the floor
    thigh_contact: np.ndarray  # (N, 4) bool
    calf_contact: np.ndarray  # (N, 4) bool, shank (not foot) touches the floor


def robot_state(
    qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray, layout: SensorLayout, upright_threshold: float
) -> RobotState:
    """Features of N envs from their ``qpos`` (N, nq), ``qvel`` (N, nv) and ``sensordata`` (N, ns)."""
    rotation = quat_to_mat(qpos[:, 3:7])
    body_x, body_z = rotation[:, :, 0], rotation[:, :, 2]
    heading = body_x[:, :2] - body_z[:, :2]
    heading /= np.maximum(np.linalg.norm(heading, axis=1, keepdims=True), 1e-9)
    vel_world = qvel[:, 0:3]
    lin_vel = np.stack(
        [
            heading[:, 0] * vel_world[:, 0] + heading[:, 1] * vel_world[:, 1],
            -heading[:, 1] * vel_world[:, 0] + heading[:, 0] * vel_world[:, 1],
            vel_world[:, 2],
        ],
        axis=1,
    )
    ang_vel_body = qvel[:, 3:6]
    foot_contact = sensordata[:, layout.foot_contact] > 0
    calf_count = sensordata[:, layout.calf_contact] - sensordata[:, layout.foot_contact]
    return RobotState(
        base_height=qpos[:, 2],
        rotation=rotation,
        projected_gravity=-rotation[:, 2, :],
        heading=heading,
        lin_vel=lin_vel,
        yaw_rate=np.einsum("nj,nj->n", rotation[:, 2, :], ang_vel_body),
        ang_vel=ang_vel_body,
        pitch=np.arcsin(np.clip(body_x[:, 2], -1.0, 1.0)),
        pitch_rate=-ang_vel_body[:, 1],
        is_upright=body_x[:, 2] >= upright_threshold,
        joint_pos=qpos[:, layout.joint_qpos],
        joint_vel=qvel[:, layout.joint_qvel],
        torques=sensordata[:, layout.torque],
        foot_pos=sensordata[:, layout.foot_pos],
        foot_vel=sensordata[:, layout.foot_vel],
        foot_pos_base=sensordata[:, layout.foot_pos_base],
        foot_contact=foot_contact,
        base_contact=sensordata[:, layout.base_contact] > 0,
        thigh_contact=sensordata[:, layout.thigh_contact] > 0,
        calf_contact=calf_count > 0,
    )
