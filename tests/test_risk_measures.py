import pytest
import torch as th

from sb3_dppo import (
    RISK_MEASURES,
    CPWRiskMeasure,
    CVaRRiskMeasure,
    NeutralRiskMeasure,
    PowerRiskMeasure,
    WangRiskMeasure,
    distorted_expectation,
    get_risk_measure,
)
from sb3_dppo.common.utils import quantile_midpoints

N_QUANTILES = 64


def gaussian_quantiles(mu: float, sigma: float, n_quantiles: int = N_QUANTILES) -> th.Tensor:
    return mu + sigma * th.special.ndtri(quantile_midpoints(n_quantiles).double()).float()


@pytest.mark.parametrize(
    "measure, param",
    [
        (NeutralRiskMeasure(), 0.0),
        (WangRiskMeasure(), 0.7),
        (WangRiskMeasure(), -0.7),
        (CVaRRiskMeasure(), 0.3),
        (CPWRiskMeasure(), 0.71),
        (PowerRiskMeasure(), 1.5),
        (PowerRiskMeasure(), -1.5),
    ],
)
def test_weights_are_a_distribution(measure, param):
    weights = measure.weights(N_QUANTILES, param)
    assert weights.shape == (N_QUANTILES,)
    assert weights.dtype == th.float32
    assert th.all(weights >= 0)
    assert weights.sum().item() == pytest.approx(1.0, abs=1e-6)


def test_wang_zero_is_neutral():
    neutral = NeutralRiskMeasure().weights(N_QUANTILES)
    th.testing.assert_close(WangRiskMeasure().weights(N_QUANTILES, 0.0), neutral)
    th.testing.assert_close(neutral, th.full((N_QUANTILES,), 1 / N_QUANTILES))
    th.testing.assert_close(PowerRiskMeasure().weights(N_QUANTILES, 0.0), neutral)
    th.testing.assert_close(CPWRiskMeasure().weights(N_QUANTILES, 1.0), neutral)


@pytest.mark.parametrize("alpha", [-0.5, -0.2, 0.2, 0.5])
def test_wang_gaussian_distorted_mean(alpha):
    mu, sigma = 3.0, 2.0
    weights = WangRiskMeasure().weights(N_QUANTILES, alpha)
    value = distorted_expectation(gaussian_quantiles(mu, sigma), weights).item()
    assert abs(value - (mu - alpha * sigma)) <= 0.02 * sigma


def test_wang_sign_convention():
    weights = WangRiskMeasure().weights(N_QUANTILES, 0.5)
    # Risk-averse: decreasing weights, the lowest quantile weighs most
    assert th.all(th.diff(weights) < 0)
    assert th.all(th.diff(WangRiskMeasure().weights(N_QUANTILES, -0.5)) > 0)
    assert th.all(th.diff(PowerRiskMeasure().weights(N_QUANTILES, 1.0)) < 0)
    assert th.all(th.diff(PowerRiskMeasure().weights(N_QUANTILES, -1.0)) > 0)


def test_cvar_weights():
    weights = CVaRRiskMeasure().weights(N_QUANTILES, 0.25)
    th.testing.assert_close(weights[:16], th.full((16,), 1 / 16))
    th.testing.assert_close(weights[16:], th.zeros(N_QUANTILES - 16))
    # eta * N = 19.2: 19 full weights 1 / 19.2, a partial one 0.2 / 19.2, then zeros
    weights = CVaRRiskMeasure().weights(N_QUANTILES, 0.3)
    th.testing.assert_close(weights[:19], th.full((19,), 1 / 19.2))
    assert weights[19].item() == pytest.approx(0.2 / 19.2, abs=1e-6)
    th.testing.assert_close(weights[20:], th.zeros(N_QUANTILES - 20))
    # CVaR_eta is the mean of the lowest eta fraction of quantiles
    quantiles = th.arange(N_QUANTILES, dtype=th.float32)
    assert distorted_expectation(quantiles, CVaRRiskMeasure().weights(N_QUANTILES, 0.25)).item() == pytest.approx(7.5)


def test_cpw_weights_overweight_both_tails():
    weights = CPWRiskMeasure().weights(N_QUANTILES, 0.71)
    middle = weights[N_QUANTILES // 2]
    assert weights[0] > 2 * middle and weights[-1] > 2 * middle


def test_sorting_guards_crossing():
    quantiles = gaussian_quantiles(1.0, 1.0)
    shuffled = quantiles[th.randperm(N_QUANTILES, generator=th.Generator().manual_seed(0))]
    weights = CVaRRiskMeasure().weights(N_QUANTILES, 0.25)
    expected = quantiles[:16].mean()
    assert distorted_expectation(shuffled, weights).item() == pytest.approx(expected.item(), abs=1e-5)
    # Batched input, reversed (fully crossed) quantiles
    batch = th.stack([quantiles.flip(0), quantiles + 1.0])
    th.testing.assert_close(distorted_expectation(batch, weights), th.stack([expected, expected + 1.0]))


def test_get_risk_measure():
    assert isinstance(get_risk_measure("wang"), WangRiskMeasure)
    assert isinstance(get_risk_measure("CVaR"), CVaRRiskMeasure)
    measure = PowerRiskMeasure()
    assert get_risk_measure(measure) is measure
    assert set(RISK_MEASURES) == {"neutral", "wang", "cvar", "cpw", "power"}
    with pytest.raises(ValueError, match="'wangg'"):
        get_risk_measure("wangg")
    with pytest.raises(ValueError, match="42"):
        get_risk_measure(42)  # type: ignore[arg-type]


def test_invalid_parameters():
    with pytest.raises(ValueError, match="eta"):
        CVaRRiskMeasure().weights(N_QUANTILES, 0.0)
    with pytest.raises(ValueError, match="eta"):
        CPWRiskMeasure().weights(N_QUANTILES, 0.1)
