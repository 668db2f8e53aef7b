"""The Go2 biped task for a batch of N envs: resets, actions, observations, rewards, terminations.

Everything per step is computed vectorized across envs from ``qpos``, ``qvel`` and ``sensordata``
arrays; only resets and the draws of random events go env by env, each with its own generator,
so that N envs stepped together equal N envs stepped apart. The physics itself is stepped by
the caller (:class:`go2_biped_env.Go2BipedEnv` steps one MjData with ``mj_step``).
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from go2_biped_env import commands as cmd
from go2_biped_env import perturbations as pert
from go2_biped_env import randomization as dr
from go2_biped_env.config import (
    CommandConfig,
    NoiseConfig,
    PerturbationConfig,
    PhysicsConfig,
    RandomizationConfig,
    RewardConfig,
    check_balance_assist,
    merge,
    physics_config,
)
from go2_biped_env.kinematics import RobotState, nose_up_quat, robot_state
from go2_biped_env.rewards import RewardInputs, add_termination, compute_reward
from go2_biped_env.robot import (
    JOINT_NAMES,
    NOMINAL_BASE_HEIGHT,
    NOMINAL_JOINT_POS,
    JointDynamics,
    SceneBuilder,
    SensorLayout,
    compile_go2,
)
from go2_biped_env.stance import (
    UPRIGHT_FRONT_LEG,
    UPRIGHT_REAR_LEG,
    balanced_stance,
    loaded_stance,
    settled_four_legged_stand,
)

#: Actor observation scales (walk-these-ways): joint velocity 0.05, and per command component.
JOINT_VEL_SCALE = 0.05
COMMAND_SCALE = np.array([2.0, 2.0, 0.25, 2.0, 0.3])
LIN_VEL_SCALE, ANG_VEL_SCALE, PUSH_FORCE_SCALE, FOREARM_FORCE_SCALE = 2.0, 0.25, 0.01, 0.1
TERMINATION_CAUSES = (
    "physics_diverged",
    "base_contact",
    "thigh_contact",
    "front_leg_contact",
    "flipped",
    "low_base",
    "not_standing",
)
#: When a thigh on the floor ends the episode: always (version 1), only when upright (sitting down from the hind-leg
#: stance), or never (walk-these-ways: the collision penalty only).
THIGH_CONTACT_RULES = ("always", "upright", "never")
#: Upright starts: the fixed pose of UPRIGHT_*_LEG with its feet just on the floor, or the balanced stance at rest
#: under load (go2_biped_env.stance.loaded_stance), where linear feedback can hold it.
UPRIGHT_START_POSES = ("fixed", "loaded_stance")
#: A state component past this magnitude (or not finite) counts as diverged physics.
DIVERGENCE_LIMIT = 1e8
PAPER_OBS_DIM = 44
PRIVILEGED_OBS_DIM = 29
#: The most frames an actor observation may stack (``obs_history``): up to 22 every size names one layout.
MAX_OBS_HISTORY = 16

#: The task's revision. When a default changes (rewards, action map, physics, observations), the revision goes up
#: and :data:`TASK_REVISIONS` keeps the old defaults, so that a model trained before evaluates as it was trained:
#: its run folder records ``task_version`` (zoo YAMLs set it), and a run folder without it is version 1.
TASK_VERSION = 3
TASK_REVISIONS: dict[int, dict[str, Any]] = {
    # Sessions 1-3, the first shipped policy (models/dppo_adaptive_v1): issue 20 changed all of these.
    1: {
        "rear_thigh_action_scale": 1.5,
        # each model's own joint dynamics (2.0, 0.01, 0.2 for ours and the official one)
        "joint_damping": None,
        "joint_armature": None,
        "joint_frictionloss": None,
        "imu_gyro": False,
        "settled_start": False,
        "thigh_contact_terminates": "always",
        "front_leg_contact_terminates": False,
        "reward": {"angular_tracking_kernel": "multiply", "scales": {"base_height": 1.0, "support_polygon": 1.0}},
        "randomization": {"restitution": (0.0, 0.4)},
    },
    # Sessions 4-5 (issue 20). Its policies learned to rear up and drop onto their front feet about once a second,
    # a bound that version 2 did not count as a crash (RESULTS.md); version 3 ends the episode there.
    2: {"front_leg_contact_terminates": False},
    3: {},
}
_NESTED_SETTINGS = (
    ("commands", CommandConfig),
    ("reward", RewardConfig),
    ("randomization", RandomizationConfig),
    ("perturbations", PerturbationConfig),
    ("noise", NoiseConfig),
)


def _over(defaults: Mapping[str, Any], given: Any) -> Any:
    """``given`` (an instance or a dict of overrides) over a revision's ``defaults`` for one nested config."""
    if given is None:
        return dict(defaults)
    if not isinstance(given, Mapping):
        return given  # a complete instance
    merged = {**defaults, **given}
    if "scales" in defaults and "scales" in given:
        merged["scales"] = {**defaults["scales"], **given["scales"]}
    return merged


