"""Command sampling: c = [vx, vy, wyaw, z^c, f^c], uniform in the ranges of CommandConfig.

A curriculum may shrink the velocity ranges (vx, vy, wyaw) towards zero with ``velocity_scale``;
z^c and f^c keep their full ranges.
"""

from __future__ import annotations

import numpy as np

from go2_biped_env.config import CommandConfig

COMMAND_NAMES = ("lin_vel_x", "lin_vel_y", "ang_vel_yaw", "base_height", "step_frequency")
#: Defaults of z^c and f^c when a fixed command gives only (vx, vy, wyaw): the ranges' midpoints.
EVAL_BASE_HEIGHT, EVAL_STEP_FREQUENCY = 0.5, 2.5


def command_bounds(config: CommandConfig) -> np.ndarray:
    """(5, 2) array of the (min, max) of each command component."""
    return np.array([getattr(config, name) for name in COMMAND_NAMES], dtype=np.float64)


def sample_command(rng: np.random.Generator, config: CommandConfig, velocity_scale: float = 1.0) -> np.ndarray:
    """One command (5,), uniform in the configured ranges, the velocity bounds multiplied by ``velocity_scale``."""
    bounds = command_bounds(config)
    bounds[:3] *= velocity_scale
    return rng.uniform(bounds[:, 0], bounds[:, 1])


def check_velocity_scale(scale: float) -> float:
    """``scale`` as a float, or a ValueError that names it unless it lies in [0, 1]."""
    if not (np.ndim(scale) == 0 and 0.0 <= scale <= 1.0):
        raise ValueError(f"command velocity scale={scale!r} must be in [0, 1]")
    return float(scale)


def fixed_command(command: np.typing.ArrayLike) -> np.ndarray:
    """A fixed command from (vx, vy, wyaw) or the full 5-vector; checks its length and finiteness."""
    value = np.asarray(command, dtype=np.float64).ravel()
    if value.shape == (3,):
        value = np.concatenate([value, [EVAL_BASE_HEIGHT, EVAL_STEP_FREQUENCY]])
    if value.shape != (5,) or not np.all(np.isfinite(value)):
        raise ValueError(f"command={command!r} must be 3 (vx, vy, wyaw) or 5 (+ z^c, f^c) finite numbers")
    return value
