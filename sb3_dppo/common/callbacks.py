"""Eq. (8) of Zhang et al. (2025), the risk-adaptive alpha: the callback that schedules it in training, and its
online form at deployment."""

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_dppo.common.risk_measures import WangRiskMeasure
from sb3_dppo.common.utils import coefficient_of_variation

ArrayOrFloat = TypeVar("ArrayOrFloat", float, np.ndarray)

#: How ``RiskAdaptiveCallback`` reduces the per-state CVs of a rollout to the ``CV_t`` of eq. (8).
CV_REDUCTIONS = ("median", "mean", "ratio_of_means")


def adaptive_alpha(progress: float, cv: ArrayOrFloat, alpha_0: float = 0.0, alpha_T: float = -0.2) -> ArrayOrFloat:
    """
    Eq. (8): ``alpha = (alpha_0 - alpha_T) * exp(-progress / cv) + alpha_T``, for one ``cv`` or an array of them.

    :param progress: ``t / T``, the fraction of training done (1 at its end, and at deployment)
    :param cv: The coefficient of variation of the predicted return, positive (a float or an array)
    :param alpha_0: The risk parameter at ``t = 0`` (or at ``cv`` -> infinity)
    :param alpha_T: The one that ``alpha`` approaches as ``progress / cv`` grows
    """
    return (alpha_0 - alpha_T) * np.exp(-progress / cv) + alpha_T


