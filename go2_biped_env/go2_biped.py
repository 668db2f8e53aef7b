"""Go2Biped-v0: a Unitree Go2 that stands up from four legs and walks on its hind legs."""

from __future__ import annotations

import os
import sys
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from go2_biped_env.commands import fixed_command
from go2_biped_env.core import Go2BipedTask, TaskSettings
from go2_biped_env.kinematics import RobotState, robot_state


def headless_default_gl() -> None:
    """Without a display and without ``MUJOCO_GL``, offscreen rendering takes EGL (Gymnasium's renderer reads the
    variable when it makes its context): GLFW, the default, needs a display and fails with MuJoCo's cryptic
    "OpenGL platform library has not been loaded"."""
    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if headless and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "egl"


class Go2BipedEnv(gym.Env):
    """Bipedal locomotion of a Unitree Go2 (Zhang, Corcodel & Zhao, arXiv 2507.20382, section IV-A).

    Each episode starts on four legs, from the nominal pose with small joint noise and a random
    yaw; standing up is learned. The policy runs at 50 Hz (``sim_dt`` 0.005 s x ``n_substeps`` 4).

    **Action** (12,) in [-1, 1], order FL, FR, RL, RR x (hip, thigh, calf). Joint targets are
    offsets about the four-legged pose (0, 0.9, -1.8), ``q* = q_nominal + s * a``, with per-joint
    scales ``s``: hips ``action_scale * hip_scale_reduction`` (0.75 rad), front thighs and all calves
    ``action_scale`` (1.5 rad), rear thighs ``rear_thigh_action_scale`` (2.2 rad). A statically balanced
    vertical hind-leg stance needs rear-thigh targets 1.35-1.67 rad past the nominal for z^c in
    [0.45, 0.55] (:func:`go2_biped_env.stance.balanced_stance`), i.e. |a| <= 0.76. A PD law
    ``tau = kp (q* - q) - kd qdot`` (25, 0.6), clipped to +-23.7 / 23.7 / 45.43 N m, runs in
    MuJoCo's actuators at every physics step. The joints carry no passive damping or friction loss
    (as the paper's Isaac Gym assets), and the rotor inertia (armature 0.01 kg m^2) of the real Go2.

    **Actor observation** (paper section IV-A), float32:

    ====== ===================================================== ===========
    index  quantity                                              scale
    ====== ===================================================== ===========
    0-11   joint positions minus nominal [rad]                   1
    12-23  joint velocities [rad/s]                              0.05
    24-26  projected gravity, body frame                         1
    27-31  command vx, vy [m/s], wyaw [rad/s], z^c [m], f^c [Hz] 2, 2, 0.25, 2, 0.3
    32-43  last action                                           1
    44-45  gait clock sin, cos(2 pi phase) (``gait_clock=True``) 1
    46-48  IMU gyro, base angular velocity, body frame [rad/s]   0.25
           (``imu_gyro=True``; at 44-46 without the clock)
    ====== ===================================================== ===========

    ``gait_clock=False`` gives the paper's exact 44-d layout; the clock (phase advancing at f^c)
    is what makes the stepping-frequency command something a policy can follow. ``imu_gyro``
    adds what the real Go2's IMU measures and walk-these-ways' actor sees. ``obs_history=H`` (1 to 16)
    stacks the last H of these frames, newest first (H x 44 to 49 entries; an episode's first
    observation repeats its frame H times): a memory that one frame lacks, for what the actor
    cannot see but can infer from how the state moves (a gravity offset, its yaw rate without the
    gyro). Walk-these-ways feeds its actor 30 frames.

    **Privileged observation** (``privileged_obs=True``): the observation becomes a Dict with
    ``"policy"`` (the vector above) and ``"critic"`` (29,): friction, restitution, added base mass,
    CoM shift (3), motor strength, Kp factor, Kd factor, gravity offset (3), base velocity in the
    heading frame (3, x2), base angular velocity (3, x0.25), base height, push force on the base
    (3, x0.01), forearm force (3, x0.1), and foot contacts (4).

    **Rewards**: Table I and auxiliary terms, see :mod:`go2_biped_env.rewards`; every weighted term
    of the step is in ``info["reward_terms"]``. **Termination** (a crash): trunk or head on the
    floor, a flipped body (body z . world z < ``flip_threshold``), base lower than
    ``min_base_height``, diverged physics (``info["physics_diverged"]``), or a thigh on the floor
    while upright (sitting down from the hind-leg stance). On four legs a thigh or calf on the floor
    only costs the collision penalty, as in walk-these-ways: at Kp 25 the robot at rest has its
    thighs 1-2 cm above the floor (the official model's touch it), and when any thigh contact ended
    the episode (version 1), exploration noise ended four-legged episodes within 0.7 s. With
    ``stand_deadline_s``, an episode also ends once that time has passed while the robot is not standing
    (``"not_standing"``). Once an episode has been upright, a front foot or shank on the floor ends it
    (``"front_leg_contact"``, version 3): back on four legs is a fall, not a gait. ``info["termination"]``
    names the cause; the 1000-step time limit is a truncation.

    Every keyword is a setting; dataclass settings take instances or dicts of overrides:

    Args:
        task_version: the task's revision (3, the default); 1 gives the defaults that
            models/dppo_adaptive_v1 trained under, 2 those of sessions 4-5 (see
            :data:`go2_biped_env.core.TASK_REVISIONS`).
        robot_model: ``"primitive"`` (our own model), ``"menagerie"`` (the official one, through the
            ``mujoco-menagerie`` package, offline), or a path to a Go2 MJCF with the same joint names.
        sim_dt, n_substeps: physics step [s] and physics steps per control step.
        kp, kd: PD gains [N m/rad, N m s/rad].
        physics: MuJoCo's solver and contact options: a preset name (``"accurate"``, the default, or
            ``"fast"``), a :class:`~go2_biped_env.config.PhysicsConfig` or a dict of its fields.
        joint_damping, joint_armature, joint_frictionloss: passive joint dynamics (0, 0.01, 0); None
            keeps the robot model's own.
        action_scale, hip_scale_reduction, rear_thigh_action_scale: see Action.
        gait_clock: append the gait clock to the actor observation.
        imu_gyro: append the base angular velocity to the actor observation.
        obs_history: the number of frames the actor observation stacks, newest first (1: the frame alone).
        privileged_obs: Dict observation with the privileged ``"critic"`` entry.
        command: a fixed command (vx, vy, wyaw) or (vx, vy, wyaw, z^c, f^c), for evaluation.
        commands: :class:`~go2_biped_env.config.CommandConfig`, ranges and resampling interval.
        reward: :class:`~go2_biped_env.config.RewardConfig`; ``reward_scales`` overrides weights only.
        randomization: :class:`~go2_biped_env.config.RandomizationConfig` (on by default).
        perturbations: :class:`~go2_biped_env.config.PerturbationConfig`, pushes and forearm force.
        noise: :class:`~go2_biped_env.config.NoiseConfig`, sensor noise (off by default).
        target_pitch: p^c [rad], pi/2 (nose up).
        upright_threshold: "is upright" when body x . world z >= this (0.8, i.e. pitch >= 53 deg).
        min_base_height, flip_threshold: termination thresholds (0.12 m, -0.5).
        upright_start_fraction: the chance that an env starts all its episodes upright (a curriculum; 0).
            It is drawn once per seeding, not per episode, so that crashing cannot re-roll the start.
        upright_start_pose: where upright starts begin: ``"fixed"`` (default), a nose-up pose dropped onto its
            rear feet (about 1.7 cm above where it comes to rest, and off balance once it sags), or
            ``"loaded_stance"``, the balanced stance at z^c = 0.5 m at rest under load, with the joint noise on top.
        settled_start: four-legged episodes start at rest, where the PD holds the nominal pose under
            gravity (about 0.21 m), rather than at the menagerie's home height 0.27 m, which drops
            and lands the rear thighs on the floor without passive damping.
        thigh_contact_terminates: when a thigh on the floor ends the episode: ``"upright"`` (the
            default), ``"always"`` (version 1) or ``"never"``.
        front_leg_contact_terminates: once the episode has been upright, a front foot or shank on the
            floor ends it (True; versions 1-2: False, and policies learned to bound, dropping onto their
            front feet about once a second, which counted as surviving).
        stand_deadline_s, stand_min_height_fraction: a grace termination (a public Go2 hind-leg stand's,
            there after 100 steps = 2 s, with 0.8): from ``stand_deadline_s`` [s] into an episode on, it ends
            when the robot is not upright or its base is below the fraction of z^c. None (default): off.
        init_joint_noise: uniform joint-position noise at reset [rad].
        render_mode: ``"rgb_array"`` (offscreen, ``MUJOCO_GL=egl``) or ``"human"``.
        width, height: frame size of ``rgb_array``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, width: int = 640, height: int = 480, **settings: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} must be one of {self.metadata['render_modes']}")
        self.settings = TaskSettings.from_kwargs(**settings)
        if round(1.0 / self.settings.control_dt) != self.metadata["render_fps"]:
            self.metadata = {**self.metadata, "render_fps": round(1.0 / self.settings.control_dt)}
        self.task = Go2BipedTask(1, self.settings, scene=self.build_scene)
        self.model, self.data = self.task.models[0], self.task.datas[0]
        self._forearm_bodies = self.task.layout.calf_bodies[:2]
        self.action_space = self.settings.action_space()
        self.observation_space = self.settings.observation_space()
        self.render_mode, self.width, self.height = render_mode, width, height
        self._renderer = None

    @property
    def control_dt(self) -> float:
        """Seconds per control step (``sim_dt`` x ``n_substeps``)."""
        return self.settings.control_dt

    def set_command(self, command: np.typing.ArrayLike) -> None:
        """Replaces the command from the next step on: (vx, vy, wyaw) or the full 5-vector, as ``command=``.

        The periodic resampling still runs unless the env was built with a fixed ``command``.
        """
        self.task.command[0] = fixed_command(command)

    def set_command_velocity_scale(self, scale: float) -> None:
        """A command curriculum's hook: later commands draw (vx, vy, wyaw) from their ranges times ``scale``."""
        self.task.set_command_velocity_scale(scale, 0)

    def set_randomization_scale(self, scale: float) -> None:
        """A randomization curriculum's hook: later episodes draw from the ranges narrowed to ``scale`` of their width
        about the nominal model (0: none, 1: all of them)."""
        self.task.set_randomization_scale(scale, 0)

    def set_balance_assist(self, stiffness: float) -> None:
        """A balance-assist curriculum's hook: from the next step on, the assist's stiffness [N/m] (0: none)."""
        self.task.set_balance_assist(stiffness, 0)

    def build_scene(self, spec: mujoco.MjSpec) -> None:
        """Extension point for scenarios: adds scene elements to the instrumented robot spec before it compiles.

        Called once, from ``__init__``, so a subclass sets what it needs before calling ``super().__init__``.
        Go2Biped-v0 adds nothing; see :mod:`go2_biped_env.scenarios`.
        """

    def _observation(self, state: RobotState) -> np.ndarray | dict[str, np.ndarray]:
        obs = self.task.observe(state)
        return {key: value[0] for key, value in obs.items()} if isinstance(obs, dict) else obs[0]

    def _read_state(self) -> RobotState:
        d = self.data
        return robot_state(d.qpos[None], d.qvel[None], d.sensordata[None], self.task.layout, self.settings.upright_threshold)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None or self.task.rngs[0] is not self.np_random:
            self.task.set_rng(0, self.np_random)
        self.task.reset(0)
        self.data.xfrc_applied[:] = 0.0
        self.data.xfrc_applied[self._forearm_bodies, :3] = self.task.applied_forearm_force()[0]
        state = self._read_state()
        return self._observation(state), {"command": self.task.command[0].copy()}

    def step(self, action: np.ndarray):
        targets, push = self.task.apply_action(action)
        d = self.data
        d.ctrl[:] = targets[0]
        d.xfrc_applied[self.task.layout.base_body, :3] = push[0]
        d.xfrc_applied[self._forearm_bodies, :3] = self.task.acting_forearm_force[0]
        d.qacc_warmstart[:] = 0.0  # as mujoco.rollout starts each call, so that batched envs match this one
        mujoco.mj_step(self.model, d, nstep=self.settings.n_substeps)
        state, reward, terminated, infos = self.task.post_physics_step(d.qpos[None], d.qvel[None], d.sensordata[None])
        if self.render_mode == "human":
            self.render()
        return self._observation(state), float(reward[0]), bool(terminated[0]), False, infos[0]

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            headless_default_gl()
            self._renderer = MujocoRenderer(self.model, self.data, width=self.width, height=self.height, camera_name="track")
        try:
            return self._renderer.render(self.render_mode)
        except mujoco.FatalError as error:
            raise RuntimeError(
                f"MuJoCo could not render with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {error}. Without a display, "
                "set MUJOCO_GL=egl (a GPU or Mesa's EGL) or MUJOCO_GL=osmesa (software) before rendering"
            ) from error

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
