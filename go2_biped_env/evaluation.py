"""The paper's evaluation protocol (section V-B), for any policy: success rate and tracking RMSE.

For each target velocity, ``n_envs`` envs run one episode of ``n_steps`` steps with the fixed
command (vx, 0, 0). An episode succeeds when it does not terminate early (a crash).
x_RMSE and y_RMSE are taken over all envs and all *live* steps: every step from the first
action up to and including the step that ends the episode, so a crash still counts the error
it made while falling and no step after it counts. Errors are those of the base velocity in the
heading frame against the command; the stand-up phase is part of the episode and counts too.

Also the presets that every evaluation shares: the settings of a trained run's env
(:func:`trained_env_kwargs`), the evaluation env (:func:`evaluation_env_kwargs`), and the paper's
Tables II-IV (:func:`paper_tables`, from ``paper_tables.json`` beside this file).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from importlib.resources import files
from typing import Any

import numpy as np

#: Paper section V-B: in-distribution and out-of-distribution target velocities [m/s].
IN_DISTRIBUTION_VX = (-0.8, -0.5, -0.2, 0.0, 0.2, 0.5, 0.8)
OUT_OF_DISTRIBUTION_VX = (-1.0, 1.0)
#: Table IV: 10 N downward on each forearm (front calf), at vx = 1 m/s.
FOREARM_TEST_FORCE = (0.0, 0.0, -10.0)
FOREARM_TEST_VX = 1.0

#: The task version of a run that recorded none: runs from before versions existed trained on version 1.
UNRECORDED_TASK_VERSION = 1
#: Settings of the batched env's physics, not of the task (``Go2BipedVecEnv``'s ``backend``, ``device`` and
#: ``n_threads``): a run trained on the GPU backend evaluates, films and deploys on the C backend like any other.
PHYSICS_BACKEND_KEYS = ("backend", "device", "n_threads")
#: No pushes on the base. It replaces the recorded perturbations whole: no forearm force, no balance assist either.
NO_PUSHES: dict[str, Any] = {"perturbations": {"push_force_max": 0.0}}
#: Every episode starts on four legs, whatever start curriculum the training used.
FOUR_LEGGED_START: dict[str, Any] = {"upright_start_fraction": 0.0}
#: The evaluation env: the training env's settings (randomization included) without pushes, started on four legs.
EVALUATION_OVERRIDES: dict[str, Any] = {**NO_PUSHES, **FOUR_LEGGED_START}

Policy = Callable[[Any], np.ndarray]
Cell = tuple[float, float] | float


def trained_env_kwargs(recorded: Mapping[str, Any] | None) -> dict[str, Any]:
    """The env settings a run trained on, from the ``env_kwargs`` it recorded (its ``config.yml``): a run without a
    ``task_version`` trained on :data:`UNRECORDED_TASK_VERSION` (see :data:`go2_biped_env.core.TASK_REVISIONS`).
    The physics backend's settings (:data:`PHYSICS_BACKEND_KEYS`) are left out: they are not the task's."""
    settings = {"task_version": UNRECORDED_TASK_VERSION, **(recorded or {})}
    return {key: value for key, value in settings.items() if key not in PHYSICS_BACKEND_KEYS}


def evaluation_env_kwargs(recorded: Mapping[str, Any] | None, **overrides: Any) -> dict[str, Any]:
    """The evaluation env of a run: :func:`trained_env_kwargs` with :data:`EVALUATION_OVERRIDES`, then ``overrides``
    (e.g. ``command=``, or a ``perturbations`` dict, which replaces the preset's whole)."""
    return {**trained_env_kwargs(recorded), **EVALUATION_OVERRIDES, **overrides}


def paper_tables() -> dict[str, dict[str, tuple[Cell, ...]]]:
    """The paper's Tables II-IV by method and table (``"II"``, ``"III"``, ``"IV"``): a cell is (mean, std) over the
    paper's seeds, or a bare float for Table IV's relative success-rate drop in %."""
    data = json.loads(files("go2_biped_env").joinpath("paper_tables.json").read_text())
    return {
        method: {
            table: tuple(tuple(cell) if isinstance(cell, list) else float(cell) for cell in row)
            for table, row in tables.items()
        }
        for method, tables in data["methods"].items()
    }


@dataclass(frozen=True)
class TrackingResult:
    """Metrics of one target velocity."""

    target_vx: float
    success_rate: float
    x_rmse: float
    y_rmse: float
    n_envs: int
    n_steps: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def tracking_metrics(errors: np.ndarray, terminated: np.ndarray, target_vx: float) -> TrackingResult:
    """Metrics from per-step tracking errors (T, N, 2) and termination flags (T, N) of one episode per env.

    Live steps are those up to and including each env's first termination.
    """
    errors, terminated = np.asarray(errors, dtype=np.float64), np.asarray(terminated, dtype=bool)
    if errors.ndim != 3 or errors.shape[2] != 2 or terminated.shape != errors.shape[:2]:
        raise ValueError(f"errors must be (T, N, 2) and terminated (T, N); got {errors.shape} and {terminated.shape}")
    ended_before = np.cumsum(terminated, axis=0) - terminated  # terminations strictly before step t
    live = ended_before == 0
    n_live = live.sum()
    x_rmse, y_rmse = (np.sqrt(np.sum(np.where(live, errors[:, :, k], 0.0) ** 2) / n_live) for k in (0, 1))
    return TrackingResult(
        target_vx=float(target_vx),
        success_rate=float(1.0 - terminated.any(axis=0).mean()),
        x_rmse=float(x_rmse),
        y_rmse=float(y_rmse),
        n_envs=errors.shape[1],
        n_steps=errors.shape[0],
    )


def run_protocol(
    policy: Policy,
    make_vec_env: Callable[..., Any],
    target_vx: float,
    n_envs: int = 64,
    n_steps: int = 1000,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    **env_kwargs: Any,
) -> TrackingResult:
    """One target velocity: ``n_envs`` episodes of ``n_steps`` under the fixed command (vx, 0, 0).

    ``make_vec_env(n_envs, seed=..., max_episode_steps=..., command=..., **env_kwargs)`` builds the
    batched env (:func:`go2_biped_env.vec_env.make_go2_vec_env`); ``policy`` maps a batch of
    observations to a batch of actions. Envs that end early are reset by the VecEnv and ignored.
    """
    env = make_vec_env(n_envs, seed=seed, max_episode_steps=n_steps, command=(target_vx, 0.0, 0.0), **env_kwargs)
    try:
        obs = env.reset()
        errors = np.zeros((n_steps, n_envs, 2))
        terminated = np.zeros((n_steps, n_envs), dtype=bool)
        for t in range(n_steps):
            obs, _, dones, infos = env.step(policy(obs))
            errors[t] = [info["tracking_error"] for info in infos]
            terminated[t] = dones & ~np.array([info.get("TimeLimit.truncated", False) for info in infos])
            if progress is not None:
                progress(1)
    finally:
        env.close()
    return tracking_metrics(errors, terminated, target_vx)


def success_rate_drop(forced: float, free: float) -> float | None:
    """Table IV's relative drop in %: the success rate under the forearm force against the one at the same speed
    without it. None where there is no success without the force to drop from."""
    return 100.0 * (1.0 - forced / free) if free > 0 else None


def mean_std(results: Iterable[TrackingResult]) -> dict[str, tuple[float, float]]:
    """Mean and standard deviation of each metric over seeds or model files."""
    rows = list(results)
    return {
        key: (float(np.mean([getattr(r, key) for r in rows])), float(np.std([getattr(r, key) for r in rows])))
        for key in ("success_rate", "x_rmse", "y_rmse")
    }
