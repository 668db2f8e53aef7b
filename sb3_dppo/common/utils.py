"""Quantile-regression maths shared by the DPPO critic, its buffers and its callbacks."""

import torch as th
from sb3_contrib.common.utils import quantile_huber_loss
from torch.nn import functional as F


def quantile_midpoints(n_quantiles: int, device: th.device | str = "cpu") -> th.Tensor:
    """
    :return: The quantile levels ``tau_hat_i = (2i - 1) / (2N)`` regressed by the critic, shape ``(N,)``.
    """
    return (th.arange(n_quantiles, device=device, dtype=th.float32) + 0.5) / n_quantiles


def quantile_regression_loss(
    current_quantiles: th.Tensor,
    target_quantiles: th.Tensor,
    huber_kappa: float | None = None,
    targets_sorted: bool = False,
) -> th.Tensor:
    """
    Pairwise quantile-regression loss of the predicted quantiles at the midpoint levels
    ``tau_hat_i`` against every target sample of the same state (QR-DQN, Dabney et al. 2018).

    ``huber_kappa=None`` gives the plain (L1, "pinball") quantile loss ``rho_tau(u) = |tau - 1{u < 0}| * |u|``
    of ``u = target_j - current_i``, whose minimiser is exactly the quantile. It is computed from the sorted
    targets and their prefix sums, in ``O(N_target log N_target)`` per quantile instead of forming all
    ``N * N_target`` differences: with ``k`` targets below ``theta`` of sum ``S_below`` (``S_above`` above),
    ``sum_j rho_tau(t_j - theta) = tau (S_above - (N_target - k) theta) + (1 - tau) (k theta - S_below)``.

    A positive ``huber_kappa`` gives the quantile Huber loss ``|tau - 1{u < 0}| * L_kappa(u) / kappa``, computed by
    ``sb3_contrib.common.utils.quantile_huber_loss`` (which has ``kappa = 1`` built in) on inputs rescaled by
    ``1 / kappa``; it tends to the L1 loss as ``kappa -> 0``.
    Both are summed over the predicted quantiles and averaged over targets and batch, as in sb3-contrib.

    :param current_quantiles: Predicted quantiles, shape ``(batch_size, N)``.
    :param target_quantiles: Target samples, shape ``(batch_size, N_target)``; treated as constants.
    :param huber_kappa: Huber threshold, or ``None`` for the L1 quantile loss.
    :param targets_sorted: Whether each row of ``target_quantiles`` is sorted already (the rollout buffer sorts them
        once per rollout), so that the L1 loss skips its sort.
    :return: The scalar loss.
    """
    target_quantiles = target_quantiles.detach()
    if huber_kappa is not None:
        return huber_kappa * quantile_huber_loss(current_quantiles / huber_kappa, target_quantiles / huber_kappa)
    n_targets = target_quantiles.shape[-1]
    taus = quantile_midpoints(current_quantiles.shape[-1], current_quantiles.device)
    sorted_targets = target_quantiles if targets_sorted else th.sort(target_quantiles, dim=-1).values
    prefix_sums = F.pad(th.cumsum(sorted_targets, dim=-1), (1, 0))
    n_below = th.searchsorted(sorted_targets, current_quantiles.detach().contiguous())
    sum_below = th.gather(prefix_sums, -1, n_below)
    sum_above = prefix_sums[..., -1:] - sum_below
    loss = taus * (sum_above - (n_targets - n_below) * current_quantiles) + (1 - taus) * (
        n_below * current_quantiles - sum_below
    )
    return loss.sum(dim=-1).mean() / n_targets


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
