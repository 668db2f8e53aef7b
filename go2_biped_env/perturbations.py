"""External forces: random and scheduled pushes on the base, and a constant force on each forearm.

Push timing is a function of the episode step, so it vectorizes over envs; only the draw of a
push's magnitude and direction, at its first step, uses the env's generator.
"""

from __future__ import annotations

import numpy as np

from go2_biped_env.config import PerturbationConfig


def push_window(config: PerturbationConfig, control_dt: float) -> tuple[int, int]:
    """(period, duration) of the active push protocol (the Fig. 7 schedule when set), in control steps."""
    scheduled = len(config.scheduled_push_forces) > 0
    period_s = config.scheduled_push_period_s if scheduled else config.push_interval_s
    duration_s = config.scheduled_push_duration_s if scheduled else config.push_duration_s
    return max(1, round(period_s / control_dt)), max(1, round(duration_s / control_dt))


def push_starts(step: np.ndarray, period: int) -> np.ndarray:
    """Envs (bool, N) whose push begins at this episode step; the first comes one period in."""
    return (step > 0) & (step % period == 0)


def push_active(step: np.ndarray, period: int, duration: int) -> np.ndarray:
    """Envs (bool, N) with a push applied at this episode step."""
    return (step >= period) & (step % period < duration)


def sample_push(rng: np.random.Generator, config: PerturbationConfig, push_index: int) -> np.ndarray:
    """World-frame horizontal force (3,) of the push number ``push_index`` (0-based)."""
    if config.scheduled_push_forces:
        magnitude = config.scheduled_push_forces[min(push_index, len(config.scheduled_push_forces) - 1)]
    else:
        magnitude = rng.uniform(0.0, config.push_force_max)
    angle = rng.uniform(-np.pi, np.pi)
    return magnitude * np.array([np.cos(angle), np.sin(angle), 0.0])
