"""Stances of the Go2: the statically balanced hind-leg stance, and the four-legged stand at rest.

The task asks for a vertical stance (pitch 90 degrees) at the commanded base height z^c. For a
given model and z^c, :func:`balanced_stance` solves for the rear-leg pose that puts both rear feet
on the floor right under the whole-body CoM, with the front legs folded, then the joint torques
that hold that pose against gravity (the floor carries the weight at the rear feet), and the PD
targets ``q* = q + tau / kp`` that produce those torques at rest. An action mapping must reach
these targets with room to spare, or a policy can only lean (see ``tests/test_stance.py``).
"""

from __future__ import annotations

import copy
import functools
import os
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import least_squares

from go2_biped_env.config import PhysicsConfig
from go2_biped_env.kinematics import nose_up_quat
from go2_biped_env.robot import (
    FOOT_RADIUS,
    JOINT_NAMES,
    LEGS,
    NOMINAL_BASE_HEIGHT,
    NOMINAL_JOINT_POS,
    TORQUE_LIMITS,
    JointDynamics,
    SensorLayout,
    compile_go2,
)

#: Hind-leg stance of the upright starts, per leg (hip, thigh, calf) [rad]: front legs folded, the whole-body CoM
#: over the rear feet at a base height of about 0.51 m. The solver starts from its rear leg and keeps its front legs.
UPRIGHT_FRONT_LEG, UPRIGHT_REAR_LEG = (0.0, 0.3, -2.4), (0.0, 2.35, -1.6)


@dataclass(frozen=True)
class BalancedStance:
    """A vertical hind-leg stance of one model at one base height."""

    base_height: float  # m
    qpos: np.ndarray  # (nq,) the pose: base at (0, 0, base_height), nose up, chest facing world +x
    joint_pos: np.ndarray  # (12,) in JOINT_NAMES order
    joint_torques: np.ndarray  # (12,) that hold the pose still [N m]
    joint_targets: np.ndarray  # (12,) PD targets q + tau / kp that give those torques at rest
    rear_foot_forces: np.ndarray  # (2, 3) world forces of the floor on RL and RR [N]


def balanced_stance(model: mujoco.MjModel, base_height: float, kp: float) -> BalancedStance:
    """The vertical stance of ``model`` (an instrumented Go2) with its base at ``base_height`` [m].

    Raises ``ValueError`` naming ``base_height`` when no such stance exists within the joint and torque
    limits, or when the floor would have to pull on a foot.
    """
    data = mujoco.MjData(model)
    joint_qpos = np.array([model.jnt_qposadr[model.joint(name).id] for name in JOINT_NAMES])
    joint_dof = np.array([model.jnt_dofadr[model.joint(name).id] for name in JOINT_NAMES])
    rear_sites = [model.site(f"{leg}_foot").id for leg in LEGS[2:]]

    def pose(rear_thigh_calf: np.ndarray) -> None:
        data.qpos[:] = model.qpos0
        data.qpos[:3] = (0.0, 0.0, base_height)
        data.qpos[3:7] = nose_up_quat()
        rear_leg = (0.0, *rear_thigh_calf)
        data.qpos[joint_qpos] = np.array(UPRIGHT_FRONT_LEG * 2 + rear_leg * 2)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)

    def residual(rear_thigh_calf: np.ndarray) -> np.ndarray:
        pose(rear_thigh_calf)
        feet = data.site_xpos[rear_sites]
        # feet on the floor, and the whole-body CoM over their midpoint along the chest direction (world x)
        return np.array([feet[:, 2].mean() - FOOT_RADIUS, data.subtree_com[0, 0] - feet[:, 0].mean()])

    solution = least_squares(residual, UPRIGHT_REAR_LEG[1:], xtol=1e-12, ftol=1e-12)
    if np.max(np.abs(solution.fun)) > 1e-6:
        raise ValueError(f"base_height={base_height!r}: no balanced vertical stance (residual {solution.fun})")
    pose(solution.x)
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    # At rest, actuators and floor hold gravity: tau + J^T f = qfrc_bias, with tau = 0 on the free joint.
    jacobians = []
    for site in rear_sites:
        jacp = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, None, site)
        jacobians.append(jacp)
    jac = np.concatenate(jacobians)  # (6, nv)
    forces = np.linalg.lstsq(jac[:, :6].T, data.qfrc_bias[:6], rcond=None)[0]
    torques = data.qfrc_bias[joint_dof] - jac[:, joint_dof].T @ forces
    joint_pos = data.qpos[joint_qpos].copy()
    ranges = model.jnt_range[[model.joint(name).id for name in JOINT_NAMES]]
    if np.any(joint_pos < ranges[:, 0]) or np.any(joint_pos > ranges[:, 1]):
        raise ValueError(f"base_height={base_height!r}: the stance leaves the joint ranges ({joint_pos})")
    if np.any(np.abs(torques) > TORQUE_LIMITS):
        raise ValueError(f"base_height={base_height!r}: the stance needs torques past the limits ({torques})")
    foot_forces = forces.reshape(2, 3)
    if np.any(foot_forces[:, 2] <= 0):
        raise ValueError(f"base_height={base_height!r}: the floor would pull on a rear foot ({foot_forces})")
    return BalancedStance(
        base_height=float(base_height),
        qpos=data.qpos.copy(),
        joint_pos=joint_pos,
        joint_torques=torques,
        joint_targets=joint_pos + torques / kp,
        rear_foot_forces=foot_forces,
    )


