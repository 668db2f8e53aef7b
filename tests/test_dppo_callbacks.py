"""RiskAdaptiveCallback follows eq. (8) of Zhang et al. (2025)."""

import math

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo import DPPO, RiskAdaptiveCallback

ALPHA_0, ALPHA_T = 0.1, -0.2


def eq8(t: float, total: float, cv: float) -> float:
    return (ALPHA_0 - ALPHA_T) * math.exp(-(t / total) / cv) + ALPHA_T


def make_model(env=None) -> DPPO:
    env = env or make_vec_env("CartPole-v1", n_envs=2, seed=0)
    model = DPPO("MlpPolicy", env, n_steps=4, batch_size=8, n_quantiles=2, policy_kwargs=dict(net_arch=[8]), seed=0)
    model.set_logger(configure(None, []))
    return model


def end_rollout(callback: RiskAdaptiveCallback, model: DPPO, quantiles, t: int, total: int) -> float:
    """Set the last rollout's quantiles (per state) and the step counters, then end the rollout."""
    model.rollout_buffer.quantiles = np.asarray(quantiles, dtype=np.float32).reshape(-1, 1, 2)
    model.num_timesteps, model._total_timesteps = t, total
    callback.on_rollout_end()
    return model.alpha


def test_alpha_follows_eq8():
    model = make_model()
    callback = RiskAdaptiveCallback(alpha_0=ALPHA_0, alpha_T=ALPHA_T)
    callback.init_callback(model)
    # States with (mu, sigma) = (10, 2) and (5, 2): CV = 0.2 and 0.4, batch mean 0.3
    quantiles = [[8.0, 12.0], [3.0, 7.0]]
    for t in (0, 250, 500, 1000):
        assert end_rollout(callback, model, quantiles, t, 1000) == pytest.approx(eq8(t, 1000, 0.3), rel=1e-6)
    assert model.logger.name_to_value["train/cv"] == pytest.approx(0.3)
    assert model.logger.name_to_value["train/alpha"] == pytest.approx(eq8(1000, 1000, 0.3), rel=1e-6)
    # A fixed total_timesteps overrides the one of learn()
    callback = RiskAdaptiveCallback(alpha_0=ALPHA_0, alpha_T=ALPHA_T, total_timesteps=4000)
    callback.init_callback(model)
    assert end_rollout(callback, model, quantiles, 1000, 1000) == pytest.approx(eq8(1000, 4000, 0.3), rel=1e-6)