@dataclass(frozen=True)
class OnlineRiskRule:
    """
    Eq. (8) at the end of training, applied online to one state: ``alpha(CV) = (alpha_0 - alpha_T) exp(-1 / CV)
    + alpha_T`` with ``CV`` the coefficient of variation of the critic's predicted quantiles for that state. It is
    risk-neutral (``alpha_0``) where the predicted return is uncertain and optimistic (``alpha_T``) where it is not.
    A risk-conditioned policy (``DPPO(alpha_range=...)``) can then take its alpha from its own critic at deployment
    (``scripts/deploy_sim.py --alpha cv``). ``|mu|`` is floored and ``CV`` clipped as in :class:`RiskAdaptiveCallback`.
    """

    alpha_0: float = 0.0
    alpha_T: float = -0.2
    mu_floor: float = 1e-6
    cv_min: float = 1e-6
    cv_max: float = 1e6

    def __call__(self, quantiles: np.ndarray) -> tuple[float, float]:
        """
        :param quantiles: One state's predicted quantiles, shape ``(N,)``, in return units
        :return: ``alpha`` and the (unclipped) ``CV``
        """
        alphas, cvs = self.batch(np.asarray(quantiles)[None])
        return float(alphas[0]), float(cvs[0])

    def batch(self, quantiles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        :param quantiles: Several states' predicted quantiles, shape ``(B, N)``, in return units
        :return: Each state's ``alpha`` and (unclipped) ``CV``, shape ``(B,)`` each
        """
        cvs = coefficient_of_variation(th.as_tensor(np.asarray(quantiles, dtype=np.float64)), self.mu_floor).numpy()
        return adaptive_alpha(1.0, np.clip(cvs, self.cv_min, self.cv_max), self.alpha_0, self.alpha_T), cvs


class RiskAdaptiveCallback(BaseCallback):
    """
    Risk-adaptive schedule of Wang's ``alpha``, eq. (8) of Zhang et al. (2025), https://arxiv.org/abs/2507.20382:

        alpha_t = (alpha_0 - alpha_T) * exp(-(t / T) / CV_t) + alpha_T,

    with ``t`` the number of timesteps so far, ``T`` the total number of timesteps and ``CV_t`` the batch average,
    over the last rollout, of the coefficient of variation ``sigma / mu`` of each state's predicted quantile
    distribution (eq. 7). At the end of every rollout it sets ``model.alpha`` used by the next one. The schedule
    is a function of ``(t, T, CV_t)`` only, and its state ``model.alpha`` is saved with the model, so a model
    saved and loaded in between continues the schedule exactly (``learn(..., reset_num_timesteps=False)``).

    ``CV`` near ``mu = 0`` is ill-defined: ``|mu|`` is floored at ``mu_floor`` (so a negative mean return is
    handled like a positive one of the same size) and ``CV_t`` is clipped into ``[cv_min, cv_max]``. As
    ``0 < cv_min``, ``0 < exp(-(t/T)/CV) <= 1`` and ``alpha`` always lies between ``alpha_T`` and ``alpha_0``.

    The batch average (``cv_reduction``): the paper says "the average over batch" and no more. Its literal
    reading, the mean of the per-state ratios (``"mean"``), is dominated by the few states whose predicted
    mean return is near 0, just before a fall: on the shipped Go2 policy's own training distribution the top
    1 % of states make 49 % of the mean (mean 0.67, median 0.18, 99th percentile 5.9, maximum 724; issue 36).
    The default, ``"median"``, keeps the paper's per-state CV and averages it robustly: half the batch may be
    near ``mu = 0`` before it moves. ``"ratio_of_means"`` is the pooled ``mean(sigma) / mean(|mu|)``.

    ``CV`` is scale invariant: with ``VecNormalize(norm_reward=True)``, which divides rewards by a running
    return standard deviation without centring them, it is the same as in the original return units. To keep
    ``mu_floor`` in those units, the quantiles are rescaled by that standard deviation. Reward transformations
    that shift rewards do change ``CV``.

    Logs ``train/alpha`` (for the next rollout), ``train/cv`` (clipped, as used), ``train/cv_raw`` (the
    ``cv_reduction`` before clipping), and the per-state CVs' ``train/cv_mean``, ``train/cv_median`` and
    ``train/cv_p99``.

    :param alpha_0: Initial risk parameter (0: neutral, as in the paper)
    :param alpha_T: Final risk parameter (-0.2: risk-seeking, as in the paper)
    :param total_timesteps: ``T``; ``None`` (default) uses the ``total_timesteps`` of ``learn()``, which SB3 makes
        cumulative with ``reset_num_timesteps=False``
    :param mu_floor: Lower bound on ``|mu|``, in return units
    :param cv_min: Lower bound of ``CV_t``, positive
    :param cv_max: Upper bound of ``CV_t``
    :param cv_reduction: How the per-state CVs make ``CV_t``: ``"median"`` (default), ``"mean"`` (the paper's
        literal "average over batch", the default before issue 36) or ``"ratio_of_means"``
    :param verbose: Verbosity level: 0 for no output, 1 for info messages
    """

    def __init__(
        self,
        alpha_0: float = 0.0,
        alpha_T: float = -0.2,
        total_timesteps: int | None = None,
        mu_floor: float = 1e-6,
        cv_min: float = 1e-6,
        cv_max: float = 1e6,
        cv_reduction: str = "median",
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if not 0.0 < cv_min <= cv_max:
            raise ValueError(f"Need 0 < cv_min <= cv_max, got cv_min={cv_min}, cv_max={cv_max}")
        if mu_floor <= 0.0:
            raise ValueError(f"mu_floor must be positive, got {mu_floor}")
        if cv_reduction not in CV_REDUCTIONS:
            raise ValueError(f"Unknown cv_reduction {cv_reduction!r}, expected one of {CV_REDUCTIONS}")
        self.alpha_0 = alpha_0
        self.alpha_T = alpha_T
        self.total_timesteps = total_timesteps
        self.mu_floor = mu_floor
        self.cv_min = cv_min
        self.cv_max = cv_max
        self.cv_reduction = cv_reduction

    def alpha(self, timestep: int, total_timesteps: int, cv: float) -> float:
        """
        :return: ``alpha_t`` of eq. (8) for a (clipped) ``cv``
        """
        return float(adaptive_alpha(timestep / total_timesteps, cv, self.alpha_0, self.alpha_T))

    def rollout_cv(self) -> float:
        """
        :return: ``CV_t`` before clipping: the ``cv_reduction`` of the last rollout's per-state CVs
        """
        return self._rollout_cvs()[self.cv_reduction]

    def _rollout_cvs(self) -> dict[str, float]:
        """The last rollout's ``CV_t`` under every reduction, and the per-state CVs' 99th percentile."""
        quantiles = th.as_tensor(self.model.rollout_buffer.quantiles).reshape(-1, self.model.rollout_buffer.n_quantiles)  # type: ignore[attr-defined]
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None and vec_normalize.norm_reward:
            quantiles = quantiles * float(np.sqrt(vec_normalize.ret_rms.var + vec_normalize.epsilon))
        cvs = coefficient_of_variation(quantiles, self.mu_floor).double()
        pooled_mean = th.clamp(quantiles.mean(dim=-1).abs().mean(), min=self.mu_floor)
        return {
            "median": th.quantile(cvs, 0.5).item(),
            "mean": cvs.mean().item(),
            "ratio_of_means": (quantiles.std(dim=-1, correction=0).mean() / pooled_mean).item(),
            "p99": th.quantile(cvs, 0.99).item(),
        }

    def _init_callback(self) -> None:
        if not isinstance(getattr(self.model, "risk_measure", None), WangRiskMeasure):
            raise TypeError(
                "RiskAdaptiveCallback schedules Wang's alpha (eq. 8); the model's risk_measure is "
                f"{getattr(self.model, 'risk_measure', None)!r}"
            )

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:
            # eq. (8) at t = 0, whatever alpha the model was created with
            self.model.alpha = self.alpha_0  # type: ignore[attr-defined]

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        total_timesteps = self.total_timesteps or self.model._total_timesteps
        cvs = self._rollout_cvs()
        cv_raw = cvs[self.cv_reduction]
        cv = float(np.clip(cv_raw, self.cv_min, self.cv_max))
        alpha = self.alpha(self.model.num_timesteps, total_timesteps, cv)
        self.model.alpha = alpha  # type: ignore[attr-defined]
        self.logger.record("train/alpha", alpha)
        self.logger.record("train/cv", cv)
        self.logger.record("train/cv_raw", cv_raw)
        for name in ("mean", "median", "p99"):
            self.logger.record(f"train/cv_{name}", cvs[name])
        if self.verbose >= 1:
            print(f"t={self.model.num_timesteps}: CV={cv:.4f}, alpha={alpha:.4f}")
