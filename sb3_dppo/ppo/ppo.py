"""SB3's PPO with DPPO's KL-adaptive learning rate, so that the baseline trains with the same recipe."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import stable_baselines3
from gymnasium import spaces
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_dppo.common.adaptive_lr import DEFAULT_LEARNING_RATE_BOUNDS, KLAdaptiveLearningRate
from sb3_dppo.common.buffers import DistributionDictRolloutBuffer, DistributionRolloutBuffer
from sb3_dppo.common.gradient_clipping import GradientClipping
from sb3_dppo.common.symmetry import Mirror, SymmetryAugmentation


class PPO(KLAdaptiveLearningRate, SymmetryAugmentation, GradientClipping, stable_baselines3.PPO):
    """
    Stable-Baselines3's PPO (every argument is SB3's), plus DPPO's ``desired_kl``, ``critic_learning_rate``,
    ``learning_rate_bounds``, ``symmetry_augmentation`` and ``clip_grad_separately``.

    :param desired_kl: With a value, the learning rate adapts before every minibatch step to keep the analytic
        KL between the rollout policy and the current one near it, exactly as ``DPPO(desired_kl=...)`` does
        (see ``sb3_dppo.common.adaptive_lr``); ``learning_rate`` is then the initial rate, and the rollout buffer
        is a ``DistributionRolloutBuffer``, which keeps the collection policy's distribution. None (default) is
        SB3's PPO unchanged.
    :param critic_learning_rate: With ``desired_kl``, a fixed rate for the critic's own parameters, as in DPPO.
    :param learning_rate_bounds: With ``desired_kl``, the range (low, high) of the adapted rate, as in DPPO.
    :param symmetry_augmentation: A mirror of observation and action batches (or its import path): each minibatch
        is trained with its mirror image, as in DPPO (see ``sb3_dppo.common.symmetry``). Not together with
        ``target_kl``: SB3's loop would count the mirror images, whose ratio is not 1 before any update, in the
        KL of its early stop. The logged ``train/clip_fraction`` and ``train/approx_kl`` leave them out, as DPPO's.
    :param clip_grad_separately: Clip the actor's and the critic's gradients to ``max_grad_norm`` each, as in DPPO
        (see ``sb3_dppo.common.gradient_clipping``); False (default): SB3's one norm over all parameters.
    """

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        *args: Any,
        desired_kl: float | None = None,
        critic_learning_rate: float | None = None,
        learning_rate_bounds: tuple[float, float] = DEFAULT_LEARNING_RATE_BOUNDS,
        symmetry_augmentation: Mirror | str | None = None,
        clip_grad_separately: bool = False,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(policy, env, learning_rate, *args, _init_setup_model=False, **kwargs)
        self._check_desired_kl(desired_kl, learning_rate, critic_learning_rate, learning_rate_bounds)
        if symmetry_augmentation is not None and self.target_kl is not None:
            raise ValueError(
                f"target_kl={self.target_kl!r} with symmetry_augmentation={symmetry_augmentation!r}: SB3's early stop "
                "would count the mirror images in its KL and stop before the policy has moved; use desired_kl, or "
                "DPPO, which measures the KL on the collected samples"
            )
        self.symmetry_augmentation = symmetry_augmentation
        self.clip_grad_separately = clip_grad_separately
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.desired_kl is not None:
            self.rollout_buffer_class = self._distribution_buffer_class()
        super()._setup_model()
        self._setup_critic_learning_rate()
        self._setup_symmetry()

    def _distribution_buffer_class(self) -> type[DistributionRolloutBuffer]:
        """The KL rule's buffer, which keeps the collection policy's distribution: SB3's default buffer (chosen
        here, or recorded by a model saved before the KL rule kept it) becomes its ``Distribution`` version."""
        given = self.rollout_buffer_class
        if given is None or given in (RolloutBuffer, DictRolloutBuffer):
            is_dict = isinstance(self.observation_space, spaces.Dict)
            return DistributionDictRolloutBuffer if is_dict else DistributionRolloutBuffer
        if not issubclass(given, DistributionRolloutBuffer):
            raise ValueError(
                f"desired_kl needs a rollout buffer that keeps the collection policy's distribution: "
                f"rollout_buffer_class={given.__name__} is no sb3_dppo.common.buffers.DistributionRolloutBuffer"
            )
        return given

    def train(self) -> None:
        """SB3's update; with ``desired_kl``, each minibatch adapts the learning rate after its forward pass and
        before its gradient step; with ``symmetry_augmentation``, each minibatch comes with its mirror image.

        SB3's own gradient clip is disabled for the update; :meth:`_clip_gradients` clips just before each optimizer
        step instead, jointly as SB3 does or the actor's and the critic's apart.

        SB3's loop evaluates every minibatch once, before its gradient step, so the adaptation runs there, on the
        distribution that the evaluation built; its minibatches come from ``rollout_buffer.get``, so the mirror
        images are appended there. SB3 logs its clip fraction and approx KL over the whole minibatch, mirror images
        included; with the augmentation they are logged again as DPPO measures them, on the collected samples
        (``SymmetryAugmentation._policy_change``), together with ``train/mirror_clip_fraction``.
        """
        evaluate_actions = self.policy.evaluate_actions
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        epochs: list[list[tuple[float, float, float]]] = []  # each epoch's (approx KL, clip fraction, mirrors')
        minibatch: list[Any] = [None]

        def get_minibatches(batch_size: int | None = None) -> Any:
            epochs.append([])
            for samples in self._with_mirrors(get(batch_size)):
                minibatch[0] = samples
                yield samples

        def evaluate(observations: Any, actions: Any) -> Any:
            values, log_prob, entropy = evaluate_actions(observations, actions)
            if self.desired_kl is not None:
                self._adapt_learning_rate(minibatch[0].old_distribution, self.policy.action_dist)
            if self._mirror is not None:
                epochs[-1].append(self._policy_change(log_prob, minibatch[0].old_log_prob, clip_range))
            return values, log_prob, entropy

        optimizer_step, max_grad_norm = self.policy.optimizer.step, self.max_grad_norm

        def clip_and_step(*args: Any, **kwargs: Any) -> Any:
            self._clip_gradients(max_grad_norm)
            return optimizer_step(*args, **kwargs)

        patched: list[tuple[Any, str]] = [(self.policy.optimizer, "step")]
        self.policy.optimizer.step = clip_and_step  # type: ignore[method-assign]
        if self.desired_kl is not None or self._mirror is not None:
            self.policy.evaluate_actions = evaluate  # type: ignore[method-assign]
            get = self.rollout_buffer.get
            self.rollout_buffer.get = get_minibatches  # type: ignore[method-assign]
            patched += [(self.policy, "evaluate_actions"), (self.rollout_buffer, "get")]
        self.max_grad_norm = math.inf  # SB3's own clip: a no-op; ours clips
        try:
            super().train()
        finally:
            self.max_grad_norm = max_grad_norm
            for owner, name in patched:
                delattr(owner, name)
        if self._mirror is not None:
            changes = np.array([change for epoch in epochs for change in epoch])
            self.logger.record("train/approx_kl", float(np.mean([change[0] for change in epochs[-1]])))
            self.logger.record("train/clip_fraction", float(np.mean(changes[:, 1])))
            self.logger.record("train/mirror_clip_fraction", float(np.mean(changes[:, 2])))