@dataclass(frozen=True)
class TaskSettings:
    """Every setting of Go2Biped-v0 except rendering; the environment's kwargs, validated."""

    task_version: int = TASK_VERSION
    robot_model: str | os.PathLike = "primitive"
    sim_dt: float = 0.005
    n_substeps: int = 4
    kp: float = 25.0
    kd: float = 0.6
    physics: PhysicsConfig = PhysicsConfig()
    joint_damping: float | None = 0.0
    joint_armature: float | None = 0.01
    joint_frictionloss: float | None = 0.0
    action_scale: float = 1.5
    hip_scale_reduction: float = 0.5
    rear_thigh_action_scale: float = 2.2
    gait_clock: bool = True
    imu_gyro: bool = False
    obs_history: int = 1
    privileged_obs: bool = False
    command: tuple[float, ...] | None = None
    commands: CommandConfig = CommandConfig()
    reward: RewardConfig = RewardConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    perturbations: PerturbationConfig = PerturbationConfig()
    noise: NoiseConfig = NoiseConfig()
    target_pitch: float = math.pi / 2
    upright_threshold: float = 0.8
    min_base_height: float = 0.12
    flip_threshold: float = -0.5
    upright_start_fraction: float = 0.0
    upright_start_pose: str = "fixed"
    settled_start: bool = True
    thigh_contact_terminates: str = "upright"
    front_leg_contact_terminates: bool = True
    stand_deadline_s: float | None = None
    stand_min_height_fraction: float = 0.8
    init_joint_noise: float = 0.1

    @classmethod
    def from_kwargs(cls, reward_scales: Mapping[str, float] | None = None, **kwargs: Any) -> TaskSettings:
        """Validated settings; dataclass fields accept dicts of overrides, ``reward_scales`` is a shortcut.

        Settings not given take the defaults of ``task_version`` (see :data:`TASK_REVISIONS`).
        """
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise TypeError(f"unknown Go2Biped setting(s) {unknown}; known: {sorted(known | {'reward_scales'})}")
        version = kwargs.setdefault("task_version", TASK_VERSION)
        if version not in TASK_REVISIONS:
            raise ValueError(f"task_version={version!r} must be one of {sorted(TASK_REVISIONS)}")
        revision = TASK_REVISIONS[version]
        nested = {name for name, _ in _NESTED_SETTINGS}
        kwargs = {**{k: v for k, v in revision.items() if k not in nested}, **kwargs}
        for name, kind in _NESTED_SETTINGS:
            kwargs[name] = merge(kind, _over(revision.get(name, {}), kwargs.get(name)))
        kwargs["physics"] = physics_config(kwargs.get("physics"))
        if reward_scales is not None:
            reward = kwargs["reward"]
            kwargs["reward"] = RewardConfig(**{**reward.__dict__, "scales": {**reward.scales, **reward_scales}})
        if kwargs.get("command") is not None:
            kwargs["command"] = tuple(cmd.fixed_command(kwargs["command"]))
        return cls(**kwargs)

    def __post_init__(self) -> None:
        positive = ("sim_dt", "kp", "action_scale", "rear_thigh_action_scale")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)!r} must be > 0")
        self._check_counts()
        for name in ("kd", "joint_damping", "joint_armature", "joint_frictionloss"):
            value = getattr(self, name)
            if value is not None and not value >= 0:
                raise ValueError(f"{name}={value!r} must be >= 0 (or None for the robot model's own)")
        for name in ("hip_scale_reduction", "upright_start_fraction", "stand_min_height_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name}={getattr(self, name)!r} must be in [0, 1]")
        if not -1 < self.upright_threshold < 1:
            raise ValueError(f"upright_threshold={self.upright_threshold!r} must be in (-1, 1)")
        if not -1 <= self.flip_threshold < 1:
            raise ValueError(f"flip_threshold={self.flip_threshold!r} must be in [-1, 1)")
        for name, choices in (("upright_start_pose", UPRIGHT_START_POSES), ("thigh_contact_terminates", THIGH_CONTACT_RULES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name}={getattr(self, name)!r} must be one of {choices}")
        if not isinstance(self.front_leg_contact_terminates, bool):
            raise ValueError(f"front_leg_contact_terminates={self.front_leg_contact_terminates!r} must be True or False")
        if self.stand_deadline_s is not None and not self.stand_deadline_s >= 0:
            raise ValueError(f"stand_deadline_s={self.stand_deadline_s!r} must be >= 0 (or None: no deadline)")
        if self.min_base_height < 0 or self.init_joint_noise < 0:
            raise ValueError(
                f"min_base_height={self.min_base_height!r} and init_joint_noise={self.init_joint_noise!r} must be >= 0"
            )

    def _check_counts(self) -> None:
        for name, high in (("n_substeps", math.inf), ("obs_history", MAX_OBS_HISTORY)):
            if not (isinstance(getattr(self, name), int) and 1 <= getattr(self, name) <= high):
                raise ValueError(f"{name}={getattr(self, name)!r} must be an integer in [1, {high}]")

    @property
    def control_dt(self) -> float:
        return self.sim_dt * self.n_substeps

    def compile_robot(self, scene: SceneBuilder | None = None) -> mujoco.MjModel:
        """The instrumented robot model of these settings (its gains, timestep, joint dynamics and physics)."""
        return compile_go2(
            self.robot_model,
            kp=self.kp,
            kd=self.kd,
            sim_dt=self.sim_dt,
            scene=scene,
            joint_dynamics=self.joint_dynamics,
            physics=self.physics,
        )

    @property
    def actor_frame_dim(self) -> int:
        """The size of one frame of the actor observation: 44 to 49."""
        return PAPER_OBS_DIM + (2 if self.gait_clock else 0) + (3 if self.imu_gyro else 0)

    @property
    def actor_obs_dim(self) -> int:
        """The actor observation's size: ``obs_history`` frames of :attr:`actor_frame_dim`."""
        return self.actor_frame_dim * self.obs_history

    @property
    def joint_dynamics(self) -> JointDynamics:
        return JointDynamics(self.joint_damping, self.joint_armature, self.joint_frictionloss)

    def observation_space(self) -> spaces.Box | spaces.Dict:
        """The actor Box, or with ``privileged_obs`` a Dict of ``"policy"`` and ``"critic"``."""
        policy = spaces.Box(-np.inf, np.inf, shape=(self.actor_obs_dim,), dtype=np.float32)
        if not self.privileged_obs:
            return policy
        return spaces.Dict(
            {"policy": policy, "critic": spaces.Box(-np.inf, np.inf, shape=(PRIVILEGED_OBS_DIM,), dtype=np.float32)}
        )

    @staticmethod
    def action_space() -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(12,), dtype=np.float32)


