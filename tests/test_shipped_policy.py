"""The policies that ship under models/ (DPPO_adaptive, what `make demo` shows, and PPO) still work in today's
environment.

A change to the observation layout, the action mapping or the model would break a shipped
policy silently; this test runs each from four legs, as the evaluation does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from go2_biped_env.evaluation import evaluation_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.run_folder import load_trained

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize(
    "method, max_crashed",
    [
        ("dppo_adaptive", 0.25),  # under the narrowed randomization it trained in
        ("ppo", 0.5),  # under the task's whole randomization, its stage 3's: 20 s success 0.69 at 0 m/s (the judge)
    ],
)
def test_shipped_policy_stands_up_from_four_legs_and_stays_up(method: str, max_crashed: float) -> None:
    trained = load_trained(MODELS / method)
    n_envs, n_steps = 8, 300  # 6 s; the stand-up takes about 1 s
    env_kwargs = evaluation_env_kwargs(trained.env_kwargs)
    env = make_go2_vec_env(n_envs, seed=0, max_episode_steps=n_steps + 1, command=(0.0, 0.0, 0.0), **env_kwargs)
    obs = env.reset()
    upright = np.zeros((n_steps, n_envs), dtype=bool)
    crashed = np.zeros(n_envs, dtype=bool)
    for t in range(n_steps):
        obs, _, dones, infos = env.step(trained.act(obs))
        upright[t] = [info["is_upright"] for info in infos]
        crashed |= dones
    env.close()
    assert not upright[0].any()  # it started on four legs
    assert crashed.mean() <= max_crashed
    assert upright[-50:].mean() >= 0.75  # upright over the last second