#: Stiffness [N/m] and damping [N s/m] of the spring that holds the CoM over the rear feet while the stance settles.
SETTLE_SPRING = (3000.0, 300.0)


def _rear_feet_xy(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    return np.mean([data.site_xpos[model.site(f"{leg}_foot").id, :2] for leg in ("RL", "RR")], axis=0)


def loaded_stance(model: mujoco.MjModel, kp: float, base_height: float = 0.5, seconds: float = 2.0) -> np.ndarray:
    """(nq,) the balanced stance at ``base_height`` [m] after ``seconds`` of settling under load with its PD
    targets held and the CoM held over the rear feet by :data:`SETTLE_SPRING`: the soft contacts give a few
    millimetres and the joints settle. It is an equilibrium of the robot alone (the spring's force there is
    almost zero), and the place from which linear feedback can hold the stance (:mod:`go2_biped_env.balance_lqr`).

    Raises ``ValueError`` if it has not come to rest (a joint or the base still moving faster than 0.05 units/s).
    """
    stance = balanced_stance(model, base_height, kp)
    data = mujoco.MjData(model)
    data.qpos[:] = stance.qpos
    data.ctrl[:] = stance.joint_targets  # an instrumented model's actuators are in JOINT_NAMES order
    base = SensorLayout.from_model(model).base_body
    stiffness, damping = SETTLE_SPRING
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_forward(model, data)
        offset = _rear_feet_xy(model, data) - data.subtree_com[base, :2]
        data.xfrc_applied[base, :2] = stiffness * offset - damping * data.qvel[:2]
        mujoco.mj_step(model, data)
    if np.abs(data.qvel).max() > 0.05:
        raise ValueError(f"the stance at base_height={base_height!r} did not settle (|qvel| {np.abs(data.qvel).max():.3f})")
    return data.qpos.copy()


@functools.lru_cache(maxsize=16)
def settled_four_legged_stand(
    robot_model: str | os.PathLike, kp: float, kd: float, sim_dt: float, joint_dynamics: JointDynamics, physics: PhysicsConfig
) -> tuple[float, np.ndarray, np.ndarray]:
    """Base height, base orientation (a pitch, w x y z) and joint angles at which the nominal four-legged pose
    comes to rest under gravity with zero action, on the robot alone with its nominal masses and gains (a
    randomized robot starts a few millimetres from its own rest).

    Found by simulating 2 s with heavy joint damping, which changes the way there but not the rest pose. The
    menagerie's home height (0.27 m) is about 6 cm above it: without passive damping, a start there overshoots
    and lands the rear thighs on the floor.
    """
    model = copy.copy(compile_go2(robot_model, kp=kp, kd=kd, sim_dt=sim_dt, joint_dynamics=joint_dynamics, physics=physics))
    layout = SensorLayout.from_model(model)
    model.dof_damping[layout.joint_qvel] = 2.0
    data = mujoco.MjData(model)
    data.qpos[2] = NOMINAL_BASE_HEIGHT
    data.qpos[layout.joint_qpos] = data.ctrl[:] = NOMINAL_JOINT_POS
    mujoco.mj_step(model, data, nstep=round(2.0 / sim_dt))
    return float(data.qpos[2]), data.qpos[3:7].copy(), data.qpos[layout.joint_qpos].copy()