#: Actor observation sizes and the layouts they mean: (gait_clock, imu_gyro, obs_history). Up to
#: :data:`MAX_OBS_HISTORY` frames, every size names one layout, so that a size alone tells a policy's inputs.
ACTOR_LAYOUTS = {
    TaskSettings(gait_clock=clock, imu_gyro=gyro, obs_history=history).actor_obs_dim: (clock, gyro, history)
    for clock in (False, True)
    for gyro in (False, True)
    for history in range(1, MAX_OBS_HISTORY + 1)
}


def action_scales(settings: TaskSettings) -> np.ndarray:
    """(12,) factors from action to joint-target offset [rad].

    ``action_scale`` x (``hip_scale_reduction``, 1, 1) per leg, except the rear thighs, which take
    ``rear_thigh_action_scale``: a balanced vertical stance needs them 1.35-1.67 rad past the nominal
    pose for z^c in [0.45, 0.55] (:mod:`go2_biped_env.stance`), out of reach of the other joints' 1.5.
    """
    scales = settings.action_scale * np.tile([settings.hip_scale_reduction, 1.0, 1.0], 4)
    scales[[JOINT_NAMES.index("RL_thigh_joint"), JOINT_NAMES.index("RR_thigh_joint")]] = settings.rear_thigh_action_scale
    return scales


def stance_hold_action(model: mujoco.MjModel, settings: TaskSettings, base_height: float = 0.5) -> np.ndarray:
    """(12,) the action whose PD targets hold ``model``'s balanced hind-leg stance at ``base_height`` [m].

    Held without feedback, it is the baseline a balancing policy must beat: the stance is an unstable equilibrium
    on two point feet, and the robot tips over within about a second (``scripts/stance_report.py --upright-start``).
    """
    stance = balanced_stance(model, base_height, settings.kp)
    return (stance.joint_targets - NOMINAL_JOINT_POS) / action_scales(settings)


def balance_assist_force(
    state: RobotState, qpos: np.ndarray, qvel: np.ndarray, stiffness: np.ndarray, max_force: float, acting: np.ndarray
) -> np.ndarray:
    """(N, 3) world force of the balance assist: where ``acting`` (N,) and upright,
    ``-k (base_xy - rear feet midpoint_xy) - 0.1 k v_xy``, its magnitude capped at ``max_force``; zero elsewhere."""
    force = np.zeros((len(stiffness), 3))
    on = acting & state.is_upright & (stiffness > 0)
    if not on.any():
        return force
    offset = state.foot_pos[on, 2:4, :2].mean(axis=1) - qpos[on, 0:2]
    pull = stiffness[on, None] * (offset - 0.1 * qvel[on, 0:2])
    magnitude = np.linalg.norm(pull, axis=1, keepdims=True)
    force[on, :2] = pull * np.minimum(1.0, max_force / np.maximum(magnitude, 1e-12))
    return force


