import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_wrapper

from sb3_dppo.common.adaptive_lr import DEFAULT_LEARNING_RATE_BOUNDS, KLAdaptiveLearningRate
from sb3_dppo.common.buffers import QuantileDictRolloutBuffer, QuantileRolloutBuffer
from sb3_dppo.common.gradient_clipping import GradientClipping
from sb3_dppo.common.risk_conditioning import (
    PerEnvRiskWeights,
    RiskConditionedVecEnv,
    alpha_preserving_mirror,
    check_alpha_range,
    conditioned_observations,
)
from sb3_dppo.common.risk_measures import DistortionRiskMeasure, distorted_expectation, get_risk_measure
from sb3_dppo.common.symmetry import Mirror, SymmetryAugmentation
from sb3_dppo.common.utils import quantile_regression_loss
from sb3_dppo.dppo.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, QuantileActorCriticPolicy

SelfDPPO = TypeVar("SelfDPPO", bound="DPPO")

QUANTILE_LOSSES = ("quantile", "huber")


class DPPO(KLAdaptiveLearningRate, SymmetryAugmentation, GradientClipping, OnPolicyAlgorithm):
    """
    Risk-aware Distributional Proximal Policy Optimization (DPPO).

    PPO (clip version) whose critic predicts ``n_quantiles`` quantiles ``theta_i(s)`` of the return distribution,
    trained by quantile regression. The advantages are the GAE(lambda) of the distorted value
    ``V_alpha(s) = sum_i (g_alpha(i/N) - g_alpha((i-1)/N)) theta_(i)(s)`` of the sorted quantiles, which makes the
    policy risk-averse or risk-seeking. Schedule ``alpha`` with :class:`sb3_dppo.RiskAdaptiveCallback` for the
    risk-adaptive variant.

    Paper: Zhang, Corcodel, Zhao, "Bipedalism for Quadrupedal Robots: Versatile Loco-Manipulation through
    Risk-Adaptive Reinforcement Learning", https://arxiv.org/abs/2507.20382 (section III).
    Distributional PPO: Schneider et al., "Learning Risk-Aware Quadrupedal Locomotion using Distributional
    Reinforcement Learning", ICRA 2024.

    :param policy: The policy model to use (MlpPolicy, MultiInputPolicy, ...)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: The learning rate, it can be a function
        of the current progress remaining (from 1 to 0); with ``desired_kl``, the initial rate (a number)
    :param n_steps: The number of steps to run for each environment per update
        (i.e. rollout buffer size is n_steps * n_envs where n_envs is number of environment copies running in parallel)
        NOTE: n_steps * n_envs must be greater than 1 (because of the advantage normalization)
    :param batch_size: Minibatch size
    :param n_epochs: Number of epoch when optimizing the surrogate loss
    :param gamma: Discount factor
    :param gae_lambda: Factor for trade-off of bias vs variance for Generalized Advantage Estimator,
        also used for the quantile targets (TD(lambda) or SR(lambda))
    :param clip_range: Clipping parameter, it can be a function of the current progress
        remaining (from 1 to 0).
    :param clip_range_vf: Clipping parameter for the critic, it can be a function of the current progress
        remaining (from 1 to 0). Each predicted quantile is clipped around its value at collection time, the
        quantile version of PPO's value clipping. If None is passed (default), no clipping is done.
        IMPORTANT: this clipping depends on the reward scaling.
    :param normalize_advantage: Whether to normalize or not the advantage
    :param ent_coef: Entropy coefficient for the loss calculation
    :param vf_coef: Coefficient of the quantile (critic) loss in the total loss. The loss is summed over the
        predicted quantiles (QR-DQN / sb3-contrib convention), i.e. ``n_quantiles`` times eq. (3) of the paper.
        PPO's 0.5 is kept: the L1 quantile loss gives each quantile a gradient bounded by 1 whatever the return
        scale, and with it DPPO learns as PPO does on SB3's identity envs, CartPole and Pendulum at PPO's
        settings and budgets (``tests/test_dppo_parity.py``, ``tests/test_dppo_learning.py``).
    :param max_grad_norm: The maximum value for the gradient clipping
    :param clip_grad_separately: Clip the actor's and the critic's gradients to ``max_grad_norm`` each, so that the
        actor's step does not depend on the critic's loss scale (see ``sb3_dppo.common.gradient_clipping``); False
        (default): one norm over all parameters, as SB3 and rsl_rl
    :param use_sde: Whether to use generalized State Dependent Exploration (gSDE)
        instead of action noise exploration (default: False)
    :param sde_sample_freq: Sample a new noise matrix every n steps when using gSDE
        Default: -1 (only sample at the beginning of the rollout)
    :param rollout_buffer_class: Rollout buffer class to use, a ``QuantileRolloutBuffer`` subclass.
        If ``None``, it will be automatically selected.
    :param rollout_buffer_kwargs: Keyword arguments to pass to the rollout buffer on creation
        (``n_quantiles`` and ``target_mode`` are set by the algorithm)
    :param target_kl: Limit the KL divergence between updates,
        because the clipping is not enough to prevent large update
        see issue #213 (cf https://github.com/hill-a/stable-baselines/issues/213)
        By default, there is no limit on the kl div. With ``symmetry_augmentation``, the KL is measured on the
        collected samples only.
    :param desired_kl: With a value, the learning rate adapts before every minibatch step to keep the analytic
        KL between the rollout policy and the current one near it (rsl_rl and walk-these-ways, who use 0.01),
        measured on the minibatch's collected samples from the distribution parameters that the rollout buffer
        keeps and the loss's own forward pass, see ``sb3_dppo.common.adaptive_lr``. None (default) follows
        ``learning_rate``.
    :param critic_learning_rate: With ``desired_kl``, a fixed learning rate for the critic's own parameters
        (quantile head, critic MLP, critic features), so that the KL rule sets the actor's rate alone.
        None (default): one adapted rate for all, as rsl_rl.
    :param learning_rate_bounds: With ``desired_kl``, the range (low, high) the adapted rate stays in; rsl_rl's
        (1e-5, 1e-2) by default.
    :param symmetry_augmentation: A mirror ``f(observations, actions) -> (observations, actions)`` on NumPy
        batches, or its import path (``"go2_biped_env.symmetry.mirror_batch"``): every minibatch is trained
        together with its mirror image (rsl_rl's data augmentation), see ``sb3_dppo.common.symmetry``.
        None (default): no augmentation.
    :param n_quantiles: Number ``N`` of quantiles predicted by the critic (64 in the paper)
    :param risk_measure: Distortion risk measure defining ``V_alpha``: a name (``"wang"``, ``"neutral"``,
        ``"cvar"``, ``"cpw"``, ``"power"``) or a ``DistortionRiskMeasure`` instance
    :param alpha: Parameter of the risk measure (Wang's ``alpha``: > 0 risk-averse, < 0 risk-seeking,
        0 neutral; CVaR's ``eta``; ...). A plain attribute, read before every rollout, so it can be changed
        during training (see ``RiskAdaptiveCallback``); saved with the model.
    :param alpha_range: Risk as an input (Schneider et al.): ``(low, high)``, the range from which a
        ``RiskConditionedVecEnv`` around ``env`` draws each env's risk parameter per episode and appends it to the
        observations. Each sample's distorted value then uses its env's own parameter instead of ``alpha``, so one
        policy learns every attitude in the range and the parameter is chosen at deployment
        (``RiskConditionedVecEnv.set_alpha``). With symmetry augmentation, the parameter mirrors to itself.
        None (default): one ``alpha`` for all samples. Saved with the model.
    :param quantile_loss: Critic loss: ``"quantile"`` for the L1 quantile-regression loss (as in the paper)
        or ``"huber"`` for the quantile Huber loss of QR-DQN
    :param huber_kappa: Threshold of the quantile Huber loss (only used with ``quantile_loss="huber"``)
    :param target_mode: Quantile targets: ``"sr_lambda"`` (default: sample replacement SR(lambda), Nam et al. 2021,
        as in Schneider et al.'s DPPO) or ``"td_lambda"`` (quantile-wise TD(lambda), the default before issue 36),
        see ``QuantileRolloutBuffer``. TD(lambda) averages the n-step returns' sorted quantiles index by index,
        which keeps the mean but is not the lambda-mixture of their distributions: on one state with N(1, 1)
        rewards and gamma 0.99 its fixed point has a std of 5.2 for a true 7.09 (SR(lambda): 6.9,
        ``tests/test_dppo_buffers.py``), so CV comes out about 27 % low and a fixed ``alpha`` acts as about 0.73 of
        itself. A loaded model keeps the mode it was saved with.
    :param stats_window_size: Window size for the rollout logging, specifying the number of episodes to average
        the reported success rate, mean episode length, and mean reward over
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
        (see ``QuantileActorCriticPolicy``; ``n_quantiles`` is set by the algorithm)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages (such as device or wrappers used), 2 for
        debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run.
        Setting it to auto, the code will be run on the GPU if possible.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: QuantileActorCriticPolicy
    rollout_buffer: QuantileRolloutBuffer

    def __init__(
        self,
        policy: str | type[QuantileActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        clip_grad_separately: bool = False,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[QuantileRolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = None,
        desired_kl: float | None = None,
        critic_learning_rate: float | None = None,
        learning_rate_bounds: tuple[float, float] = DEFAULT_LEARNING_RATE_BOUNDS,
        symmetry_augmentation: Mirror | str | None = None,
        n_quantiles: int = 64,
        risk_measure: str | DistortionRiskMeasure = "wang",
        alpha: float = 0.0,
        alpha_range: tuple[float, float] | None = None,
        quantile_loss: str = "quantile",
        huber_kappa: float = 1.0,
        target_mode: str = "sr_lambda",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            device=device,
            seed=seed,
            _init_setup_model=False,
            supported_action_spaces=(spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary),
        )
        # Advantage normalization of a single sample gives NaN (SB3 issue #440)
        if normalize_advantage and batch_size <= 1:
            raise ValueError(f"batch_size must be greater than 1 to normalize advantages, got {batch_size}")
        if self.env is not None:
            rollout_size = self.env.num_envs * self.n_steps
            if normalize_advantage and rollout_size <= 1:
                raise ValueError(f"n_steps * n_envs must be greater than 1, got {rollout_size}")
            if rollout_size % batch_size > 0:
                warnings.warn(
                    f"The rollout size n_steps * n_envs = {rollout_size} is not a multiple of batch_size={batch_size}: "
                    f"the last mini-batch of every epoch has {rollout_size % batch_size} samples only.",
                    stacklevel=2,
                )
        if not (isinstance(n_quantiles, (int, np.integer)) and n_quantiles >= 1):
            raise ValueError(f"n_quantiles={n_quantiles!r} must be an integer >= 1")
        if not huber_kappa > 0:
            raise ValueError(f"huber_kappa={huber_kappa!r} must be > 0")
        if not (isinstance(n_epochs, int) and n_epochs >= 1):
            raise ValueError(f"n_epochs={n_epochs!r} must be an integer >= 1")
        if target_kl is not None and not target_kl > 0:
            raise ValueError(f"target_kl={target_kl!r} must be > 0, or None for no early stop")
        if quantile_loss not in QUANTILE_LOSSES:
            raise ValueError(f"Unknown quantile_loss {quantile_loss!r}, expected one of {QUANTILE_LOSSES}")
        if "n_quantiles" in self.policy_kwargs and self.policy_kwargs["n_quantiles"] != n_quantiles:
            raise ValueError("Set the number of quantiles with DPPO(n_quantiles=...), not in policy_kwargs")

        self.batch_size = batch_size
        self.n_epochs = n_epochs
        self.clip_range = clip_range
        self.clip_range_vf = clip_range_vf
        self.normalize_advantage = normalize_advantage
        self.target_kl = target_kl
        self.clip_grad_separately = clip_grad_separately
        self._check_desired_kl(desired_kl, learning_rate, critic_learning_rate, learning_rate_bounds)
        self.symmetry_augmentation = symmetry_augmentation
        self.n_quantiles = n_quantiles
        self.risk_measure = get_risk_measure(risk_measure)
        self.risk_measure.weights(n_quantiles, alpha)  # a bad (measure, alpha) pair fails here, not mid-training
        self.alpha = alpha
        self.alpha_range = None if alpha_range is None else check_alpha_range(alpha_range)
        self.quantile_loss = quantile_loss
        self.huber_kappa = huber_kappa
        self.target_mode = target_mode

        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        # DPPO.load(..., risk_measure="wang") sets the attribute directly, as a name
        self.risk_measure = get_risk_measure(self.risk_measure)
        # and a saved alpha_range comes back as a list
        self.alpha_range = None if self.alpha_range is None else check_alpha_range(self.alpha_range)
        self.policy_kwargs = {**self.policy_kwargs, "n_quantiles": self.n_quantiles}
        if self.rollout_buffer_class is None:
            is_dict = isinstance(self.observation_space, spaces.Dict)
            self.rollout_buffer_class = QuantileDictRolloutBuffer if is_dict else QuantileRolloutBuffer
        self.rollout_buffer_kwargs = {
            **self.rollout_buffer_kwargs,
            "n_quantiles": self.n_quantiles,
            "target_mode": self.target_mode,
        }
        super()._setup_model()
        self._setup_critic_learning_rate()
        self._setup_symmetry()
        self._check_risk_conditioning(self.env)
        self._per_env_weights = None if self.alpha_range is None else PerEnvRiskWeights(self.risk_measure, self.n_quantiles)

        # Initialize schedules for policy/critic clipping
        self.clip_range = FloatSchedule(self.clip_range)
        if self.clip_range_vf is not None:
            if isinstance(self.clip_range_vf, (float, int)) and self.clip_range_vf <= 0:
                raise ValueError("clip_range_vf must be positive, pass None to deactivate critic clipping")
            self.clip_range_vf = FloatSchedule(self.clip_range_vf)

    def _check_risk_conditioning(self, env: VecEnv | None) -> None:
        """With ``alpha_range``, the env must draw alpha from that range and show it (``RiskConditionedVecEnv``)."""
        if self.alpha_range is None or env is None:
            return
        conditioning = unwrap_vec_wrapper(env, RiskConditionedVecEnv)
        if conditioning is None:
            raise ValueError(
                f"alpha_range={self.alpha_range!r} needs an env wrapped in RiskConditionedVecEnv(env, "
                f"alpha_range={self.alpha_range!r}), which draws each env's alpha and appends it to the observations"
            )
        if conditioning.alpha_range != self.alpha_range:
            raise ValueError(f"alpha_range={self.alpha_range!r}, but the env draws alpha from {conditioning.alpha_range!r}")

    def observe_with_alpha(
        self, obs: dict[str, np.ndarray] | np.ndarray, alphas: np.ndarray, normalization: VecNormalize | None = None
    ) -> dict[str, np.ndarray] | np.ndarray:
        """A batch of raw env observations as this risk-conditioned model reads them at ``alphas`` (one per row):
        each row's alpha appended, then normalized by the run's frozen ``normalization`` where it has one (alpha too
        where the statistics cover it), for ``predict`` on envs that are not wrapped in ``RiskConditionedVecEnv``
        (a check or an evaluation in other envs)."""
        if self.alpha_range is None:
            raise ValueError("observe_with_alpha is for a risk-conditioned model (DPPO with alpha_range)")
        return conditioned_observations(obs, alphas, self.observation_space, normalization)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        self._check_risk_conditioning(self.env)

    def _observed_mirror(self, mirror: Mirror) -> Mirror:
        return mirror if self.alpha_range is None else alpha_preserving_mirror(mirror)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_per_env_weights"]

    def _risk_weights_now(self, env: VecEnv) -> th.Tensor | None:
        """Each env's weights for the alpha its current observation carries (risk conditioning), else None."""
        if self._per_env_weights is None:
            return None
        conditioning = unwrap_vec_wrapper(env, RiskConditionedVecEnv)
        assert conditioning is not None, "checked at set_env"
        return self._per_env_weights(conditioning.alphas).to(self.device)

    def _timeout_bootstrap_quantiles(self, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """
        Per-quantile bootstrap of truncated episodes (the distributional version of SB3's GH #633 fix).

        :return: ``gamma * theta(terminal_obs)`` for the environments truncated at this step, zero elsewhere,
            shape ``(n_envs, N)``
        """
        bootstrap_quantiles = np.zeros((len(dones), self.n_quantiles), dtype=np.float32)
        for idx, done in enumerate(dones):
            if done and infos[idx].get("terminal_observation") is not None and infos[idx].get("TimeLimit.truncated", False):
                terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                with th.no_grad():
                    terminal_quantiles = self.policy.predict_quantiles(terminal_obs)[0]  # type: ignore[arg-type]
                bootstrap_quantiles[idx] = self.gamma * terminal_quantiles.cpu().numpy()
        return bootstrap_quantiles

    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: QuantileRolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """
        Collect experiences using the current policy and fill a ``QuantileRolloutBuffer``,
        with the risk weights given by ``risk_measure`` and the current ``alpha``.

        :param env: The training environment
        :param callback: Callback that will be called at each step
            (and at the beginning and end of the rollout)
        :param rollout_buffer: Buffer to fill with rollouts
        :param n_rollout_steps: Number of experiences to collect per environment
        :return: True if function returned with at least `n_rollout_steps`
            collected, False if callback terminated rollout prematurely.
        """
        assert self._last_obs is not None, "No previous observation was provided"
        # Switch to eval mode (this affects batch norm / dropout)
        self.policy.set_training_mode(False)
        self.policy.set_risk_weights(self.risk_measure.weights(self.n_quantiles, self.alpha))

        n_steps = 0
        rollout_buffer.reset()
        # Sample new weights for the state dependent exploration
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)

        callback.on_rollout_start()

        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                # Sample a new noise matrix
                self.policy.reset_noise(env.num_envs)

            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                actions, values, log_probs, quantiles = self.policy.forward_with_quantiles(obs_tensor)
            risk_weights = self._risk_weights_now(env)  # each env's own alpha, read before the step changes it
            if risk_weights is not None:
                values = distorted_expectation(quantiles, risk_weights).unsqueeze(-1)
            actions = actions.cpu().numpy()

            # Rescale and perform action
            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    # Unscale the actions to match env bounds if they were squashed (scaled in [-1, 1])
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    # Clip the actions to avoid out of bound error, the Gaussian distribution is unbounded
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)

            new_obs, rewards, dones, infos = env.step(clipped_actions)

            self.num_timesteps += env.num_envs

            # Give access to local variables
            callback.update_locals(locals())
            if not callback.on_step():
                return False

            self._update_info_buffer(infos, dones)
            n_steps += 1

            if isinstance(self.action_space, spaces.Discrete):
                # Reshape in case of discrete action
                actions = actions.reshape(-1, 1)

            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                quantiles=quantiles,
                bootstrap_quantiles=self._timeout_bootstrap_quantiles(dones, infos),
                risk_weights=risk_weights,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones

        with th.no_grad():
            # Compute the quantiles of the last observations
            last_quantiles = self.policy.predict_quantiles(obs_as_tensor(new_obs, self.device))  # type: ignore[arg-type]
        last_weights = self._risk_weights_now(env)
        rollout_buffer.compute_returns_and_advantage(
            last_values=distorted_expectation(
                last_quantiles, self.policy.risk_weights if last_weights is None else last_weights
            ).unsqueeze(-1),
            dones=dones,
            last_quantiles=last_quantiles,
            risk_weights=self.policy.risk_weights if last_weights is None else None,
        )

        callback.update_locals(locals())

        callback.on_rollout_end()

        return True

    def train(self) -> None:
        """
        Update policy using the currently gathered rollout buffer.
        """
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        # Update optimizer learning rate
        self._update_learning_rate(self.policy.optimizer)
        # Compute current clip range
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        # Optional: clip range for the critic
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]
        huber_kappa = self.huber_kappa if self.quantile_loss == "huber" else None

        entropy_losses = []
        pg_losses, quantile_losses = [], []
        clip_fractions, mirror_clip_fractions = [], []

        continue_training = True
        # train for n_epochs epochs
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            # Do a complete pass on the rollout buffer
            for rollout_data in self._with_mirrors(self.rollout_buffer.get(self.batch_size)):
                actions = rollout_data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    # Convert discrete action from float to long
                    actions = rollout_data.actions.long().flatten()

                quantiles, log_prob, entropy = self.policy.evaluate_actions(rollout_data.observations, actions)
                if self.desired_kl is not None:
                    # the rate of this minibatch's step, from the distribution the forward pass just built
                    self._adapt_learning_rate(rollout_data.old_distribution, self.policy.action_dist)
                # Normalize advantage
                advantages = rollout_data.advantages
                # Normalization does not make sense if mini batchsize == 1, see GH issue #325
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

                # ratio between old and new policy, should be one at the first iteration
                ratio = th.exp(log_prob - rollout_data.old_log_prob)

                # clipped surrogate loss
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(policy_loss_1, policy_loss_2).mean()

                # Logging
                pg_losses.append(policy_loss.item())

                if self.clip_range_vf is None:
                    quantiles_pred = quantiles
                else:
                    # Clip the difference between the new and old quantiles (depends on the reward scaling)
                    quantiles_pred = rollout_data.old_quantiles + th.clamp(
                        quantiles - rollout_data.old_quantiles, -clip_range_vf, clip_range_vf
                    )
                # Quantile regression against the TD(lambda) / SR(lambda) target samples (the buffer sorted them)
                quantile_loss = quantile_regression_loss(
                    quantiles_pred, rollout_data.quantile_targets, huber_kappa, targets_sorted=True
                )
                quantile_losses.append(quantile_loss.item())

                # Entropy loss favor exploration
                if entropy is None:
                    # Approximate entropy when no analytical form
                    entropy_loss = -th.mean(-log_prob)
                else:
                    entropy_loss = -th.mean(entropy)

                entropy_losses.append(entropy_loss.item())

                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * quantile_loss

                # Approximate reverse KL divergence for early stopping (SB3 issue #417, http://joschu.net/blog/kl-approx.html)
                # and the clip fraction, on the collected samples: a mirror image's ratio is not 1 before any step
                approx_kl_div, clip_fraction, mirror_clip_fraction = self._policy_change(
                    log_prob, rollout_data.old_log_prob, clip_range
                )
                approx_kl_divs.append(approx_kl_div)
                clip_fractions.append(clip_fraction)
                mirror_clip_fractions.append(mirror_clip_fraction)

                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                # Optimization step
                self.policy.optimizer.zero_grad()
                loss.backward()
                # Clip grad norm: jointly, or the actor's and the critic's apart
                self._clip_gradients()
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        rollout_quantiles = self.rollout_buffer.quantiles
        explained_var = explained_variance(
            rollout_quantiles.mean(axis=-1).flatten(), self.rollout_buffer.quantile_targets.mean(axis=-1).flatten()
        )

        # Logs
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/quantile_loss", np.mean(quantile_losses))
        self.logger.record("train/value_mean", rollout_quantiles.mean())
        self.logger.record("train/value_distorted", self.rollout_buffer.values.mean())
        self.logger.record("train/quantile_spread", np.mean(rollout_quantiles.max(axis=-1) - rollout_quantiles.min(axis=-1)))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        if self._mirror is not None:
            self.logger.record("train/mirror_clip_fraction", np.mean(mirror_clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if self.clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)

    def learn(
        self: SelfDPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "DPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDPPO:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
