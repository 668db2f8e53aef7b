"""Domain randomization: per-episode physical parameters written into an env's own MjModel."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from go2_biped_env.config import RandomizationConfig
from go2_biped_env.robot import LEGS

GRAVITY = np.array([0.0, 0.0, -9.81])
#: The MjModel arrays that :func:`apply_domain` writes, besides ``opt.gravity``: what a physics backend with its own
#: copy of the models takes per env.
MODEL_FIELDS = (
    "geom_friction",
    "geom_solref",
    "geom_solimp",
    "geom_margin",
    "body_mass",
    "body_ipos",
    "actuator_gainprm",
    "actuator_biasprm",
)


@dataclass(frozen=True)
class NominalModel:
    """The model fields that randomization overwrites, as compiled."""

    geom_friction: np.ndarray
    geom_solref: np.ndarray
    geom_solimp: np.ndarray
    geom_margin: np.ndarray
    foot_geoms: np.ndarray
    base_mass: float
    base_ipos: np.ndarray
    gainprm: np.ndarray
    biasprm: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, base_body: int) -> NominalModel:
        return cls(
            model.geom_friction.copy(),
            model.geom_solref.copy(),
            model.geom_solimp.copy(),
            model.geom_margin.copy(),
            np.array([model.geom(leg).id for leg in LEGS]),  # the feet's collision geoms are named after their legs
            float(model.body_mass[base_body]),
            model.body_ipos[base_body].copy(),
            model.actuator_gainprm.copy(),
            model.actuator_biasprm.copy(),
        )


@dataclass(frozen=True)
class DomainParams:
    """One env's randomized parameters; :meth:`vector` is what the privileged observation reports."""

    friction: float = 1.0  # sliding friction of every geom (the model's nominal foot friction when not randomized)
    restitution: float = 0.0
    added_base_mass: float = 0.0
    com_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motor_strength: float = 1.0
    kp_factor: float = 1.0
    kd_factor: float = 1.0
    gravity_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    foot_solimp: tuple[float, float, float] | None = None  # the feet's (dmin, dmax, width); None: the model's own
    foot_margin: float | None = None  # m; None: the model's own

    def vector(self) -> np.ndarray:
        """(12,) friction, restitution, added mass, CoM shift (3), motor strength, Kp and Kd factors, gravity offset (3).

        The foot contact is not in it (see :class:`~go2_biped_env.config.RandomizationConfig`)."""
        return np.array(
            [
                self.friction,
                self.restitution,
                self.added_base_mass,
                *self.com_shift,
                self.motor_strength,
                self.kp_factor,
                self.kd_factor,
                *self.gravity_offset,
            ]
        )


#: Each randomized parameter's value of no change, about which :func:`scaled_ranges` narrows its range (friction's
#: is the model's own).
NO_CHANGE = {
    "restitution": 0.0,
    "added_base_mass": 0.0,
    "com_shift": 0.0,
    "motor_strength": 1.0,
    "kp_factor": 1.0,
    "kd_factor": 1.0,
    "gravity_offset": 0.0,
    "foot_softness": 0.0,
}


def check_randomization_scale(scale: float) -> float:
    """``scale`` of a randomization curriculum, validated: a number in [0, 1]."""
    if not (isinstance(scale, (int, float)) and 0.0 <= scale <= 1.0):
        raise ValueError(f"randomization scale={scale!r} must be in [0, 1]")
    return float(scale)


def scaled_ranges(config: RandomizationConfig, scale: float, nominal_friction: float) -> RandomizationConfig:
    """``config`` with every range of its ``curriculum_ranges`` (all by default) narrowed about its value of no change
    (:data:`NO_CHANGE`; friction about the model's nominal ``nominal_friction``) to ``scale`` of its width: the
    nominal model at 0, ``config`` itself at 1. The draws stay as many, so a curriculum over the scale keeps each
    env's random stream in step."""
    if scale == 1.0:
        return config

    def narrowed(name: str, center: float) -> tuple[float, float]:
        low, high = getattr(config, name)
        return center + scale * (low - center), center + scale * (high - center)

    centers = {**NO_CHANGE, "friction": nominal_friction}
    names = config.curriculum_ranges or tuple(centers)
    return dataclasses.replace(config, **{name: narrowed(name, centers[name]) for name in names})


def sample_gravity_offset(rng: np.random.Generator, config: RandomizationConfig) -> tuple[float, float, float]:
    return tuple(rng.uniform(*config.gravity_offset, size=3))