def joint_targets(action: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Joint targets ``q* = q_nominal + scales * a`` of actions ``a`` (..., 12) already clipped to [-1, 1]."""
    return NOMINAL_JOINT_POS + scales * action


def advance_gait_phase(phase: np.ndarray, step_frequency: np.ndarray, control_dt: float) -> np.ndarray:
    """The gait clock's phase in [0, 1) one control step later, advancing at the commanded frequency f^c."""
    return np.mod(phase + step_frequency * control_dt, 1.0)


def assemble_actor_observation(
    joint_pos: np.ndarray,
    joint_vel: np.ndarray,
    projected_gravity: np.ndarray,
    command: np.ndarray,
    last_action: np.ndarray,
    gait_phase: np.ndarray | None,
    gyro: np.ndarray | None = None,
) -> np.ndarray:
    """Actor observations (N, 44 to 49) float32 from measured quantities of N envs, scaled as documented in
    :class:`go2_biped_env.Go2BipedEnv`; ``gait_phase`` (N,) appends the gait clock and ``gyro`` (N, 3), the
    IMU's body-frame angular velocity [rad/s], appends that; None leaves each out.

    ``joint_pos`` (N, 12) are absolute joint angles, ``joint_vel`` (N, 12) in rad/s, ``command`` (N, 5).
    """
    parts = [
        joint_pos - NOMINAL_JOINT_POS,
        JOINT_VEL_SCALE * joint_vel,
        projected_gravity,
        COMMAND_SCALE * command,
        last_action,
    ]
    if gait_phase is not None:
        angle = 2 * np.pi * gait_phase
        parts += [np.sin(angle)[:, None], np.cos(angle)[:, None]]
    if gyro is not None:
        parts.append(ANG_VEL_SCALE * gyro)
    return np.concatenate(parts, axis=1).astype(np.float32)


def assemble_privileged_observation(
    domain: np.ndarray, state: RobotState, push_force: np.ndarray, forearm_force: np.ndarray
) -> np.ndarray:
    """Privileged observations (N, 29) float32 of N envs: domain parameters (N, 12)
    (:meth:`~go2_biped_env.randomization.DomainParams.vector`), base velocity in the heading frame (3), base angular
    velocity in the body frame (3), base height (1), push force on the base (3), forearm force (3), foot contacts (4)."""
    return np.concatenate(
        [
            domain,
            LIN_VEL_SCALE * state.lin_vel,
            ANG_VEL_SCALE * state.ang_vel,
            state.base_height[:, None],
            PUSH_FORCE_SCALE * push_force,
            FOREARM_FORCE_SCALE * forearm_force,
            state.foot_contact.astype(np.float64),
        ],
        axis=1,
    ).astype(np.float32)


def replace_diverged(
    qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The state with diverged envs (non-finite, or past ``DIVERGENCE_LIMIT``) replaced by a finite one (zeros,
    unit quaternion), and which envs diverged; their episodes end anyway."""
    diverged = ~(
        np.all(np.abs(qpos) < DIVERGENCE_LIMIT, axis=1)
        & np.all(np.abs(qvel) < DIVERGENCE_LIMIT, axis=1)
        & np.all(np.isfinite(sensordata), axis=1)
    )
    if diverged.any():
        qpos, qvel, sensordata = (np.where(diverged[:, None], 0.0, a) for a in (qpos, qvel, sensordata))
        qpos[diverged, 3] = 1.0
    return qpos, qvel, sensordata, diverged


def termination_causes(
    state: RobotState,
    settings: TaskSettings,
    command: np.ndarray,
    elapsed_s: np.ndarray | float,
    diverged: np.ndarray | None = None,
    has_stood: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Per cause of :data:`TERMINATION_CAUSES`, which of the N envs it ends: the task's termination rule, which
    deployment uses too. ``elapsed_s`` is the time into the episode (for ``stand_deadline_s``), ``has_stood``
    whether each episode has been upright yet, this step included (for ``front_leg_contact_terminates``; None:
    not yet)."""
    s = settings
    n = len(state.base_height)
    thigh_rule = s.thigh_contact_terminates
    thigh_ends = state.is_upright if thigh_rule == "upright" else np.full(n, thigh_rule == "always")
    not_standing = np.zeros(n, dtype=bool)
    if s.stand_deadline_s is not None:  # the grace termination of a public Go2 hind-leg stand (rsl_rl)
        standing = state.is_upright & (state.base_height >= s.stand_min_height_fraction * command[:, 3])
        not_standing = (np.asarray(elapsed_s) >= s.stand_deadline_s) & ~standing
    back_on_four_legs = np.zeros(n, dtype=bool)
    if s.front_leg_contact_terminates and has_stood is not None:  # a front foot or shank on the floor after standing
        back_on_four_legs = has_stood & (state.foot_contact[:, :2] | state.calf_contact[:, :2]).any(axis=1)
    return {
        "base_contact": state.base_contact,
        "thigh_contact": state.thigh_contact.any(axis=1) & thigh_ends,
        "front_leg_contact": back_on_four_legs,
        "flipped": state.rotation[:, 2, 2] < s.flip_threshold,
        "low_base": state.base_height < s.min_base_height,
        "not_standing": not_standing,
        "physics_diverged": np.zeros(n, dtype=bool) if diverged is None else diverged,
    }


class Go2BipedTask:
    """State and logic of N Go2 biped envs; each env has its own MjModel (randomization) and MjData.

    ``scene`` adds scene elements to the model before it compiles (see :func:`~go2_biped_env.robot.compile_go2`).
    """

    def __init__(self, n_envs: int, settings: TaskSettings, scene: SceneBuilder | None = None) -> None:
        if n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r} must be >= 1")
        self.n_envs, self.settings = n_envs, settings
        template = settings.compile_robot(scene)
        self.models = [copy.copy(template) for _ in range(n_envs)] if n_envs > 1 else [template]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.layout = SensorLayout.from_model(template)
        self.nominal = dr.NominalModel.of(template, self.layout.base_body)
        self.control_dt = settings.control_dt
        self.action_scale = action_scales(settings)
        joint_range = np.array([template.jnt_range[template.joint(name).id] for name in JOINT_NAMES])
        mid, half = joint_range.mean(axis=1), 0.5 * (joint_range[:, 1] - joint_range[:, 0])
        self.soft_joint_limits = np.stack(
            [mid - half * settings.reward.soft_joint_limit, mid + half * settings.reward.soft_joint_limit], axis=1
        )
        self.push_period, self.push_duration = pert.push_window(settings.perturbations, self.control_dt)
        self.forearm_force = np.asarray(settings.perturbations.forearm_force, dtype=np.float64)
        self.upright_height = self._upright_start_height(template)
        #: The nominal robot's balanced stance at rest under load (``upright_start_pose="loaded_stance"``), or None: the
        #: qpos of the robot alone, settled without the scene (whose bodies come after the robot's in qpos).
        self.loaded_stance = (
            loaded_stance(template if scene is None else settings.compile_robot(), settings.kp)
            if settings.upright_start_pose == "loaded_stance"
            else None
        )
        self.four_legged_start = (
            settled_four_legged_stand(
                settings.robot_model, settings.kp, settings.kd, settings.sim_dt, settings.joint_dynamics, settings.physics
            )
            if settings.settled_start
            else None
        )
        n = n_envs
        self.command = np.zeros((n, 5))
        #: Per env, the factor on the sampled velocity ranges (a command curriculum; 1 = the full ranges).
        self.command_velocity_scale = np.ones(n)
        #: Per env, the width of the randomization ranges that its next draws take (a curriculum's; 1: all of them).
        self.randomization_scale = np.ones(n)
        self.action = np.zeros((n, 12))
        self.last_action = np.zeros((n, 12))
        self.last_last_action = np.zeros((n, 12))
        self.last_joint_vel = np.zeros((n, 12))
        self.gait_phase = np.zeros(n)
        #: Per env, the actor observation's last ``obs_history`` frames, newest first, and whether its next
        #: observation starts an episode (which fills every frame with it).
        self.actor_frames = np.zeros((n, settings.obs_history, settings.actor_frame_dim), dtype=np.float32)
        self.history_starts = np.ones(n, dtype=bool)
        self.episode_step = np.zeros(n, dtype=np.int64)
        #: Per env, whether its episode has been upright yet (for ``front_leg_contact_terminates``).
        self.has_stood = np.zeros(n, dtype=bool)
        #: The force on each front calf during the current control step (N, 3), which the infos report.
        self.acting_forearm_force = self.applied_forearm_force().copy()
        self.push_force = np.zeros((n, 3))
        self.push_count = np.zeros(n, dtype=np.int64)
        #: Per env, the stiffness [N/m] of the balance assist (``PerturbationConfig.balance_assist``), and its force
        #: on the base for the next control step (world frame, set after each step from the state). It acts only in
        #: envs whose episodes start upright, so that the four-legged starts learn to stand up as without it.
        self.balance_assist = np.full(n, settings.perturbations.balance_assist)
        self.assist_force = np.zeros((n, 3))
        self.domain = [dr.DomainParams() for _ in range(n)]
        #: Per env, whether its MjModel changed (randomization at a reset, gravity resampling) since a physics backend
        #: with its own copy of the models last took it (:meth:`~go2_biped_env.physics.PhysicsBackend.sync_models`).
        self.model_changed = np.zeros(n, dtype=bool)
        #: (N, 12) each env's ``domain[i].vector()``, kept in step with it for the privileged observation.
        self.domain_vectors = np.stack([params.vector() for params in self.domain])
        self.rngs = [np.random.default_rng() for _ in range(n)]
        #: Per env, whether its episodes start upright. Drawn (``upright_start_fraction``) at the env's first reset
        #: after its generator is set, then kept: a crash must not re-roll a four-legged start into an upright one,
        #: or crashing at once becomes the fastest way to reward (training found this with per-episode draws).
        self.starts_upright = np.zeros(n, dtype=bool)
        self._start_drawn = np.zeros(n, dtype=bool)

    # resets -----------------------------------------------------------------------------------

    def _upright_start_height(self, model: mujoco.MjModel) -> float:
        """Base height at which the upright start pose has its rear feet on the floor."""
        data = mujoco.MjData(model)
        self._set_upright_pose(data, height=1.0, yaw=0.0)
        mujoco.mj_forward(model, data)
        rear_z = data.sensordata[self.layout.foot_pos[2:4, 2]].min()
        return 1.0 - rear_z + 0.022

    def _set_upright_pose(self, data: mujoco.MjData, height: float, yaw: float) -> None:
        data.qpos[3:7] = nose_up_quat(yaw)
        data.qpos[2] = height
        data.qpos[self.layout.joint_qpos] = np.array(UPRIGHT_FRONT_LEG * 2 + UPRIGHT_REAR_LEG * 2)

    def set_command_velocity_scale(self, scale: float, envs: np.ndarray | slice = slice(None)) -> None:
        """From the next sampled command on, envs ``envs`` draw (vx, vy, wyaw) from their ranges times ``scale``."""
        self.command_velocity_scale[envs] = cmd.check_velocity_scale(scale)

    def set_randomization_scale(self, scale: float, envs: np.ndarray | slice = slice(None)) -> None:
        """From their next episode (and gravity draw) on, envs ``envs`` draw their domain from the randomization ranges
        narrowed to ``scale`` of their width about the nominal model (:func:`~go2_biped_env.randomization.scaled_ranges`)."""
        self.randomization_scale[envs] = dr.check_randomization_scale(scale)

    def randomization(self, index: int) -> RandomizationConfig:
        """The ranges that env ``index`` draws from now: the settings' at its :attr:`randomization_scale`."""
        return dr.scaled_ranges(self.settings.randomization, self.randomization_scale[index], self.nominal.geom_friction[0, 0])

    def applied_forearm_force(self, envs: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The force on each front calf of envs ``envs`` this step, (n, 3): ``forearm_force``, or with
        ``forearm_force_after_standing`` zero until the episode's first upright step."""
        force = np.broadcast_to(self.forearm_force, (self.n_envs, 3))[envs]
        if self.settings.perturbations.forearm_force_after_standing:
            force = force * self.has_stood[envs, None]
        return force

    def set_balance_assist(self, stiffness: float, envs: np.ndarray | slice = slice(None)) -> None:
        """From the next step on, envs ``envs`` get a balance assist of ``stiffness`` [N/m] (0: none) in the episodes
        that start upright."""
        self.balance_assist[envs] = check_balance_assist(stiffness)

    def seed(self, index: int, seed: int | None) -> None:
        """Seeds env ``index`` as Gymnasium's ``reset(seed=seed)`` seeds ``np_random``."""
        self.set_rng(index, seeding.np_random(seed)[0])

    def set_rng(self, index: int, rng: np.random.Generator) -> None:
        """Gives env ``index`` the generator ``rng``; its next reset draws its start kind anew."""
        self.rngs[index] = rng
        self._start_drawn[index] = False

    def observe(self, state: RobotState, envs: np.ndarray | slice = slice(None)) -> np.ndarray | dict[str, np.ndarray]:
        """The observation of the envs ``envs``: a Box array, or a Dict of arrays with ``privileged_obs``."""
        policy = self.actor_observation(state, envs)
        if self.settings.privileged_obs:
            return {"policy": policy, "critic": self.privileged_observation(state, envs)}
        return policy

    def reset(self, index: int) -> None:
        """Starts a new episode in env ``index``: domain, command, pose (four legs unless the env starts upright)."""
        s, rng, model, data = self.settings, self.rngs[index], self.models[index], self.datas[index]
        self.history_starts[index] = True
        self.domain[index] = dr.sample_domain(rng, self.randomization(index), self.nominal)
        self.domain_vectors[index] = self.domain[index].vector()
        if s.randomization.enabled:
            dr.apply_domain(model, self.nominal, self.domain[index], self.layout.base_body)
            self.model_changed[index] = True
        self.command[index] = (
            s.command if s.command is not None else cmd.sample_command(rng, s.commands, self.command_velocity_scale[index])
        )
        mujoco.mj_resetData(model, data)
        yaw = rng.uniform(-math.pi, math.pi)
        if not self._start_drawn[index]:
            self.starts_upright[index] = rng.uniform() < s.upright_start_fraction
            self._start_drawn[index] = True
        turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        if self.starts_upright[index] and self.loaded_stance is not None:
            data.qpos[: self.loaded_stance.size] = self.loaded_stance
            mujoco.mju_mulQuat(data.qpos[3:7], turn, self.loaded_stance[3:7])
        elif self.starts_upright[index]:
            self._set_upright_pose(data, self.upright_height, yaw)
        elif self.four_legged_start is not None:
            height, pitch, joints = self.four_legged_start
            data.qpos[2] = height
            mujoco.mju_mulQuat(data.qpos[3:7], turn, pitch)
            data.qpos[self.layout.joint_qpos] = joints
        else:
            data.qpos[2] = NOMINAL_BASE_HEIGHT
            data.qpos[3:7] = turn
            data.qpos[self.layout.joint_qpos] = NOMINAL_JOINT_POS
        data.qpos[self.layout.joint_qpos] += rng.uniform(-s.init_joint_noise, s.init_joint_noise, size=12)
        data.ctrl[:] = data.qpos[self.layout.joint_qpos]
        mujoco.mj_forward(model, data)
        buffers = (
            self.action,
            self.last_action,
            self.last_last_action,
            self.last_joint_vel,
            self.push_force,
            self.assist_force,
        )
        for buffer in buffers:
            # qvel is zero after the reset, so the last joint velocity is too
            buffer[index] = 0.0
        self.gait_phase[index] = 0.0
        self.episode_step[index] = 0
        self.has_stood[index] = False
        self.push_count[index] = 0

    # one control step ---------------------------------------------------------------------------

    def apply_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Validates and stores the actions (N, 12); returns joint targets (N, 12) and the forces (N, 3) on the base:
        pushes plus the balance assist. The forearm force of the step is ``acting_forearm_force``."""
        action = np.asarray(action, dtype=np.float64)
        if action.size != 12 * self.n_envs:
            expected = "(12,)" if self.n_envs == 1 else f"({self.n_envs}, 12)"
            raise ValueError(f"action of shape {action.shape}: Go2Biped takes {expected}, one target per joint")
        action = action.reshape(self.n_envs, 12)
        if not np.all(np.isfinite(action)):
            bad = np.argwhere(~np.isfinite(action))[0]
            raise ValueError(f"action[{bad[0]}, {bad[1]}]={action[tuple(bad)]!r} is not finite")
        self.last_last_action[:] = self.last_action
        self.last_action[:] = self.action
        self.action[:] = np.clip(action, -1.0, 1.0)
        self._update_pushes()
        self.acting_forearm_force = self.applied_forearm_force().copy()
        return joint_targets(self.action, self.action_scale), self.push_force + self.assist_force

    def _update_pushes(self) -> None:
        step = self.episode_step
        for i in np.flatnonzero(pert.push_starts(step, self.push_period)):
            self.push_force[i] = pert.sample_push(self.rngs[i], self.settings.perturbations, int(self.push_count[i]))
            self.push_count[i] += 1
        active = pert.push_active(step, self.push_period, self.push_duration)
        self.push_force[~active] = 0.0

    def post_physics_step(
        self, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray
    ) -> tuple[RobotState, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """After the physics of one control step: state, reward (N,), terminated (N,), infos; then the
        command and gravity resampling of the envs that go on.

        An env whose physics diverged (NaN, inf, or a value past ``DIVERGENCE_LIMIT`` in its state;
        MuJoCo's own auto-reset is disabled so that this shows) terminates with reward 0 and
        ``info["physics_diverged"]``. Sensor-based features (feet, contacts, torques) come from the
        last physics step's forward pass, one physics step (5 ms) older than ``qpos``; single and
        batched envs share this.
        """
        s = self.settings
        qpos, qvel, sensordata, diverged = replace_diverged(qpos, qvel, sensordata)
        self._advance_clocks()
        state = robot_state(qpos, qvel, sensordata, self.layout, s.upright_threshold)
        reward, terms = self._reward(state)
        self.has_stood |= state.is_upright
        causes = termination_causes(state, s, self.command, self.episode_step * self.control_dt, diverged, self.has_stood)
        terminated = np.logical_or.reduce(list(causes.values()))
        reward = add_termination(reward, terms, terminated, s.reward, self.control_dt)
        reward = np.where(diverged, 0.0, reward)
        infos = self._infos(state, terms, causes)
        self._resample(terminated)
        self.assist_force = balance_assist_force(
            state, qpos, qvel, self.balance_assist, s.perturbations.balance_assist_max_force, self.starts_upright
        )
        return state, reward, terminated, infos

    def _advance_clocks(self) -> None:
        self.episode_step += 1
        self.gait_phase = advance_gait_phase(self.gait_phase, self.command[:, 4], self.control_dt)

    def _reward(self, state: RobotState) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Table I's reward of this step and its weighted terms; remembers the joint velocities for the next."""
        s = self.settings
        inputs = RewardInputs(
            state=state,
            command=self.command,
            action=self.action,
            last_action=self.last_action,
            last_last_action=self.last_last_action,
            last_joint_vel=self.last_joint_vel,
            gait_phase=self.gait_phase,
            joint_limits=self.soft_joint_limits,
            dt=self.control_dt,
            config=s.reward,
            target_pitch=s.target_pitch,
        )
        self.last_joint_vel = state.joint_vel
        return compute_reward(inputs)

    def _infos(self, state: RobotState, terms: dict[str, np.ndarray], causes: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        """One info dict per env, built from whole-batch conversions: the arrays in them are rows of per-step copies."""
        n = self.n_envs
        names = list(terms)
        term_rows = np.stack([terms[name] for name in names], axis=1).tolist() if names else [[] for _ in range(n)]
        fired = np.stack([causes[name] for name in TERMINATION_CAUSES], axis=1)
        cause_names = [TERMINATION_CAUSES[k] if fired[i, k] else None for i, k in enumerate(np.argmax(fired, axis=1))]
        diverged = causes["physics_diverged"].tolist()
        upright, upright_start = state.is_upright.tolist(), self.starts_upright.tolist()
        front_feet = state.foot_contact[:, :2].sum(axis=1).tolist()
        tracking_error = state.lin_vel[:, :2] - self.command[:, :2]
        yaw_rate_error = (state.yaw_rate - self.command[:, 2]).tolist()
        heading = np.arctan2(state.heading[:, 1], state.heading[:, 0]).tolist()
        base_height = state.base_height.tolist()
        command, push_force = self.command.copy(), self.push_force.copy()
        forearm_force = self.acting_forearm_force.copy()
        return [
            {
                "reward_terms": dict(zip(names, term_rows[i], strict=True)),
                "termination": cause_names[i],
                "physics_diverged": diverged[i],
                "is_upright": upright[i],
                "upright_start": upright_start[i],
                "front_feet_contacts": front_feet[i],
                "tracking_error": tracking_error[i],
                "yaw_rate_error": yaw_rate_error[i],
                "heading": heading[i],
                "base_height": base_height[i],
                "command": command[i],
                "push_force": push_force[i],
                "forearm_force": forearm_force[i],
            }
            for i in range(n)
        ]

    def _resample(self, terminated: np.ndarray) -> None:
        """Command and gravity resampling on their intervals (live envs only)."""
        s = self.settings
        command_period = max(1, round(s.commands.resample_interval_s / self.control_dt))
        gravity_period = max(1, round(s.randomization.gravity_resample_interval_s / self.control_dt))
        live = ~terminated
        if s.command is None:
            for i in np.flatnonzero(live & (self.episode_step % command_period == 0)):
                self.command[i] = cmd.sample_command(self.rngs[i], s.commands, self.command_velocity_scale[i])
        if s.randomization.enabled:
            for i in np.flatnonzero(live & (self.episode_step % gravity_period == 0)):
                offset = dr.sample_gravity_offset(self.rngs[i], self.randomization(i))
                self.domain[i] = dr.DomainParams(**{**self.domain[i].__dict__, "gravity_offset": offset})
                dr.apply_gravity(self.models[i], self.domain[i].gravity_offset)
                self.model_changed[i] = True
                self.domain_vectors[i] = self.domain[i].vector()

    # observations -------------------------------------------------------------------------------

    def actor_observation(self, state: RobotState, envs: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Actor observation of the envs ``envs``, whose ``state`` is given: their current frame (:meth:`actor_frame`)
        and, with ``obs_history`` H > 1, the H - 1 frames before it, newest first (an episode's first observation
        repeats its frame H times). Each call is one control step: it shifts the history."""
        frame = self.actor_frame(state, envs)
        if self.settings.obs_history == 1:
            return frame
        index = np.arange(self.n_envs)[envs]
        frames = self.actor_frames[index]
        frames[:, 1:] = frames[:, :-1].copy()
        frames[:, 0] = frame
        starts = self.history_starts[index]
        frames[starts] = frame[starts, None, :]
        self.actor_frames[index], self.history_starts[index] = frames, False
        return frames.reshape(len(index), -1)

    def actor_frame(self, state: RobotState, envs: np.ndarray | slice = slice(None)) -> np.ndarray:
        """One frame of the actor observation (44 to 49 float32 per env) of the envs ``envs``, whose ``state`` is
        given. The layout is documented in :class:`go2_biped_env.Go2BipedEnv`.
        """
        s = self.settings
        joint_pos, joint_vel = state.joint_pos, state.joint_vel
        gravity = state.projected_gravity
        gyro = state.ang_vel if s.imu_gyro else None
        noise = s.noise
        if noise.enabled:
            size = 30 if s.imu_gyro else 27
            draws = np.stack([rng.uniform(-1.0, 1.0, size=size) for rng in np.asarray(self.rngs, dtype=object)[envs]])
            joint_pos = joint_pos + noise.joint_pos * draws[:, :12]
            joint_vel = joint_vel + noise.joint_vel * draws[:, 12:24]
            gravity = gravity + noise.gravity * draws[:, 24:27]
            if gyro is not None:
                gyro = gyro + noise.ang_vel * draws[:, 27:30]
        gait_phase = self.gait_phase[envs] if s.gait_clock else None
        return assemble_actor_observation(
            joint_pos, joint_vel, gravity, self.command[envs], self.action[envs], gait_phase, gyro
        )

    def privileged_observation(self, state: RobotState, envs: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Privileged observation (29 float32 per env) of the envs ``envs`` (:func:`assemble_privileged_observation`)."""
        return assemble_privileged_observation(
            self.domain_vectors[envs], state, self.push_force[envs], self.applied_forearm_force(envs)
        )
