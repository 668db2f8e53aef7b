"""Configuration of Go2Biped-v0 as data: dataclasses with documented defaults.

Each dataclass can be passed to the environment as an instance or as a dict of overrides
(``randomization={"friction": (0.5, 1.5)}``), which is what YAML configs give. Unknown keys and
out-of-range values raise a ``ValueError`` that names them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

Range = tuple[float, float]
T = TypeVar("T")


def _check_range(owner: str, name: str, value: Range, low: float = -math.inf, high: float = math.inf) -> None:
    message = f"{owner}.{name}={value!r} must be a (min, max) pair with {low} <= min <= max <= {high}"
    try:
        if len(value) != 2 or not (low <= value[0] <= value[1] <= high):
            raise ValueError(message)
    except TypeError:  # a number, or something that does not compare with numbers
        raise ValueError(message) from None


def _check_vector(owner: str, name: str, value: Any, size: int | None = None) -> None:
    """``value`` is a sequence of numbers (of ``size`` of them, if given)."""
    try:
        numbers = [float(v) for v in value]
    except (TypeError, ValueError):
        numbers = None
    if numbers is None or (size is not None and len(numbers) != size):
        count = f"{size} numbers" if size is not None else "a sequence of numbers"
        raise ValueError(f"{owner}.{name}={value!r} must be {count}")


def merge(cls: type[T], value: T | Mapping[str, Any] | None) -> T:
    """An instance of dataclass ``cls`` from an instance, a dict of overrides, or None (defaults)."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if not isinstance(value, Mapping):
        raise TypeError(f"expected {cls.__name__} or a dict of its fields, got {value!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(value) - names)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; known: {sorted(names)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})


@dataclass(frozen=True)
class CommandConfig:
    """Ranges of the command c = [vx, vy, wyaw, z^c, f^c], sampled uniformly (paper IV-A, V).

    Velocities are in the heading frame (see :mod:`go2_biped_env.kinematics`). ``base_height``
    brackets the trunk-centre height of a hind-leg stance (about 0.5 m for the Go2);
    ``step_frequency`` is the rear-foot stepping frequency that the gait clock follows.
    """

    lin_vel_x: Range = (-0.8, 0.8)  # m/s, paper
    lin_vel_y: Range = (-0.4, 0.4)  # m/s, paper
    ang_vel_yaw: Range = (-1.0, 1.0)  # rad/s, paper
    base_height: Range = (0.45, 0.55)  # m, ours
    step_frequency: Range = (2.0, 3.0)  # Hz, ours (walk-these-ways samples 2-4 Hz for trotting)
    resample_interval_s: float = 10.0  # walk-these-ways

    def __post_init__(self) -> None:
        for name in ("lin_vel_x", "lin_vel_y", "ang_vel_yaw"):
            _check_range("CommandConfig", name, getattr(self, name))
        _check_range("CommandConfig", "base_height", self.base_height, 0.1, 1.0)
        _check_range("CommandConfig", "step_frequency", self.step_frequency, 0.0, 10.0)
        if self.resample_interval_s <= 0:
            raise ValueError(f"CommandConfig.resample_interval_s={self.resample_interval_s!r} must be > 0")


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo's solver and contact options (``mjOption``), written into the model when it compiles.

    The defaults are the ``"accurate"`` preset, the model's settings until now: an elliptic friction
    cone with ``impratio`` 100 (little slip), Newton at MuJoCo's default 100 iterations, Euler
    integration. :data:`PHYSICS_PRESETS` names the others; ``tests/test_physics.py`` bounds how far
    each strays from this one on what training relies on.
    """

    cone: str = "elliptic"  # "elliptic" | "pyramidal"
    impratio: float = 100.0  # frictional-to-normal constraint impedance ratio (elliptic cones)
    solver: str = "newton"  # "newton" | "cg" | "pgs"
    iterations: int = 100
    ls_iterations: int = 50
    integrator: str = "euler"  # "euler" | "implicitfast" | "implicit" | "rk4"

    def __post_init__(self) -> None:
        for name, choices in (("cone", CONES), ("solver", SOLVERS), ("integrator", INTEGRATORS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"PhysicsConfig.{name}={getattr(self, name)!r} must be one of {sorted(choices)}")
        if not self.impratio >= 1.0:
            raise ValueError(f"PhysicsConfig.impratio={self.impratio!r} must be >= 1")
        for name in ("iterations", "ls_iterations"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"PhysicsConfig.{name}={getattr(self, name)!r} must be an integer >= 1")


CONES = {"elliptic": 1, "pyramidal": 0}  # mjtCone
SOLVERS = {"pgs": 0, "cg": 1, "newton": 2}  # mjtSolver
INTEGRATORS = {"euler": 0, "rk4": 1, "implicit": 2, "implicitfast": 3}  # mjtIntegrator


#: The randomized ranges of :class:`RandomizationConfig`, each drawn uniformly per episode.
RANDOMIZED_RANGES = (
    "friction",
    "restitution",
    "added_base_mass",
    "com_shift",
    "motor_strength",
    "kp_factor",
    "kd_factor",
    "gravity_offset",
    "foot_softness",
)


@dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomization, sampled per episode and written into the env's own MjModel.

    Defaults are walk-these-ways' training ranges. The items it ships switched off (CoM shift
    +-0.15 m, Kp factor [0.8, 1.3], Kd factor [0.5, 1.5]) default to no change here.
    ``enabled=False`` switches all of it off in one place.

    ``foot_softness`` (ours, off by default) blends the feet's contact, per episode, from the robot model's own
    (0) to a soft foot (1): the solver impedance ``soft_foot_solimp`` and the contact margin ``soft_foot_margin``,
    which default to the official Go2 model's (MuJoCo Menagerie: ``solimp`` 0.015 1 0.022 and 1 mm, where our
    primitive model has MuJoCo's hard default, 0.9 0.95 0.001, and no margin). The blend is linear in each of the
    three ``solimp`` numbers and in the margin. It is not in the privileged observation, whose 12 domain entries
    keep the shape that trained critics read.

    ``curriculum_ranges`` names the ranges that a randomization curriculum (the envs' ``set_randomization_scale``,
    ``go2_biped_env.sb3.RandomizationCurriculum``) narrows about the nominal model; None narrows all of them. For
    example ``("gravity_offset", "added_base_mass")`` widens those two and keeps every other range at its full width.
    """

    enabled: bool = True
    friction: Range = (0.1, 3.0)  # sliding friction of every geom
    # wtw draws restitution in [0, 0.4]; MuJoCo's soft contacts have no restitution, and mapped to a damping ratio
    # below 1 it made still feet chatter (a foot off the floor in 22 % of the steps of a still stand). Off.
    restitution: Range = (0.0, 0.0)
    added_base_mass: Range = (-1.0, 3.0)  # kg
    com_shift: Range = (0.0, 0.0)  # m, per axis of the base CoM
    motor_strength: Range = (0.9, 1.1)  # factor on the PD torque
    kp_factor: Range = (1.0, 1.0)
    kd_factor: Range = (1.0, 1.0)
    gravity_offset: Range = (-1.0, 1.0)  # m/s^2 per axis
    gravity_resample_interval_s: float = 8.0
    foot_softness: Range = (0.0, 0.0)  # 0: the model's own foot contact, 1: the soft foot below
    soft_foot_solimp: tuple[float, float, float] = (0.015, 1.0, 0.022)  # dmin, dmax, width [m]: the official Go2's
    soft_foot_margin: float = 0.001  # m, the official Go2's
    curriculum_ranges: tuple[str, ...] | None = None  # the ranges a curriculum's scale narrows; None: all

    def __post_init__(self) -> None:
        if self.curriculum_ranges is not None:
            names = tuple(self.curriculum_ranges)
            unknown = sorted(set(names) - set(RANDOMIZED_RANGES))
            if unknown or not names:
                raise ValueError(
                    f"RandomizationConfig.curriculum_ranges={self.curriculum_ranges!r} must name some of "
                    f"{RANDOMIZED_RANGES}; unknown: {unknown}"
                )
            object.__setattr__(self, "curriculum_ranges", names)  # a YAML's list, as a tuple
        _check_range("RandomizationConfig", "friction", self.friction, 0.0)
        _check_range("RandomizationConfig", "foot_softness", self.foot_softness, 0.0, 1.0)
        _check_vector("RandomizationConfig", "soft_foot_solimp", self.soft_foot_solimp, 3)
        dmin, dmax, width = self.soft_foot_solimp
        if not (0.0 < dmin <= dmax <= 1.0 and width > 0.0):
            raise ValueError(
                f"RandomizationConfig.soft_foot_solimp={self.soft_foot_solimp!r} must be (dmin, dmax, width) "
                "with 0 < dmin <= dmax <= 1 and width > 0"
            )
        if not 0.0 <= self.soft_foot_margin < 0.1:
            raise ValueError(f"RandomizationConfig.soft_foot_margin={self.soft_foot_margin!r} must be in [0, 0.1) m")
        _check_range("RandomizationConfig", "restitution", self.restitution, 0.0, 0.99)
        _check_range("RandomizationConfig", "added_base_mass", self.added_base_mass, -5.0)
        _check_range("RandomizationConfig", "com_shift", self.com_shift, -0.3, 0.3)
        for name in ("motor_strength", "kp_factor", "kd_factor"):
            _check_range("RandomizationConfig", name, getattr(self, name), 0.0)
        _check_range("RandomizationConfig", "gravity_offset", self.gravity_offset, -9.0, 9.0)
        if self.gravity_resample_interval_s <= 0:
            raise ValueError(
                f"RandomizationConfig.gravity_resample_interval_s={self.gravity_resample_interval_s!r} must be > 0"
            )


@dataclass(frozen=True)
class PerturbationConfig:
    """External forces, applied through ``xfrc_applied`` (world frame, at the body CoM).

    - Random pushes on the base: every ``push_interval_s`` a horizontal force of uniform magnitude
      in [0, ``push_force_max``] N and uniform direction, held for ``push_duration_s``. The default
      impulse (up to 75 N x 0.2 s = 15 N s, i.e. about 1 m/s on the 15.2 kg robot) matches
      walk-these-ways' pushes of up to 1 m/s every 15 s. ``push_force_max=0`` disables them.
    - ``forearm_force``: a constant world-frame force on each front calf, at its centre of mass; the paper's
      robustness test (Table IV) uses (0, 0, -10). From the first step, or with ``forearm_force_after_standing``
      from the episode's first upright step on (the evaluation's reading of the paper: a load on the forearms of
      a robot walking on its hind legs).
    - ``scheduled_push_forces``: the paper's Fig. 7 protocol. The k-th push has magnitude
      ``scheduled_push_forces[min(k, len - 1)]`` N, random horizontal direction, and lasts
      ``scheduled_push_duration_s`` every ``scheduled_push_period_s``. Empty disables it; when set,
      it replaces the random pushes.
    - ``balance_assist``: a training aid, off by default. In the episodes that start upright, and while upright,
      a horizontal spring of this stiffness [N/m] (with damping 0.1 s x it) pulls the base over the midpoint of the
      rear feet, with at most ``balance_assist_max_force`` N. The four-legged starts never get it: when it acted on any upright
      robot, the four-legged starts of two runs stayed on four legs (RESULTS.md, session 8).
      At about 300 N/m (m g / h for the 15 kg robot at 0.5 m) it starts to hold the open-loop stance (1–3 s);
      1000 N/m capped at 50 N holds it for 10 s. :class:`go2_biped_env.sb3.BalanceAssistCurriculum`
      weakens it as the policy learns to balance; evaluation and deployment never apply it.
    """

    push_interval_s: float = 15.0
    push_duration_s: float = 0.2
    push_force_max: float = 75.0
    forearm_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    forearm_force_after_standing: bool = False
    scheduled_push_forces: tuple[float, ...] = ()
    scheduled_push_period_s: float = 2.0
    scheduled_push_duration_s: float = 0.5
    balance_assist: float = 0.0
    balance_assist_max_force: float = 50.0

    def __post_init__(self) -> None:
        check_balance_assist(self.balance_assist)
        if not self.balance_assist_max_force > 0:
            raise ValueError(f"PerturbationConfig.balance_assist_max_force={self.balance_assist_max_force!r} must be > 0")
        for name in ("push_interval_s", "push_duration_s", "scheduled_push_period_s", "scheduled_push_duration_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"PerturbationConfig.{name}={getattr(self, name)!r} must be > 0")
        if self.push_duration_s > self.push_interval_s or self.scheduled_push_duration_s > self.scheduled_push_period_s:
            raise ValueError("PerturbationConfig: a push must not last longer than its period")
        _check_vector("PerturbationConfig", "scheduled_push_forces", self.scheduled_push_forces)
        _check_vector("PerturbationConfig", "forearm_force", self.forearm_force, 3)
        if self.push_force_max < 0 or any(f < 0 for f in self.scheduled_push_forces):
            raise ValueError(
                f"PerturbationConfig: push forces must be >= 0, got {self.push_force_max!r}, {self.scheduled_push_forces!r}"
            )


def check_balance_assist(stiffness: float) -> float:
    """``stiffness`` [N/m] of the balance assist, validated (a finite number >= 0)."""
    if not (isinstance(stiffness, (int, float)) and 0.0 <= stiffness < float("inf")):
        raise ValueError(f"balance_assist={stiffness!r} must be a finite stiffness >= 0 [N/m]")
    return float(stiffness)


@dataclass(frozen=True)
class NoiseConfig:
    """Uniform sensor noise on the actor observation, in physical units (walk-these-ways' scales)."""

    enabled: bool = False
    joint_pos: float = 0.01  # rad
    joint_vel: float = 1.5  # rad/s
    gravity: float = 0.05
    ang_vel: float = 0.2  # rad/s, the IMU gyro (``imu_gyro``)

    def __post_init__(self) -> None:
        if min(self.joint_pos, self.joint_vel, self.gravity, self.ang_vel) < 0:
            raise ValueError(f"NoiseConfig scales must be >= 0, got {self}")


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights and shaping constants; see :mod:`go2_biped_env.rewards` for every term.

    ``scales`` maps term name to weight. Table I terms are written as in the paper, so Base Pitch
    ``-cos(p^c - p)`` takes a negative weight (its contribution ``|w| cos(p^c - p)`` peaks upright).
    Auxiliary terms, from walk-these-ways, return magnitudes and take negative weights.
    A weight of 0 removes a term (the paper's ablations: ``{"support_polygon": 0}``,
    ``{"upright_balance": 0}``).
    """

    scales: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_REWARD_SCALES))
    tracking_sigma: float = 0.25  # sigma of Linear Tracking and Upright Balance (walk-these-ways)
    tracking_sigma_yaw: float = 0.25  # sigma_yaw of Angular Tracking and Upright Balance
    # "divide": exp(-e^2 / sigma_yaw), walk-these-ways' kernel; "multiply": exp(-e^2 * sigma_yaw), Table I as printed,
    # under which turning at 0.8 rad/s scored only 2 % more than standing still.
    angular_tracking_kernel: str = "divide"
    negative_sigma: float = 0.02  # total = r+ * exp(r- / negative_sigma)
    scale_by_dt: bool = True  # walk-these-ways multiplies every weight by the control dt
    soft_joint_limit: float = 0.9  # fraction of the joint range past which joint_limits penalizes

    def __post_init__(self) -> None:
        unknown = sorted(set(self.scales) - set(DEFAULT_REWARD_SCALES))
        if unknown:
            raise ValueError(f"unknown reward term(s) {unknown}; known: {sorted(DEFAULT_REWARD_SCALES)}")
        object.__setattr__(self, "scales", {**DEFAULT_REWARD_SCALES, **self.scales})
        if self.scales["termination"] > 0:
            raise ValueError(f"reward scale termination={self.scales['termination']!r} must be <= 0: a crash costs")
        for name in ("tracking_sigma", "tracking_sigma_yaw", "negative_sigma"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RewardConfig.{name}={getattr(self, name)!r} must be > 0")
        if self.angular_tracking_kernel not in ("divide", "multiply"):
            raise ValueError(
                f"RewardConfig.angular_tracking_kernel={self.angular_tracking_kernel!r} must be 'divide' or 'multiply'"
            )
        if not 0 < self.soft_joint_limit <= 1:
            raise ValueError(f"RewardConfig.soft_joint_limit={self.soft_joint_limit!r} must be in (0, 1]")


#: Default weights. Table I terms (paper); auxiliary terms adapted from walk-these-ways (wtw).
DEFAULT_REWARD_SCALES: dict[str, float] = {
    # Table I
    # Table I's forms with weights that let each term be felt through exp(r- / 0.02): a 5 cm height error costs
    # 9.5 % of the step reward (0.25 % at weight 1), a 10 degree support lag at 0.5 m/s 10 % (0.8 % at weight 1).
    "base_height": 40.0,  # -(z - z^c)^2
    "base_pitch": -1.0,  # -cos(p^c - p), negative weight: see RewardConfig
    "upright_balance": 0.5,
    "linear_tracking": 3.0,  # 3x wtw's 1.0: our upright terms (pitch, balance) dilute r+, which in wtw is tracking only
    "angular_tracking": 1.0,  # 2x wtw's 0.5, same reason
    "support_polygon": 14.0,
    # auxiliary (wtw weights where wtw has the term)
    "front_feet_contact": -2.0,  # ours; -0.5 let a tripod (pitch 55 deg, one forearm down) beat standing
    "gait": 0.5,  # ours: rear feet follow the gait clock at f^c
    "action_rate": -0.01,  # wtw
    "action_smoothness": -0.1,  # wtw action_smoothness_2
    "torques": -1e-4,  # wtw
    "joint_vel": -1e-4,  # wtw dof_vel
    "joint_acc": -2.5e-7,  # wtw dof_acc
    "joint_limits": -10.0,  # wtw dof_pos_limits
    "collision": -5.0,  # wtw, thighs and calves
    "foot_slip": -0.04,  # wtw feet_slip
    # added after the combination, where wtw adds its termination term: a crash (not a time-out) adds this x dt
    "termination": 0.0,  # ours: 0 (the reward as it was) until issue 13's ablation sets it
}


#: Named physics settings; TaskSettings.physics takes a name, a PhysicsConfig or a dict of overrides of "accurate".
PHYSICS_PRESETS: dict[str, PhysicsConfig] = {
    "accurate": PhysicsConfig(),
    # the CPU training stack of anchors.md (pyramidal cone, few iterations, implicitfast), with Newton rather than
    # PGS, which MuJoCo Warp lacks
    "fast": PhysicsConfig(cone="pyramidal", impratio=1.0, iterations=10, ls_iterations=5, integrator="implicitfast"),
}


def physics_config(value: str | PhysicsConfig | Mapping[str, Any] | None) -> PhysicsConfig:
    """A PhysicsConfig from a preset name, an instance, a dict of overrides of ``"accurate"``, or None."""
    if isinstance(value, str):
        if value not in PHYSICS_PRESETS:
            raise ValueError(
                f"physics={value!r} must be one of the presets {sorted(PHYSICS_PRESETS)}, "
                "a PhysicsConfig or a dict of its fields"
            )
        return PHYSICS_PRESETS[value]
    return merge(PhysicsConfig, value)
