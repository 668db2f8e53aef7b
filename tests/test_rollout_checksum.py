"""Pinned rollouts: sums recorded before the issue-16 refactor, so that moving code provably changed nothing.

If a deliberate change of the task (a new task version's defaults, a reward) moves these numbers, record them
anew in the same commit and say why; a refactor must leave them as they are.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from go2_biped_env.evaluation import evaluation_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.run_folder import load_trained

#: The policy shipped before session 10 (task version 1), kept as the fixture of a model that evaluates as trained.
TASK_V1_MODEL = Path(__file__).resolve().parents[1] / "models" / "dppo_adaptive_v1"


def _rollout(
    n_envs: int, n_steps: int, act: Callable[[int, Any], np.ndarray], **env_kwargs: Any
) -> tuple[float, float, float, float, int]:
    """Sums over a rollout: rewards, observations, |observations|, actions, and the number of dones."""
    env = make_go2_vec_env(n_envs, seed=11, **env_kwargs)
    obs = env.reset()
    rewards = obs_sum = obs_abs = actions = 0.0
    dones = 0
    for t in range(n_steps):
        action = act(t, obs)
        actions += float(np.sum(action, dtype=np.float64))
        obs, reward, done, _ = env.step(action)
        rewards += float(np.sum(reward, dtype=np.float64))
        dones += int(done.sum())
        for value in obs.values() if isinstance(obs, dict) else [obs]:
            obs_sum += float(np.sum(value, dtype=np.float64))
            obs_abs += float(np.sum(np.abs(value), dtype=np.float64))
    env.close()
    return rewards, obs_sum, obs_abs, actions, dones


@pytest.mark.parametrize(
    ("task_version", "expected"),
    [
        (2, (0.11775697066870522, 3174.0489003349358, 16035.165272669765, 17)),  # recorded before the refactor
        # recorded when version 3 ended episodes on a front leg after standing: one more done, and other episodes
        (3, (0.16166384640444573, 3395.5041129285437, 16186.385819900044, 18)),
    ],
)
def test_training_env_rollout_is_unchanged(task_version: int, expected: tuple[float, float, float, int]) -> None:
    """4 batched envs, 120 steps of fixed random actions, sensor noise, privileged obs, half the envs upright."""
    actions = np.random.default_rng(5).uniform(-1.0, 1.0, (120, 4, 12))
    rewards, obs_sum, obs_abs, _, dones = _rollout(
        4,
        120,
        lambda t, obs: actions[t],
        task_version=task_version,
        privileged_obs=True,
        noise={"enabled": True},
        upright_start_fraction=0.5,
    )
    assert dones == expected[3]
    assert (rewards, obs_sum, obs_abs) == pytest.approx(expected[:3], rel=1e-9)


def test_task_v1_policy_rollout_in_the_evaluation_env_is_unchanged() -> None:
    """The first shipped model, loaded from its run folder (task version 1, its statistics), in the evaluation env."""
    trained = load_trained(TASK_V1_MODEL)
    env_kwargs = evaluation_env_kwargs(trained.env_kwargs)
    assert env_kwargs == {
        "privileged_obs": True,
        "task_version": 1,
        "upright_start_fraction": 0.0,
        "perturbations": {"push_force_max": 0.0},
    }
    rewards, obs_sum, obs_abs, actions, dones = _rollout(
        2, 60, lambda t, obs: trained.act(obs), command=(0.5, 0.0, 0.0), **env_kwargs
    )
    assert dones == 2
    # rel 1e-6: torch's matmuls may round apart on another CPU; here they are exact
    assert rewards == pytest.approx(0.3160451817102512, rel=1e-6)
    assert obs_sum == pytest.approx(1364.9706148394762, rel=1e-6)
    assert obs_abs == pytest.approx(3847.777621903646, rel=1e-6)
    assert actions == pytest.approx(193.72919264994562, rel=1e-6)
