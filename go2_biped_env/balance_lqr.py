"""A full-state LQR of the hind-leg stance: proof that the stance can be balanced through the PD targets without
stepping, and a measure of how small the region is where linear feedback does so (RESULTS.md, session 9).

On two point feet the stance is an unstable equilibrium. :func:`stance_lqr` linearises one control
step at :func:`go2_biped_env.stance.loaded_stance`, where the balanced stance comes to rest under load:
``mujoco.mjd_transitionFD`` gives each physics step, and the steps are composed over ``n_substeps`` with
the PD targets held. It then solves the discounted discrete-time Riccati equation for a gain from the full state
error to the 12 joint targets. Episodes run from the equilibrium's own position and heading, because the rear feet's
place on the floor is not in ``qpos`` (the base's xy error is its offset from them).

The controller reads the full simulator state, which neither the actor nor a real robot has. It is a feasibility
check and a baseline, not a policy to deploy (``scripts/stance_lqr.py`` prints the hold times).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg

from go2_biped_env.core import TaskSettings, action_scales
from go2_biped_env.kinematics import quat_to_mat
from go2_biped_env.robot import NOMINAL_JOINT_POS, SensorLayout
from go2_biped_env.stance import balanced_stance, loaded_stance


@dataclass(frozen=True)
class StanceLQR:
    """A linear state feedback around the loaded stance: ``targets = joint_targets - gain @ error(state)``."""

    qpos: np.ndarray  # (nq,) the loaded equilibrium
    joint_targets: np.ndarray  # (12,) the PD targets held there, in JOINT_NAMES order [rad]
    gain: np.ndarray  # (12, 2 nv): rows in JOINT_NAMES order; columns the tangent position error, then qvel
    unstable_eigenvalues: tuple[float, ...]  # |eigenvalues| > 1 of one control step without feedback, ascending

    def error(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """(2 nv,) the state's difference from the equilibrium: tangent position (free joint first), then qvel."""
        position = np.zeros(model.nv)
        mujoco.mj_differentiatePos(model, position, 1.0, self.qpos, data.qpos)
        return np.concatenate([position, data.qvel])

    def targets(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """(12,) PD targets in JOINT_NAMES order for the current state, before clipping to the action range."""
        return self.joint_targets - self.gain @ self.error(model, data)


def stance_lqr(
    model: mujoco.MjModel,
    settings: TaskSettings,
    base_height: float = 0.5,
    joint_weight: float = 1.0,
    control_weight: float = 1000.0,
    discount: float = 0.995,
) -> StanceLQR:
    """The LQR of the loaded stance of ``model`` under ``settings`` (kp, n_substeps).

    The cost per control step weighs the base height (10), its orientation (100), the joint angles
    (``joint_weight``), the base velocities (1), the joint velocities (0.01) and the targets' change from the held
    ones (``control_weight``, per rad²). The base's xy position is free. A large ``control_weight`` keeps the
    feedback gentle: with 1, the targets saturate within a few steps and the stance falls sooner than without it.
    """
    if not (control_weight > 0 and joint_weight >= 0 and 0 < discount <= 1):
        raise ValueError(
            f"control_weight={control_weight!r} must be > 0, joint_weight={joint_weight!r} >= 0 "
            f"and discount={discount!r} in (0, 1]"
        )
    qpos = loaded_stance(model, settings.kp, base_height)
    targets = balanced_stance(model, base_height, settings.kp).joint_targets
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    data.ctrl[:] = targets  # an instrumented model's actuators are in JOINT_NAMES order
    nv = model.nv
    step_a = np.zeros((2 * nv + model.na, 2 * nv + model.na))
    step_b = np.zeros((2 * nv + model.na, model.nu))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, step_a, step_b, None, None)
    powers = [np.linalg.matrix_power(step_a, k) for k in range(settings.n_substeps + 1)]
    a = powers[-1]
    b = sum(powers[:-1]) @ step_b
    position_weights = np.full(nv, joint_weight)
    position_weights[:3] = (0.0, 0.0, 10.0)
    position_weights[3:6] = 100.0
    velocity_weights = np.full(nv, 0.01)
    velocity_weights[:6] = 1.0
    q = np.diag(np.concatenate([position_weights, velocity_weights]))
    r = control_weight * np.eye(model.nu)
    root = np.sqrt(discount)
    p = scipy.linalg.solve_discrete_are(root * a, root * b, q, r)
    gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    moduli = np.sort(np.abs(np.linalg.eigvals(a)))  # the free base's xy and heading give neutral modes at 1
    return StanceLQR(
        qpos=qpos,
        joint_targets=targets,
        gain=gain,
        unstable_eigenvalues=tuple(float(e) for e in moduli[moduli > 1.0 + 1e-3]),
    )


def hold_time(
    model: mujoco.MjModel,
    settings: TaskSettings,
    controller: StanceLQR,
    feedback: bool = True,
    seconds: float = 10.0,
    joint_noise: float = 0.02,
    action_noise: float = 0.0,
    seed: int = 0,
) -> float:
    """Seconds until the stance falls (the body's x axis below ``settings.upright_threshold`` from vertical, or the
    base below 0.3 m), at most ``seconds``, from ``controller``'s equilibrium with N(0, ``joint_noise``) rad added to
    each joint. Each control step's targets are the LQR's (or, with ``feedback=False``, the held ones) plus Gaussian
    noise of std ``action_noise`` in action units, clipped to the action range, as a policy's samples would be."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    data.qpos[:] = controller.qpos
    data.qpos[SensorLayout.from_model(model).joint_qpos] += rng.normal(0.0, joint_noise, 12)
    mujoco.mj_forward(model, data)
    scales = action_scales(settings)
    low, high = NOMINAL_JOINT_POS - scales, NOMINAL_JOINT_POS + scales
    for step in range(round(seconds / settings.control_dt)):
        targets = controller.targets(model, data) if feedback else controller.joint_targets
        targets = np.clip(targets + scales * rng.normal(0.0, action_noise, 12), low, high)
        data.ctrl[:] = targets
        mujoco.mj_step(model, data, nstep=settings.n_substeps)
        body_x_up = quat_to_mat(data.qpos[3:7])[2, 0]
        if body_x_up < settings.upright_threshold or data.qpos[2] < 0.3:
            return step * settings.control_dt
    return seconds
