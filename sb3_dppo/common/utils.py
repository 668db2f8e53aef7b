"""Quantile-regression maths shared by the DPPO critic, its buffers and its callbacks."""

import torch as th
from sb3_contrib.common.utils import quantile_huber_loss


def quantile_midpoints(n_quantiles: int, device: th.device | str = "cpu") -> th.Tensor:
    """
    :return: The quantile levels ``tau_hat_i = (2i - 1) / (2N)`` regressed by the critic, shape ``(N,)``.
    """
    return (th.arange(n_quantiles, device=device, dtype=th.float32) + 0.5) / n_quantiles


def quantile_regression_loss(
    current_quantiles: th.Tensor,
    target_quantiles: th.Tensor,
    huber_kappa: float | None = None,
) -> th.Tensor:
    """
    Pairwise quantile-regression loss of the predicted quantiles at the midpoint levels
    ``tau_hat_i`` against every target sample of the same state (QR-DQN, Dabney et al. 2018).

    ``huber_kappa=None`` gives the plain (L1, "pinball") quantile loss ``|tau - 1{u < 0}| * |u|``,
    whose minimiser is exactly the quantile. A positive ``huber_kappa`` gives the quantile Huber loss
    ``|tau - 1{u < 0}| * L_kappa(u) / kappa``, computed by ``sb3_contrib.common.utils.quantile_huber_loss``
    (which has ``kappa = 1`` built in) on inputs rescaled by ``1 / kappa``.
    Both are summed over the predicted quantiles and averaged over targets and batch, as in sb3-contrib.

    :param current_quantiles: Predicted quantiles, shape ``(batch_size, N)``.
    :param target_quantiles: Target samples, shape ``(batch_size, N_target)``; treated as constants.
    :param huber_kappa: Huber threshold, or ``None`` for the L1 quantile loss.
    :return: The scalar loss.
    """
    target_quantiles = target_quantiles.detach()
    if huber_kappa is not None:
        return huber_kappa * quantile_huber_loss(current_quantiles / huber_kappa, target_quantiles / huber_kappa)
    cum_prob = quantile_midpoints(current_quantiles.shape[-1], current_quantiles.device).view(1, -1, 1)
    # pairwise_delta[b, i, j] = target_j - current_i, shape (batch_size, N, N_target)
    pairwise_delta = target_quantiles.unsqueeze(-2) - current_quantiles.unsqueeze(-1)
    loss = th.abs(cum_prob - (pairwise_delta < 0).float()) * th.abs(pairwise_delta)
    return loss.sum(dim=-2).mean()


def coefficient_of_variation(quantiles: th.Tensor, mu_floor: float) -> th.Tensor:
    """
    Coefficient of variation ``sigma / |mu|`` of quantile distributions (uniform mixtures of Diracs).

    :param quantiles: Quantiles, shape ``(..., N)``.
    :param mu_floor: Lower bound on ``|mu|``, avoiding the division by (almost) zero.
    :return: The CVs, shape ``(...,)``, non-negative.
    """
    mean = quantiles.mean(dim=-1)
    std = quantiles.std(dim=-1, correction=0)
    return std / th.clamp(mean.abs(), min=mu_floor)