def sample_domain(rng: np.random.Generator, config: RandomizationConfig, nominal: NominalModel) -> DomainParams:
    """Uniform draws in the configured ranges; the nominal values when randomization is off.

    The foot softness is drawn last, so that the other parameters of an episode are those a configuration without
    it draws, and only from a range of nonzero width, so that such a configuration's random stream is unchanged."""
    if not config.enabled:
        return DomainParams(friction=float(nominal.geom_friction[0, 0]))
    u = rng.uniform
    params = DomainParams(
        friction=u(*config.friction),
        restitution=u(*config.restitution),
        added_base_mass=u(*config.added_base_mass),
        com_shift=tuple(u(*config.com_shift, size=3)),
        motor_strength=u(*config.motor_strength),
        kp_factor=u(*config.kp_factor),
        kd_factor=u(*config.kd_factor),
        gravity_offset=sample_gravity_offset(rng, config),
    )
    low, high = config.foot_softness
    if high == 0.0:
        return params
    softness = low if low == high else float(u(low, high))
    return dataclasses.replace(params, **soft_foot(nominal, config, softness))


def soft_foot(nominal: NominalModel, config: RandomizationConfig, softness: float) -> dict[str, Any]:
    """The feet's ``solimp`` (dmin, dmax, width) and margin at ``softness`` between the model's own (0) and
    ``config.soft_foot_solimp`` / ``soft_foot_margin`` (1), as :class:`DomainParams` fields."""
    own_solimp = nominal.geom_solimp[nominal.foot_geoms[0], :3]
    own_margin = float(nominal.geom_margin[nominal.foot_geoms[0]])
    solimp = (1.0 - softness) * own_solimp + softness * np.asarray(config.soft_foot_solimp)
    margin = (1.0 - softness) * own_margin + softness * config.soft_foot_margin
    return {"foot_solimp": tuple(float(v) for v in solimp), "foot_margin": float(margin)}


def damping_ratio(restitution: float) -> float:
    """Contact damping ratio whose bounce has this coefficient of restitution.

    A damped spring contact rebounds with ``e = exp(-pi zeta / sqrt(1 - zeta^2))``; inverted,
    ``zeta = -ln e / sqrt(pi^2 + ln^2 e)``. ``e = 0`` gives MuJoCo's default critical damping 1.
    """
    if restitution <= 0.0:
        return 1.0
    log_e = np.log(restitution)
    return float(-log_e / np.sqrt(np.pi**2 + log_e**2))


def apply_domain(model: mujoco.MjModel, nominal: NominalModel, params: DomainParams, base_body: int) -> None:
    """Writes ``params`` into ``model``: friction and contact damping of every geom, the feet's contact softness,
    base mass and CoM, PD gains scaled by motor strength and the Kp/Kd factors, and gravity."""
    model.geom_friction[:] = nominal.geom_friction
    model.geom_friction[:, 0] = params.friction
    model.geom_solref[:] = nominal.geom_solref
    model.geom_solref[:, 1] = damping_ratio(params.restitution)
    model.geom_solimp[:] = nominal.geom_solimp
    model.geom_margin[:] = nominal.geom_margin
    if params.foot_solimp is not None:
        model.geom_solimp[nominal.foot_geoms, :3] = params.foot_solimp
    if params.foot_margin is not None:
        model.geom_margin[nominal.foot_geoms] = params.foot_margin
    model.body_mass[base_body] = nominal.base_mass + params.added_base_mass
    model.body_ipos[base_body] = nominal.base_ipos + np.asarray(params.com_shift)
    kp_scale = params.motor_strength * params.kp_factor
    model.actuator_gainprm[:, 0] = nominal.gainprm[:, 0] * kp_scale
    model.actuator_biasprm[:, 1] = nominal.biasprm[:, 1] * kp_scale
    model.actuator_biasprm[:, 2] = nominal.biasprm[:, 2] * params.motor_strength * params.kd_factor
    apply_gravity(model, params.gravity_offset)


def randomized_copy(model: mujoco.MjModel, config: RandomizationConfig, rng: np.random.Generator) -> mujoco.MjModel:
    """A copy of the instrumented ``model`` with one domain drawn from ``config`` written into it."""
    base = model.body("base").id
    robot = copy.copy(model)
    nominal = NominalModel.of(model, base)
    apply_domain(robot, nominal, sample_domain(rng, config, nominal), base)
    return robot


def apply_gravity(model: mujoco.MjModel, offset: tuple[float, float, float]) -> None:
    """Gravity of ``model``: -9.81 m/s^2 along world z plus ``offset``."""
    model.opt.gravity[:] = GRAVITY + np.asarray(offset)
