"""The policies that ship under models/ (DPPO_adaptive, what `make demo` shows, PPO, DPPO_neutral, DPPO_averse, the
DPPO_adaptive policies that shipped before, and the risk-conditioned DPPO) still work in today's environment.

A change to the observation layout, the action mapping or the model would break a shipped
policy silently; these tests run each from four legs, as the evaluation does, or, for DPPO_averse, which never learnt
to stand up from four legs, from the upright starts it learnt to hold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from go2_biped_env.evaluation import evaluation_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.run_folder import load_trained

MODELS = Path(__file__).resolve().parents[1] / "models"


def still_rollout(method: str, alpha: float | None = None, **start: float) -> tuple[np.ndarray, np.ndarray]:
    """A shipped policy at zero command for 6 s in 8 envs of its evaluation env (four-legged starts unless ``start``
    says otherwise), a risk-conditioned one at ``alpha``: whether each env is upright at each step, and whether each
    crashed."""
    trained = load_trained(MODELS / method)
    trained.alpha = alpha
    n_envs, n_steps = 8, 300  # 6 s; the stand-up takes about 1 s
    env_kwargs = {**evaluation_env_kwargs(trained.env_kwargs), **start}
    env = make_go2_vec_env(n_envs, seed=0, max_episode_steps=n_steps + 1, command=(0.0, 0.0, 0.0), **env_kwargs)
    obs = env.reset()
    upright = np.zeros((n_steps, n_envs), dtype=bool)
    crashed = np.zeros(n_envs, dtype=bool)
    for t in range(n_steps):
        obs, _, dones, infos = env.step(trained.act(obs))
        upright[t] = [info["is_upright"] for info in infos]
        crashed |= dones
    env.close()
    return upright, crashed


@pytest.mark.parametrize(
    "method, alpha, max_crashed, min_upright_last_second",
    [
        # seed 10 of issue 31 (since session 28), under the task's whole randomization, its stage 3's: 1 of the 8
        # crashes within the 6 s and stands up again (0.97 of the 6 s upright, the whole last second)
        ("dppo_adaptive", None, 0.375, 0.75),
        # seed 6 of issue 31 (shipped as models/dppo_adaptive in sessions 24-27), the same: 4 of the 8 crash within the
        # 6 s and stand up again (0.84 of the 6 s upright, 0.86 of the last second); the judge's 20 s success 0.59 at
        # 0 m/s
        ("dppo_adaptive_v3", None, 0.75, 0.75),
        # session 10's, shipped to session 23, under the narrowed randomization it trained in (1 of 8 crashed, 1.00 of
        # the last second upright)
        ("dppo_adaptive_v2", None, 0.25, 0.75),
        ("ppo", None, 0.5, 0.75),  # the task's whole randomization, its stage 3's: the judge's 20 s success 0.69 at 0 m/s
        # the same, where the judge's 20 s success is 0.47 at 0 m/s (seed 2, since session 21): 4 of the 8 crash within
        # the 6 s and stand up again (the whole last second upright, 0.91 of the 6 s)
        ("dppo_neutral", None, 0.75, 0.75),
        # issue 33's risk-conditioned seed 1 (since session 29), the whole randomization, at both ends of the alphas it
        # was evaluated at: 6 of the 8 crash within the 6 s at alpha -0.2 and 3 at 0.5, and stand up again (0.87 and
        # 0.88 of the 6 s upright, the whole last second)
        ("dppo_risk_conditioned", -0.2, 0.875, 0.75),
        ("dppo_risk_conditioned", 0.5, 0.625, 0.75),
    ],
)
def test_shipped_policy_stands_up_from_four_legs_and_stays_up(
    method: str, alpha: float | None, max_crashed: float, min_upright_last_second: float
) -> None:
    upright, crashed = still_rollout(method, alpha)
    assert not upright[0].any()  # it started on four legs
    assert upright[:100].any(axis=0).all()  # each stood up within 2 s (PPO in 0.15-0.3 s, DPPO_neutral in 0.2-0.7 s)
    # upright over the 6 s: DPPO_adaptive 0.97, seed 6 0.84, DPPO_neutral 0.91, the risk-conditioned 0.87-0.88, the
    # others 0.94-0.96
    assert upright.mean() >= 0.4
    assert crashed.mean() <= max_crashed
    assert upright[-50:].mean() >= min_upright_last_second


def test_shipped_dppo_averse_holds_its_upright_starts() -> None:
    """Seed 4 of issue 31, the one DPPO_averse to finish: it drops its trunk from four legs (the tables' 0 success),
    but from upright starts under the whole randomization 7 of the 8 stay up for the 6 s (0.99 upright; the one that
    crashes starts again on four legs and stays down)."""
    upright, crashed = still_rollout("dppo_averse", upright_start_fraction=1.0)
    assert upright[0].all()  # it started upright
    assert crashed.mean() <= 0.25
    assert upright.mean() >= 0.9
