"""The KL-adaptive learning rate of rsl_rl and walk-these-ways, for SB3's on-policy algorithms.

Before every minibatch's gradient step, the mean KL divergence between the policy that collected the
rollout and the current policy is computed analytically on the minibatch's collected samples. Above
``2 * desired_kl`` the learning rate is divided by ``factor``; below ``desired_kl / 2`` it is multiplied by it; it
stays in ``learning_rate_bounds``. rsl_rl uses desired_kl 0.01, factor 1.5, [1e-5, 1e-2], starting at
1e-3. SB3's ``target_kl`` early stop is independent of it and stays available.

The KL costs no extra forward pass, as in rsl_rl: the rollout buffer keeps the collection policy's distribution
parameters (``DistributionRolloutBuffer``; one actor pass over the rollout at the start of ``train()``, before
the policy has moved, fills them), and the current distribution is the one the loss's own forward pass builds.
With symmetry augmentation, only the collected half of a minibatch counts: the collection policy was never
evaluated on the mirror images.

rsl_rl's policies output actions in units of about one standard deviation (std 1.0, scaled by 0.25 rad in
the env). A policy whose std is smaller in network units (ours: 0.165, scaled by 1.5-2.2 rad) makes a larger
KL for the same Adam step, by the square of the ratio, so the shared rate is pushed down to where the critic
barely learns. ``critic_learning_rate`` gives the critic's parameters a fixed rate of their own, and the KL
rule then sets the actor's alone. The same scale makes rsl_rl's floor of 1e-5 bind on our Go2 runs (RESULTS.md,
issue 13), so the bounds are a hyperparameter.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.utils import update_learning_rate
from torch.distributions import Bernoulli, Categorical, Normal, kl_divergence

#: rsl_rl's range for the adapted rate.
DEFAULT_LEARNING_RATE_BOUNDS = (1e-5, 1e-2)


def adapted_learning_rate(
    learning_rate: float,
    kl: float,
    desired_kl: float,
    factor: float = 1.5,
    min_lr: float = DEFAULT_LEARNING_RATE_BOUNDS[0],
    max_lr: float = DEFAULT_LEARNING_RATE_BOUNDS[1],
) -> float:
    """The learning rate after a minibatch whose KL from the rollout policy was ``kl`` (rsl_rl's rule)."""
    if kl > 2.0 * desired_kl:
        return max(min_lr, learning_rate / factor)
    if kl < desired_kl / 2.0:
        return min(max_lr, learning_rate * factor)
    return learning_rate


def distribution_parameters(distribution: Distribution) -> th.Tensor:
    """The parameters of an SB3 action distribution, one row per sample: a Gaussian's mean and std (gSDE's and the
    squashed Gaussian's included: those of the Gaussian before the squash), a categorical's or Bernoulli's logits,
    a multi-categorical's logits side by side."""
    d = distribution.distribution
    if isinstance(d, list):
        return th.cat([component.logits for component in d], dim=-1)
    if isinstance(d, Normal):
        return th.cat([d.loc, d.scale], dim=-1)
    if isinstance(d, (Categorical, Bernoulli)):
        return d.logits
    raise TypeError(f"the KL-adaptive rate knows no parameters of {type(distribution).__name__} ({type(d).__name__})")


def _torch_distribution(parameters: th.Tensor, like: Distribution) -> Any:
    """The torch distribution of ``like``'s family with the given ``distribution_parameters``."""
    d = like.distribution
    if isinstance(d, list):
        chunks = th.split(parameters, [component.logits.shape[-1] for component in d], dim=-1)
        return [Categorical(logits=chunk, validate_args=False) for chunk in chunks]
    if isinstance(d, Normal):
        loc, scale = parameters.chunk(2, dim=-1)
        return Normal(loc, scale, validate_args=False)
    return type(d)(logits=parameters, validate_args=False)


def mean_kl(old_parameters: th.Tensor, new_parameters: th.Tensor, like: Distribution) -> float:
    """Mean over the batch of KL(old || new), summed over action dimensions, analytic; the parameters are
    ``distribution_parameters`` rows of ``like``'s family."""
    old, new = _torch_distribution(old_parameters, like), _torch_distribution(new_parameters, like)
    if isinstance(old, list):  # MultiCategorical: one Categorical per action dimension
        per_sample = sum(kl_divergence(o, n) for o, n in zip(old, new, strict=True))
    else:
        per_sample = kl_divergence(old, new)
        if per_sample.dim() > 1:  # Normal and Bernoulli: one value per action dimension
            per_sample = per_sample.sum(dim=-1)
    return float(per_sample.mean())


CRITIC_MODULES = ("value_net.", "mlp_extractor.value_net.", "vf_features_extractor.")


def actor_and_critic_parameters(policy: th.nn.Module) -> tuple[list[th.nn.Parameter], list[th.nn.Parameter]]:
    """The parameters of an SB3 actor-critic policy, split into those the critic alone uses and the rest.

    A shared features extractor appears once, as ``features_extractor``, so it goes with the actor.
    """
    actor, critic = [], []
    for name, parameter in policy.named_parameters():
        (critic if name.startswith(CRITIC_MODULES) else actor).append(parameter)
    if not critic:
        raise ValueError(
            f"{type(policy).__name__} has no parameters under {CRITIC_MODULES}: "
            "critic_learning_rate needs SB3's actor-critic layout"
        )
    return actor, critic


class KLAdaptiveLearningRate:
    """Mixin for an SB3 on-policy algorithm: with ``desired_kl`` set, the learning rate adapts (rsl_rl's rule).

    The algorithm's rollout buffer is a ``DistributionRolloutBuffer``. At the start of ``train()``,
    :meth:`_update_learning_rate` stores the collection policy's distribution in it; after the loss's forward pass
    on each minibatch, the algorithm calls :meth:`_adapt_learning_rate` with the minibatch's ``old_distribution``
    and the policy's current distribution, before the gradient step (SB3's policies build every distribution in
    their one ``action_dist`` object, so after a forward pass it holds that pass's). The rate starts at ``learning_rate`` (a
    number, or a schedule's value at progress 1), is logged as ``train/learning_rate`` (and the KLs it saw,
    averaged over the update, as ``train/policy_kl``), and is saved with the model as ``current_learning_rate``,
    so a loaded model resumes with it. It stays within ``learning_rate_bounds`` (low, high).
    """

    desired_kl: float | None
    current_learning_rate: float | None
    critic_learning_rate: float | None
    learning_rate_bounds: tuple[float, float]

    def _check_desired_kl(
        self,
        desired_kl: float | None,
        learning_rate: Any,
        critic_learning_rate: float | None = None,
        learning_rate_bounds: tuple[float, float] = DEFAULT_LEARNING_RATE_BOUNDS,
    ) -> None:
        self.desired_kl = desired_kl
        self.current_learning_rate = None
        self.critic_learning_rate = critic_learning_rate
        bounds = tuple(learning_rate_bounds)
        if not (len(bounds) == 2 and all(isinstance(b, (int, float)) for b in bounds) and 0 < bounds[0] <= bounds[1]):
            raise ValueError(
                f"learning_rate_bounds={learning_rate_bounds!r} must be two numbers (low, high) with 0 < low <= high"
            )
        self.learning_rate_bounds = (float(bounds[0]), float(bounds[1]))
        if critic_learning_rate is not None:
            if desired_kl is None:
                raise ValueError(
                    f"critic_learning_rate={critic_learning_rate!r} needs desired_kl: without it "
                    "learning_rate (a number or a schedule) sets one rate for all parameters"
                )
            if not (isinstance(critic_learning_rate, (int, float)) and critic_learning_rate > 0):
                raise ValueError(f"critic_learning_rate={critic_learning_rate!r} must be a positive number")
        if desired_kl is not None:
            if not desired_kl > 0:
                raise ValueError(f"desired_kl={desired_kl!r} must be > 0 (or None for a scheduled learning rate)")
            # the initial rate: a number, or a schedule's value at the start (rl_zoo3 passes constant schedules)
            initial = learning_rate(1.0) if callable(learning_rate) else learning_rate
            if not (isinstance(initial, (int, float)) and initial > 0):
                raise ValueError(f"with desired_kl, learning_rate={learning_rate!r} must give a positive initial rate")
            if not self.learning_rate_bounds[0] <= initial <= self.learning_rate_bounds[1]:
                raise ValueError(
                    f"with desired_kl, the initial learning_rate={initial!r} must lie in "
                    f"learning_rate_bounds={self.learning_rate_bounds!r}"
                )
            self.current_learning_rate = float(initial)

    def _setup_critic_learning_rate(self) -> None:
        """With ``critic_learning_rate``, the optimizer gets two parameter groups, the actor's first."""
        if self.critic_learning_rate is not None:
            policy = self.policy  # type: ignore[attr-defined]
            actor, critic = actor_and_critic_parameters(policy)
            policy.optimizer = policy.optimizer_class(
                [{"params": actor}, {"params": critic, "lr": self.critic_learning_rate}],
                lr=self.current_learning_rate,
                **policy.optimizer_kwargs,
            )

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        """At the start of ``train()``: the schedule's rate, or with ``desired_kl`` the adapted one, and the
        collection policy's distribution stored in the rollout buffer."""
        if self.desired_kl is None:
            return super()._update_learning_rate(optimizers)  # type: ignore[misc]
        self._store_rollout_distribution()
        self._set_learning_rate(self.current_learning_rate)

    def _store_rollout_distribution(self) -> None:
        """The distribution parameters of every sample of the rollout, under the policy that collected it (it has not
        moved since), in ``batch_size`` chunks of one actor pass each. A second ``train()`` on the same rollout keeps
        what the first stored: that was the collection policy."""
        buffer = self.rollout_buffer  # type: ignore[attr-defined]
        if buffer.generator_ready:
            return
        policy = self.policy  # type: ignore[attr-defined]
        n_samples = buffer.buffer_size * buffer.n_envs

        def flat(array: np.ndarray) -> np.ndarray:
            return array.reshape(n_samples, *array.shape[2:])

        observations = buffer.observations
        observations = (
            {key: flat(v) for key, v in observations.items()} if isinstance(observations, dict) else flat(observations)
        )
        chunk = self.batch_size or n_samples  # type: ignore[attr-defined]
        parameters = []
        with th.no_grad():
            for start in range(0, n_samples, chunk):
                if isinstance(observations, dict):
                    batch = {key: buffer.to_torch(v[start : start + chunk]) for key, v in observations.items()}
                else:
                    batch = buffer.to_torch(observations[start : start + chunk])
                parameters.append(distribution_parameters(policy.get_distribution(batch)).cpu().numpy())
        buffer.store_distribution(np.concatenate(parameters).reshape(buffer.buffer_size, buffer.n_envs, -1))

    def _set_learning_rate(self, learning_rate: float) -> None:
        self.current_learning_rate = learning_rate
        optimizer = self.policy.optimizer  # type: ignore[attr-defined]
        if self.critic_learning_rate is None:
            update_learning_rate(optimizer, learning_rate)
        else:
            optimizer.param_groups[0]["lr"] = learning_rate  # the actor's; the critic's group keeps its rate
            self.logger.record("train/critic_learning_rate", self.critic_learning_rate)  # type: ignore[attr-defined]
        self.logger.record("train/learning_rate", learning_rate)  # type: ignore[attr-defined]

    def _adapt_learning_rate(self, old_distribution: th.Tensor, distribution: Distribution) -> float:
        """Adapts the rate to the KL between the collection policy (a minibatch's ``old_distribution``) and the
        current one (``distribution``, the loss's forward pass on the same minibatch), on the collected samples:
        with symmetry augmentation those are the first half (``SymmetryAugmentation._n_collected``)."""
        n_collected = self._n_collected(len(old_distribution))  # type: ignore[attr-defined]
        with th.no_grad():
            current = distribution_parameters(distribution).detach()
            if len(current) != len(old_distribution):
                raise RuntimeError(
                    f"the current distribution has {len(current)} rows for a minibatch of {len(old_distribution)}: "
                    "it is not the loss's forward pass on this minibatch"
                )
            kl = mean_kl(old_distribution[:n_collected], current[:n_collected], distribution)
        self.logger.record_mean("train/policy_kl", kl)  # type: ignore[attr-defined]
        low, high = self.learning_rate_bounds
        self._set_learning_rate(
            adapted_learning_rate(self.current_learning_rate, kl, self.desired_kl, min_lr=low, max_lr=high)
        )
        return kl
