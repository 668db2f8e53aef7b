"""SB3's PPO with DPPO's KL-adaptive learning rate, so that the baseline trains with the same recipe."""

from __future__ import annotations

from typing import Any

import stable_baselines3
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_dppo.common.adaptive_lr import DEFAULT_LEARNING_RATE_BOUNDS, KLAdaptiveLearningRate
from sb3_dppo.common.symmetry import Mirror, SymmetryAugmentation


class PPO(KLAdaptiveLearningRate, SymmetryAugmentation, stable_baselines3.PPO):
    """
    Stable-Baselines3's PPO (every argument is SB3's), plus DPPO's ``desired_kl``, ``critic_learning_rate``,
    ``learning_rate_bounds`` and ``symmetry_augmentation``.

    :param desired_kl: With a value, the learning rate adapts before every minibatch step to keep the analytic
        KL between the rollout policy and the current one near it, exactly as ``DPPO(desired_kl=...)`` does
        (see ``sb3_dppo.common.adaptive_lr``); ``learning_rate`` is then the initial rate. None (default) is
        SB3's PPO unchanged.
    :param critic_learning_rate: With ``desired_kl``, a fixed rate for the critic's own parameters, as in DPPO.
    :param learning_rate_bounds: With ``desired_kl``, the range (low, high) of the adapted rate, as in DPPO.
    :param symmetry_augmentation: A mirror of observation and action batches (or its import path): each minibatch
        is trained with its mirror image, as in DPPO (see ``sb3_dppo.common.symmetry``). Not together with
        ``target_kl``: SB3's loop would count the mirror images, whose ratio is not 1 before any update, in the
        KL of its early stop. Its logged ``train/clip_fraction`` and ``train/approx_kl`` count them too.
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
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._setup_rollout_policy()
        self._setup_symmetry()

    def train(self) -> None:
        """SB3's update; with ``desired_kl``, each minibatch first adapts the learning rate; with
        ``symmetry_augmentation``, each minibatch comes with its mirror image.

        SB3's loop evaluates every minibatch once, before its gradient step, so the adaptation runs there; its
        minibatches come from ``rollout_buffer.get``, so the mirror images are appended there.
        """
        patched: list[tuple[Any, str]] = []
        if self.desired_kl is not None:
            evaluate_actions = self.policy.evaluate_actions

            def adapt_then_evaluate(observations: Any, actions: Any) -> Any:
                self._adapt_learning_rate(observations)
                return evaluate_actions(observations, actions)

            self.policy.evaluate_actions = adapt_then_evaluate  # type: ignore[method-assign]
            patched.append((self.policy, "evaluate_actions"))
        if self._mirror is not None:
            get = self.rollout_buffer.get
            self.rollout_buffer.get = lambda batch_size=None: self._with_mirrors(get(batch_size))  # type: ignore[method-assign]
            patched.append((self.rollout_buffer, "get"))
        try:
            super().train()
        finally:
            for owner, name in patched:
                delattr(owner, name)