def test_alpha_bounded_for_non_positive_means():
    model = make_model()
    callback = RiskAdaptiveCallback(alpha_0=ALPHA_0, alpha_T=ALPHA_T, mu_floor=0.5, cv_min=0.01, cv_max=100.0)
    callback.init_callback(model)
    # Negative mean: |mu| is used, CV = 2 / 10
    assert end_rollout(callback, model, [[-12.0, -8.0]], 500, 1000) == pytest.approx(eq8(500, 1000, 0.2), rel=1e-6)
    # Zero mean: |mu| is floored, CV = 1 / 0.5 = 2
    assert end_rollout(callback, model, [[-1.0, 1.0]], 500, 1000) == pytest.approx(eq8(500, 1000, 2.0), rel=1e-6)
    # Huge CV is clipped to cv_max, zero CV to cv_min
    end_rollout(callback, model, [[-1e3, 1e3]], 500, 1000)
    assert model.logger.name_to_value["train/cv_raw"] == pytest.approx(2000.0)
    assert model.logger.name_to_value["train/cv"] == pytest.approx(100.0)
    assert end_rollout(callback, model, [[3.0, 3.0]], 500, 1000) == pytest.approx(eq8(500, 1000, 0.01), abs=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(200):
        quantiles = rng.normal(0.0, 1.0, size=(3, 2)) * rng.choice([1e-3, 1.0, 1e3])
        t = int(rng.integers(0, 2000))
        assert ALPHA_T <= end_rollout(callback, model, quantiles, t, 1000) <= ALPHA_0


def test_cv_in_return_units_with_vec_normalize():
    env = VecNormalize(make_vec_env("CartPole-v1", n_envs=2, seed=0), norm_obs=False, norm_reward=True)
    model = make_model(env)
    env.ret_rms.var = np.array(4.0 - env.epsilon)  # reward scale 1 / 2
    # Normalized quantiles (8, 12) are (16, 24) returns: |mu| = 20 is above the floor, CV = 4 / 20 = 0.2
    callback = RiskAdaptiveCallback(alpha_0=ALPHA_0, alpha_T=ALPHA_T, mu_floor=15.0)
    callback.init_callback(model)
    end_rollout(callback, model, [[8.0, 12.0]], 500, 1000)
    assert model.logger.name_to_value["train/cv"] == pytest.approx(0.2)


def test_schedule_during_learning():
    model = make_model()
    model.alpha = 0.7  # reset to alpha_0 at the start of training

    class RecordAlpha(RiskAdaptiveCallback):
        def _on_training_start(self) -> None:
            super()._on_training_start()
            self.used_alphas: list[float] = []
            self.expected_alphas: list[float] = [ALPHA_0]

        def _on_rollout_start(self) -> None:
            self.used_alphas.append(self.model.alpha)

        def _on_rollout_end(self) -> None:
            super()._on_rollout_end()
            cv = self.logger.name_to_value["train/cv"]
            self.expected_alphas.append(eq8(self.model.num_timesteps, self.model._total_timesteps, cv))

    callback = RecordAlpha(alpha_0=ALPHA_0, alpha_T=ALPHA_T)
    model.learn(64, callback=callback)
    assert len(callback.used_alphas) == 8
    np.testing.assert_allclose(callback.used_alphas, callback.expected_alphas[:-1], rtol=1e-6)
    assert model.alpha == pytest.approx(callback.expected_alphas[-1], rel=1e-6)
    # The risk weights of each rollout follow alpha
    expected_weights = model.risk_measure.weights(2, callback.used_alphas[-1])
    th.testing.assert_close(model.policy.risk_weights, expected_weights)


@pytest.mark.parametrize("reduction, robust", [("median", True), ("ratio_of_means", True), ("mean", False)])
def test_one_state_near_mu_zero_does_not_set_the_default_cv(reduction: str, robust: bool):
    """A state just before a fall (predicted mean return near 0) among 99 ordinary ones: the default CV, and the
    pooled one, move by less than 10 %; the paper's literal mean of ratios is taken over by it."""
    model = make_model()
    rng = np.random.default_rng(0)
    sigmas = rng.uniform(1.0, 3.0, size=99)
    ordinary = np.stack([10.0 - sigmas, 10.0 + sigmas], axis=-1)  # mu = 10, CV 0.1-0.3
    before_a_fall = np.array([[-0.5 + 1e-3, 0.5 + 1e-3]])  # mu = 1e-3, CV 500
    callback = RiskAdaptiveCallback(alpha_0=ALPHA_0, alpha_T=ALPHA_T, cv_reduction=reduction)
    callback.init_callback(model)
    end_rollout(callback, model, ordinary, 500, 1000)
    calm = model.logger.name_to_value["train/cv_raw"]
    end_rollout(callback, model, np.concatenate([ordinary, before_a_fall]), 500, 1000)
    moved = model.logger.name_to_value["train/cv_raw"] / calm - 1.0
    assert 0.1 < calm < 0.3
    assert (abs(moved) < 0.1) == robust
    # the per-state CVs' statistics are logged whatever the reduction
    assert model.logger.name_to_value["train/cv_p99"] > 4.0 and model.logger.name_to_value["train/cv_mean"] > 4.0
    assert model.logger.name_to_value["train/cv_median"] < 0.3


def test_invalid_arguments():
    with pytest.raises(ValueError, match="cv_min"):
        RiskAdaptiveCallback(cv_min=0.0)
    with pytest.raises(ValueError, match="mu_floor"):
        RiskAdaptiveCallback(mu_floor=0.0)
    with pytest.raises(ValueError, match="'average'"):
        RiskAdaptiveCallback(cv_reduction="average")


def test_the_online_rule_is_eq8_at_the_end_of_training_for_one_state():
    from sb3_dppo.common.callbacks import OnlineRiskRule

    rule = OnlineRiskRule(alpha_0=ALPHA_0, alpha_T=ALPHA_T)
    two_point = np.array([1.0, 3.0])  # mu 2, sigma 1: CV 0.5
    alpha, cv = rule(two_point)
    assert cv == pytest.approx(0.5) and alpha == pytest.approx(0.3 * math.exp(-2.0) - 0.2)
    assert alpha == pytest.approx(eq8(1000, 1000, 0.5))
    assert rule(-two_point) == (alpha, cv)  # |mu|: a negative return as uncertain as a positive one
    assert rule(np.full(8, 5.0)) == (pytest.approx(ALPHA_T), 0.0)  # certain: CV 0 clipped to cv_min, alpha_T
    uncertain_alpha, uncertain_cv = rule(np.array([-1.0, 1.0]))  # mu 0 floored: CV 1e6, alpha_0
    assert uncertain_cv == pytest.approx(1e6) and uncertain_alpha == pytest.approx(ALPHA_0, abs=1e-6)


def test_the_online_rule_on_a_batch_gives_each_row_its_own_alpha():
    from sb3_dppo.common.callbacks import OnlineRiskRule

    rule = OnlineRiskRule(alpha_0=ALPHA_0, alpha_T=ALPHA_T)
    rows = np.array([[1.0, 3.0], [-1.0, -3.0], [5.0, 5.0], [-1.0, 1.0], [0.5, 4.5]])  # CV 0.5, 0.5, 0, mu 0, 0.8
    alphas, cvs = rule.batch(rows)
    assert alphas.shape == cvs.shape == (5,)
    np.testing.assert_allclose(cvs[[0, 1, 2, 4]], [0.5, 0.5, 0.0, 0.8])
    np.testing.assert_allclose(alphas, [eq8(1000, 1000, cv) for cv in (0.5, 0.5, 1e-6, 1e6, 0.8)], atol=1e-9)
    assert [rule(row) for row in rows] == [pytest.approx((a, c)) for a, c in zip(alphas, cvs, strict=True)]
