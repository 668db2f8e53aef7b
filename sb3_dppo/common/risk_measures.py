"""
Distortion risk measures for quantile critics.

A distortion function ``g: [0, 1] -> [0, 1]`` (non-decreasing, ``g(0) = 0``, ``g(1) = 1``) turns the
``N`` quantiles ``theta_(1) <= ... <= theta_(N)`` of a return distribution into the distorted expectation

    rho_g(Z) = sum_i (g(tau_i) - g(tau_{i-1})) * theta_(i),    tau_i = i / N,

see eq. (6) of Zhang et al. (2025), https://arxiv.org/abs/2507.20382.
Every measure takes one scalar risk parameter at call time, so that it can be scheduled during training
(e.g. Wang's ``alpha`` by :class:`sb3_dppo.RiskAdaptiveCallback`).
"""

from abc import ABC, abstractmethod

import torch as th


class DistortionRiskMeasure(ABC):
    """Base class: subclasses define the distortion function ``g(tau; param)``."""

    @abstractmethod
    def distortion(self, taus: th.Tensor, param: float) -> th.Tensor:
        """
        :param taus: Cumulative probabilities in [0, 1] (float64).
        :param param: Risk parameter of the measure.
        :return: ``g(taus; param)``, same shape as ``taus``.
        """

    def weights(self, n_quantiles: int, param: float = 0.0) -> th.Tensor:
        """
        :param n_quantiles: Number ``N`` of quantiles predicted by the critic.
        :param param: Risk parameter of the measure.
        :return: Float32 weights ``w_i = g(i/N) - g((i-1)/N)``, shape ``(N,)``, summing to one.
        """
        taus = th.linspace(0.0, 1.0, n_quantiles + 1, dtype=th.float64)
        return th.diff(self.distortion(taus, param)).float()

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}()"


class NeutralRiskMeasure(DistortionRiskMeasure):
    """Risk-neutral expectation, ``g(tau) = tau`` (the parameter is ignored)."""

    def distortion(self, taus: th.Tensor, param: float) -> th.Tensor:
        return taus


class WangRiskMeasure(DistortionRiskMeasure):
    """
    Wang's transform ``g(tau) = Phi(Phi^-1(tau) + alpha)`` (Wang, 2000), eq. (5) of Zhang et al.

    ``alpha > 0`` is risk-averse (more weight on the lower quantiles), ``alpha < 0`` risk-seeking and
    ``alpha = 0`` neutral. For a Gaussian return ``N(mu, sigma^2)`` the distorted value is ``mu - alpha * sigma``.
    """

    def distortion(self, taus: th.Tensor, param: float) -> th.Tensor:
        return th.special.ndtr(th.special.ndtri(taus) + param)


class CVaRRiskMeasure(DistortionRiskMeasure):
    """
    Conditional value at risk, the mean of the worst ``eta`` fraction of returns: ``g(tau) = min(tau / eta, 1)``.

    ``eta`` in (0, 1]; ``eta = 1`` is neutral, smaller values are more risk-averse.
    """

    def distortion(self, taus: th.Tensor, param: float) -> th.Tensor:
        if not 0.0 < param <= 1.0:
            raise ValueError(f"CVaR needs eta in (0, 1], got {param}")
        return th.clamp(taus / param, max=1.0)


class CPWRiskMeasure(DistortionRiskMeasure):
    """
    Cumulative probability weighting of prospect theory (Tversky & Kahneman, 1992),
    ``g(tau) = tau^eta / (tau^eta + (1 - tau)^eta)^(1 / eta)``.

    ``eta = 1`` is neutral; ``eta < 1`` (0.71 in the original study) over-weights both tails.
    ``g`` is only monotone for ``eta >= 0.28``, smaller values raise a ``ValueError``.
    """

    def distortion(self, taus: th.Tensor, param: float) -> th.Tensor:
        if param < 0.28:
            raise ValueError(f"CPW needs eta >= 0.28 to be monotone, got {param}")
        powered = taus**param
        return powered / (powered + (1.0 - taus) ** param) ** (1.0 / param)


class PowerRiskMeasure(DistortionRiskMeasure):
    """
    Power distortion with Wang's sign convention: ``eta > 0`` risk-averse, ``eta < 0`` risk-seeking.

    ``g(tau) = 1 - (1 - tau)^(1 + eta)`` for ``eta >= 0`` and ``g(tau) = tau^(1 - eta)`` for ``eta < 0``.
    """

    def distortion(self, taus: th.Tensor, param: float) -> th.Tensor:
        if param >= 0:
            return 1.0 - (1.0 - taus) ** (1.0 + param)
        return taus ** (1.0 - param)


RISK_MEASURES: dict[str, type[DistortionRiskMeasure]] = {
    "neutral": NeutralRiskMeasure,
    "wang": WangRiskMeasure,
    "cvar": CVaRRiskMeasure,
    "cpw": CPWRiskMeasure,
    "power": PowerRiskMeasure,
}


def get_risk_measure(risk_measure: str | DistortionRiskMeasure) -> DistortionRiskMeasure:
    """
    :param risk_measure: A name from ``RISK_MEASURES`` (case-insensitive) or a measure instance.
    :return: The risk measure instance.
    """
    if isinstance(risk_measure, DistortionRiskMeasure):
        return risk_measure
    if isinstance(risk_measure, str) and risk_measure.lower() in RISK_MEASURES:
        return RISK_MEASURES[risk_measure.lower()]()
    raise ValueError(
        f"Unknown risk measure {risk_measure!r}, expected one of {sorted(RISK_MEASURES)} or a DistortionRiskMeasure instance"
    )


def distorted_expectation(quantiles: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """
    Risk-distorted value of quantile distributions.

    The quantiles are sorted first so that crossing network outputs are matched to the right levels.

    :param quantiles: Quantiles, shape ``(..., N)``, in any order.
    :param weights: Weights of the sorted quantiles, shape ``(N,)`` (see ``DistortionRiskMeasure.weights``), or
        one row per distribution, broadcastable to ``quantiles`` (each env's own alpha, see ``risk_conditioning``).
    :return: Distorted expectations, shape ``(...,)``.
    """
    sorted_quantiles = th.sort(quantiles, dim=-1).values
    return sorted_quantiles @ weights if weights.dim() == 1 else (sorted_quantiles * weights).sum(-1)
