"""Gradient clipping of an actor-critic: one norm over all parameters (SB3's and rsl_rl's), or the actor's and the
critic's apart, with the norms before clipping logged.

With one norm, the actor's step depends on the critic's loss scale. On the zoo preset (issue 36, the first 50
updates from identical seeds) the clip binds at every minibatch of both methods; the actor's gradient norm is
about 4 in both, but DPPO's critic (the pinball loss summed over 64 quantiles) grows from 0.5 to about 5 while
PPO's (an MSE) stays below 0.1, so one norm scales DPPO's actor gradient by 0.14 where PPO's gets 0.24. Adam
cancels a constant scale, not a changing one. ``clip_grad_separately=True`` clips each to ``max_grad_norm`` on
its own, so both methods' actors are clipped by the same rule; for PPO it changes almost nothing (its critic's
norm adds less than 0.1 % to the joint one).
"""

from __future__ import annotations

import torch as th

from sb3_dppo.common.adaptive_lr import actor_and_critic_parameters


class GradientClipping:
    """Mixin for an SB3 on-policy algorithm: :meth:`_clip_gradients` clips the policy's gradients to
    ``max_grad_norm``, jointly or, with ``clip_grad_separately``, the actor's and the critic's apart, and logs
    ``train/actor_grad_norm``, ``train/critic_grad_norm`` (before clipping) and ``train/actor_clip_factor``
    (the factor the actor's gradient got), each averaged over the update's minibatches."""

    clip_grad_separately: bool
    max_grad_norm: float

    def _clip_gradients(self, max_norm: float | None = None) -> None:
        """:param max_norm: The norm to clip to, ``max_grad_norm`` by default"""
        max_norm = self.max_grad_norm if max_norm is None else max_norm
        actor, critic = actor_and_critic_parameters(self.policy)  # type: ignore[attr-defined]
        actor = [p for p in actor if p.grad is not None]
        critic = [p for p in critic if p.grad is not None]
        actor_norm = th.nn.utils.get_total_norm([p.grad for p in actor])
        critic_norm = th.nn.utils.get_total_norm([p.grad for p in critic])
        if self.clip_grad_separately:
            th.nn.utils.clip_grads_with_norm_(actor, max_norm, actor_norm)
            th.nn.utils.clip_grads_with_norm_(critic, max_norm, critic_norm)
            actor_factor = min(1.0, max_norm / (float(actor_norm) + 1e-6))
        else:
            total = th.linalg.vector_norm(th.stack([actor_norm, critic_norm]))
            th.nn.utils.clip_grads_with_norm_(actor + critic, max_norm, total)
            actor_factor = min(1.0, max_norm / (float(total) + 1e-6))
        logger = self.logger  # type: ignore[attr-defined]
        logger.record_mean("train/actor_grad_norm", float(actor_norm))
        logger.record_mean("train/critic_grad_norm", float(critic_norm))
        logger.record_mean("train/actor_clip_factor", actor_factor)
