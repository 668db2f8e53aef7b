"""Quantile losses and the optional DPPO settings."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_dppo import DPPO, CVaRRiskMeasure
from sb3_dppo.common.utils import coefficient_of_variation, quantile_midpoints, quantile_regression_loss


def pairwise_loss(current: th.Tensor, target: th.Tensor, kappa: float | None) -> th.Tensor:
    """Direct definition: sum_i mean_j |tau_i - 1{u_ij < 0}| rho(u_ij), u_ij = target_j - current_i."""
    u = target.unsqueeze(-2) - current.unsqueeze(-1)
    if kappa is None:
        rho = u.abs()
    else:
        rho = th.where(u.abs() <= kappa, 0.5 * u**2, kappa * (u.abs() - 0.5 * kappa)) / kappa
    weight = th.abs(quantile_midpoints(current.shape[-1]).view(1, -1, 1) - (u < 0).float())
    return (weight * rho).sum(dim=-2).mean()


@pytest.mark.parametrize("kappa", [None, 0.5, 2.0])
def test_quantile_losses_match_definition(kappa):
    generator = th.Generator().manual_seed(0)
    current = (3 * th.randn(32, 16, generator=generator)).requires_grad_()
    target = 3 * th.randn(32, 24, generator=generator)
    loss = quantile_regression_loss(current, target, kappa)
    expected = pairwise_loss(current, target, kappa)
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    th.testing.assert_close(th.autograd.grad(loss, current)[0], th.autograd.grad(expected, current)[0])


def test_l1_loss_of_sorted_targets_skips_the_sort_and_is_unchanged():
    generator = th.Generator().manual_seed(2)
    current = (3 * th.randn(32, 16, generator=generator)).requires_grad_()
    target = 3 * th.randn(32, 24, generator=generator)
    loss = quantile_regression_loss(current, target)
    presorted = quantile_regression_loss(current, target.sort(dim=-1).values, targets_sorted=True)
    assert presorted.item() == pytest.approx(loss.item(), rel=1e-6)
    th.testing.assert_close(th.autograd.grad(presorted, current)[0], th.autograd.grad(loss, current)[0])
    # unsorted targets, declared sorted, give another loss: the flag does skip the sort
    assert quantile_regression_loss(current, target, targets_sorted=True).item() != pytest.approx(loss.item(), rel=1e-3)


def test_l1_loss_is_small_kappa_limit_of_huber():
    generator = th.Generator().manual_seed(1)
    current, target = th.randn(8, 16, generator=generator), th.randn(8, 16, generator=generator)
    l1_loss = quantile_regression_loss(current, target)
    assert quantile_regression_loss(current, target, huber_kappa=1e-4).item() == pytest.approx(l1_loss.item(), abs=1e-3)


def test_l1_loss_minimised_by_true_quantiles():
    # Targets 0..99: the loss is smallest at the empirical midpoint quantiles
    target = th.arange(100, dtype=th.float32).expand(1, 100)
    best = th.quantile(target[0], quantile_midpoints(4)).unsqueeze(0)
    for shift in (-2.0, 2.0):
        assert quantile_regression_loss(best, target) < quantile_regression_loss(best + shift, target)


def test_coefficient_of_variation():
    quantiles = th.tensor([[8.0, 12.0], [-12.0, -8.0], [-1.0, 1.0]])
    th.testing.assert_close(coefficient_of_variation(quantiles, mu_floor=0.5), th.tensor([0.2, 0.2, 2.0]))


@pytest.mark.parametrize(
    "env_id, kwargs",
    [
        ("CartPole-v1", dict(quantile_loss="huber", huber_kappa=2.0)),
        ("CartPole-v1", dict(target_mode="sr_lambda", clip_range_vf=0.5, target_kl=0.01)),
        ("Pendulum-v1", dict(risk_measure=CVaRRiskMeasure(), alpha=0.5, normalize_advantage=False)),
        ("Pendulum-v1", dict(risk_measure="power", alpha=-1.0, use_sde=True)),
    ],
)
def test_options_train(env_id, kwargs):
    model = DPPO(
        "MlpPolicy",
        make_vec_env(env_id, n_envs=2, seed=0),
        n_steps=32,
        batch_size=32,
        n_epochs=2,
        n_quantiles=16,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
        **kwargs,
    )
    model.learn(256)
    logged = model.logger.name_to_value
    for key in ("quantile_loss", "value_mean", "value_distorted", "quantile_spread", "explained_variance", "approx_kl"):
        assert np.isfinite(logged[f"train/{key}"])
    # The distorted values of the rollout use the measure's weights
    expected_values = np.sort(model.rollout_buffer.quantiles, axis=-1) @ model.policy.risk_weights.numpy()
    np.testing.assert_allclose(model.rollout_buffer.values.flatten(), expected_values, rtol=1e-5, atol=1e-5)


def test_load_accepts_a_risk_measure_name(tmp_path):
    model = DPPO("MlpPolicy", "CartPole-v1", n_steps=8, batch_size=8, policy_kwargs=dict(net_arch=[8]))
    model.save(tmp_path / "m")
    loaded = DPPO.load(tmp_path / "m", risk_measure="cvar", alpha=0.5)
    assert isinstance(loaded.risk_measure, CVaRRiskMeasure) and loaded.alpha == 0.5


def test_bad_risk_parameter_fails_at_construction():
    with pytest.raises(ValueError, match="eta"):
        DPPO("MlpPolicy", "CartPole-v1", risk_measure="cvar", alpha=0.0)


def test_risk_adaptive_callback_needs_wang():
    from sb3_dppo import RiskAdaptiveCallback

    model = DPPO(
        "MlpPolicy", "CartPole-v1", risk_measure="cvar", alpha=0.5, n_steps=8, batch_size=8, policy_kwargs=dict(net_arch=[8])
    )
    with pytest.raises(TypeError, match="Wang"):
        model.learn(8, callback=RiskAdaptiveCallback())
