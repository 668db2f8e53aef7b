"""sb3_dppo.common.sensitivity and scripts/risk_sensitivity.py: how far a risk parameter moves the advantages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecNormalize

from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo import DPPO, WangRiskMeasure
from sb3_dppo.common.checkpoints import save_model_files, save_statistics
from sb3_dppo.common.sensitivity import advantage_sensitivity, gae

ROOT = Path(__file__).resolve().parent.parent


def test_gae_is_sb3s_recursion_with_episode_starts_and_a_last_done() -> None:
    rng = np.random.default_rng(0)
    steps, n_envs, gamma, lam = 7, 3, 0.9, 0.8
    values, rewards = rng.normal(size=(steps + 1, n_envs)), rng.normal(size=(steps, n_envs))
    starts = (rng.random((steps + 1, n_envs)) < 0.3).astype(np.float32)  # the state of step t began an episode
    expected, running = np.zeros((steps, n_envs)), np.zeros(n_envs)
    for t in reversed(range(steps)):
        alive = 1.0 - starts[t + 1]
        running = rewards[t] + gamma * values[t + 1] * alive - values[t] + gamma * lam * alive * running
        expected[t] = running
    np.testing.assert_allclose(gae(values, rewards, starts[:-1], starts[-1], gamma, lam), expected, rtol=1e-5, atol=1e-6)


def test_one_shape_everywhere_shifts_every_value_alike_and_the_same_alpha_changes_nothing() -> None:
    rng = np.random.default_rng(1)
    steps, n_envs, n = 30, 4, 16
    shape = np.sort(rng.normal(size=n))
    means = rng.normal(size=(steps + 1, n_envs, 1))
    quantiles = means + shape  # every state the same distribution, shifted
    rewards, starts = rng.normal(size=(steps, n_envs)), np.zeros((steps, n_envs))
    starts[10, 1] = 1.0
    wang = WangRiskMeasure()
    result = advantage_sensitivity(quantiles, rewards, starts, np.zeros(n_envs), wang, -0.2)
    expected_shift = float(shape @ (wang.weights(n, -0.2).numpy() - wang.weights(n, 0.0).numpy()))
    assert expected_shift > 0.05  # risk-seeking: the upper quantiles weigh more
    assert result.value_shift_mean == pytest.approx(expected_shift, rel=1e-5) and result.value_shift_std < 1e-6
    same = advantage_sensitivity(quantiles, rewards, starts, np.zeros(n_envs), wang, 0.0)
    assert same.difference_std == 0.0 and same.correlation == pytest.approx(1.0) and same.sign_flips == 0.0
    assert np.isnan(same.spread_correlation)  # no difference to correlate
    with pytest.raises(ValueError, match=r"quantiles of shape \(30, 4, 16\) must be \(T \+ 1, n_envs, N\)"):
        advantage_sensitivity(quantiles[:-1], rewards, starts, np.zeros(n_envs), wang, -0.2)


def test_a_spread_that_varies_from_state_to_state_reaches_the_advantages() -> None:
    rng = np.random.default_rng(2)
    steps, n_envs, n = 40, 8, 16
    spreads = rng.uniform(0.1, 3.0, size=(steps + 1, n_envs, 1))
    quantiles = rng.normal(size=(steps + 1, n_envs, 1)) + spreads * np.linspace(-1.5, 1.5, n)
    rewards, starts = rng.normal(size=(steps, n_envs)), np.zeros((steps, n_envs))
    result = advantage_sensitivity(quantiles, rewards, starts, np.zeros(n_envs), WangRiskMeasure(), 0.75)
    assert result.value_shift_std > 0.1 and result.difference_std > 0.1
    assert result.sign_flips > 0.02 and result.spread_correlation > 0.5  # averse: a wide state's advantage rises


def test_the_script_reads_a_trained_model(tmp_path: Path, script_module) -> None:
    settings = {"task_version": 3, "privileged_obs": True}
    env = VecNormalize(make_go2_vec_env(2, seed=0, **settings), norm_reward=False)
    model = DPPO(
        "MultiInputPolicy", env, n_steps=8, batch_size=16, n_epochs=1, n_quantiles=8, seed=0, policy_kwargs=dict(net_arch=[16])
    ).learn(16)
    run = tmp_path / "run"
    (run / "Go2Biped-v0").mkdir(parents=True)
    (run / "Go2Biped-v0" / "config.yml").write_text("env_kwargs:\n  task_version: 3\n  privileged_obs: true\n")
    save_model_files(model, run / "Go2Biped-v0.zip")
    save_statistics(env, run / "Go2Biped-v0" / "vecnormalize.pkl")
    script = script_module("risk_sensitivity")
    results = script.main([str(run), "--n-envs", "4", "--steps", "20", "--alpha", "-0.2", "0.5"])
    assert [result.alpha for result in results] == [-0.2, 0.5]
    assert results[0].value_shift_mean > 0 > results[1].value_shift_mean and 0 < results[0].correlation < 1
    with pytest.raises(SystemExit):
        script.main([str(run), "--steps", "1000"])  # would need truncations bootstrapped
