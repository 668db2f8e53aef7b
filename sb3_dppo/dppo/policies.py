"""Actor-critic policies whose critic predicts the quantiles of the return distribution."""

from collections.abc import Sequence
from functools import partial
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    MlpExtractor,
    NatureCNN,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_dppo.common.risk_measures import distorted_expectation


class QuantileActorCriticPolicy(ActorCriticPolicy):
    """
    PPO's actor-critic policy with a quantile critic: the value head outputs ``n_quantiles`` quantiles
    ``theta_i(s)`` at the levels ``tau_hat_i = (2i - 1) / (2N)`` instead of one value.

    The scalar "value" of the policy (``forward``, ``predict_values``) is the distorted expectation
    ``V_alpha(s) = sum_i w_i theta_(i)(s)`` with the weights in the ``risk_weights`` buffer, which the
    algorithm sets from its risk measure before each rollout (risk-neutral mean by default).

    The default network follows Zhang et al. (2025): separate ``[512, 256, 128]`` actor and critic MLPs
    with ELU activations (as in rsl_rl, on which the paper builds). Other parameters are those of
    ``stable_baselines3.common.policies.ActorCriticPolicy``.

    :param n_quantiles: Number ``N`` of quantiles predicted by the critic
    """

    risk_weights: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ELU,
        ortho_init: bool = True,
        use_sde: bool = False,
        log_std_init: float = 0.0,
        full_std: bool = True,
        use_expln: bool = False,
        squash_output: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_quantiles: int = 64,
    ):
        # Read by _build(), which runs inside the parent constructor
        self.n_quantiles = n_quantiles
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]) if net_arch is None else net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            use_sde=use_sde,
            log_std_init=log_std_init,
            full_std=full_std,
            use_expln=use_expln,
            squash_output=squash_output,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )
        self.register_buffer("risk_weights", th.full((n_quantiles,), 1.0 / n_quantiles, device=self.device))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(n_quantiles=self.n_quantiles, share_features_extractor=self.share_features_extractor)
        return data

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        # Replace the scalar value head by the quantile head, then rebuild the optimizer over the new parameters
        self.value_net = nn.Linear(self.mlp_extractor.latent_dim_vf, self.n_quantiles)
        if self.ortho_init:
            self.value_net.apply(partial(self.init_weights, gain=1))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def set_risk_weights(self, weights: th.Tensor) -> None:
        """
        :param weights: Weights of the sorted quantiles defining ``V_alpha``, shape ``(N,)``
        """
        self.risk_weights.copy_(weights)

    def _latents(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        features = self.extract_features(obs)
        if self.share_features_extractor:
            return self.mlp_extractor(features)
        pi_features, vf_features = features
        return self.mlp_extractor.forward_actor(pi_features), self.mlp_extractor.forward_critic(vf_features)

    def forward_with_quantiles(
        self, obs: PyTorchObs, deterministic: bool = False
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """
        One pass through actor and critic, as needed for collecting a rollout.

        :param obs: Observation
        :param deterministic: Whether to sample or use deterministic actions
        :return: actions, distorted values ``(batch, 1)``, log probabilities of the actions and
            the (unsorted) quantiles ``(batch, N)``
        """
        latent_pi, latent_vf = self._latents(obs)
        quantiles = self.value_net(latent_vf)
        values = distorted_expectation(quantiles, self.risk_weights).unsqueeze(-1)
        distribution = self._get_action_dist_from_latent(latent_pi)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        actions = actions.reshape((-1, *self.action_space.shape))  # type: ignore[misc]
        return actions, values, log_prob, quantiles

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:  # type: ignore[override]
        """
        :return: actions, distorted values and log probabilities of the actions (as ``ActorCriticPolicy``)
        """
        return self.forward_with_quantiles(obs, deterministic)[:3]

    def evaluate_actions(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """
        :param obs: Observation
        :param actions: Actions
        :return: the predicted quantiles ``(batch, N)`` (in place of PPO's values), log likelihood of the
            actions and entropy of the action distribution
        """
        latent_pi, latent_vf = self._latents(obs)
        distribution = self._get_action_dist_from_latent(latent_pi)
        return self.value_net(latent_vf), distribution.log_prob(actions), distribution.entropy()

    def predict_quantiles(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observation
        :return: The (unsorted) predicted quantiles, shape ``(batch, N)``
        """
        # BasePolicy's extract_features with the critic's extractor, as ActorCriticPolicy.predict_values does
        features = super(ActorCriticPolicy, self).extract_features(obs, self.vf_features_extractor)
        return self.value_net(self.mlp_extractor.forward_critic(features))

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observation
        :return: The distorted values ``V_alpha``, shape ``(batch, 1)``
        """
        return distorted_expectation(self.predict_quantiles(obs), self.risk_weights).unsqueeze(-1)


class AsymmetricMlpExtractor(MlpExtractor):
    """
    ``MlpExtractor`` whose actor and critic networks read features of different sizes.

    :param pi_feature_dim: Size of the actor features
    :param vf_feature_dim: Size of the critic features
    :param net_arch: Layer sizes, as for ``MlpExtractor``
    :param activation_fn: Activation function
    :param device: PyTorch device
    """

    def __init__(
        self,
        pi_feature_dim: int,
        vf_feature_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: th.device | str = "auto",
    ) -> None:
        super().__init__(pi_feature_dim, net_arch, activation_fn, device)
        self.value_net = MlpExtractor(vf_feature_dim, net_arch, activation_fn, device).value_net


#: ``actor_obs_keys`` default: ``["policy"]`` for a ``Dict`` with exactly the keys ``"policy"`` and ``"critic"``,
#: else None (SB3's multi-input policy).
AUTO = "auto"


def resolve_actor_obs_keys(
    observation_space: spaces.Dict, actor_obs_keys: Sequence[str] | str | None = AUTO, actor_obs_key: str | None = AUTO
) -> list[str] | None:
    """
    The keys the actor reads, in the order of the observation space; None for all keys (SB3's behaviour).

    :param observation_space: The ``Dict`` observation space
    :param actor_obs_keys: A list of keys, None, or :data:`AUTO` (``["policy"]`` for the ``"policy"``/``"critic"``
        layout, else None)
    :param actor_obs_key: The single-key form of earlier versions, kept for saved models and callers:
        ``actor_obs_key="k"`` is ``actor_obs_keys=["k"]`` and ``actor_obs_key=None`` is ``actor_obs_keys=None``
    """
    keys = list(observation_space.spaces)
    if actor_obs_key != AUTO:
        if actor_obs_keys != AUTO:
            raise ValueError(
                f"Pass actor_obs_keys={actor_obs_keys!r} or actor_obs_key={actor_obs_key!r}, not both "
                "(actor_obs_key='k' is actor_obs_keys=['k'])"
            )
        actor_obs_keys = None if actor_obs_key is None else [actor_obs_key]
    if actor_obs_keys == AUTO:
        return ["policy"] if set(keys) == {"policy", "critic"} else None
    if actor_obs_keys is None:
        return None
    if isinstance(actor_obs_keys, str) or not actor_obs_keys:
        raise ValueError(f"actor_obs_keys must be a non-empty list of observation keys or None, got {actor_obs_keys!r}")
    unknown = [key for key in actor_obs_keys if key not in keys]
    if unknown:
        raise ValueError(
            f"actor_obs_keys {unknown!r} are not observation keys (keys: {keys}); "
            "pass policy_kwargs=dict(actor_obs_keys=None) for an actor reading all keys"
        )
    if len(set(actor_obs_keys)) != len(actor_obs_keys):
        raise ValueError(f"actor_obs_keys {list(actor_obs_keys)!r} has repeated keys")
    return [key for key in keys if key in actor_obs_keys]


class AsymmetricActorMixin:
    """
    The asymmetric actor-critic of Zhang et al. (2025) for ``Dict`` observations: the actor reads only the
    keys ``actor_obs_keys`` while the critic reads all keys (e.g. privileged ``"critic"`` observations available
    in simulation only). Mixed into an ``ActorCriticPolicy`` subclass.

    :param actor_obs_keys: The keys read by the actor (a list), or ``None`` for an actor reading all keys
        (then the policy is the usual multi-input one). The default, ``"auto"``, picks ``["policy"]``
        when the observation has exactly the keys ``"policy"`` and ``"critic"`` (Go2Biped-v0 with
        ``privileged_obs``), and None for any other ``Dict``, as SB3's ``MultiInputPolicy``
    :param actor_obs_key: One key, the form of earlier versions (still read from saved models):
        ``actor_obs_key="k"`` is ``actor_obs_keys=["k"]``; give one of the two only
    :param features_extractor_class: Features extractor applied to the (sub-)dictionaries of observations
    :param share_features_extractor: Whether actor and critic share the features extractor;
        must be ``False`` with ``actor_obs_keys``
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        actor_obs_keys: Sequence[str] | str | None = AUTO,
        actor_obs_key: str | None = AUTO,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        share_features_extractor: bool | None = None,
        **kwargs: Any,
    ):
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(f"a multi-input policy needs a Dict observation space, got {observation_space}")
        self.actor_obs_keys = resolve_actor_obs_keys(observation_space, actor_obs_keys, actor_obs_key)
        if share_features_extractor is None:  # SB3's default for a symmetric actor, and what an asymmetric one needs
            share_features_extractor = self.actor_obs_keys is None
        if self.actor_obs_keys is not None and share_features_extractor:
            raise ValueError(
                f"An actor reading only actor_obs_keys={self.actor_obs_keys} needs share_features_extractor=False"
            )
        super().__init__(  # type: ignore[call-arg]
            observation_space,
            action_space,
            lr_schedule,
            features_extractor_class=features_extractor_class,
            share_features_extractor=share_features_extractor,
            **kwargs,
        )

    @property
    def actor_obs_key(self) -> str | None:
        """The actor's key when it reads exactly one, else None (the single-key attribute of earlier versions)."""
        return self.actor_obs_keys[0] if self.actor_obs_keys is not None and len(self.actor_obs_keys) == 1 else None

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data.update(actor_obs_keys=self.actor_obs_keys)
        return data

    def _build_mlp_extractor(self) -> None:
        if self.actor_obs_keys is None:
            super()._build_mlp_extractor()  # type: ignore[misc]
            return
        # The actor gets its own features extractor restricted to its keys (the critic keeps the full one).
        # CombinedExtractor only reads the keys of its space, so it can be fed the full observation dict.
        assert isinstance(self.observation_space, spaces.Dict)
        actor_space = spaces.Dict({key: self.observation_space[key] for key in self.actor_obs_keys})
        self.pi_features_extractor = self.features_extractor_class(actor_space, **self.features_extractor_kwargs)
        self.features_extractor = self.pi_features_extractor
        self.mlp_extractor = AsymmetricMlpExtractor(
            self.pi_features_extractor.features_dim,
            self.vf_features_extractor.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )


class MultiInputQuantileActorCriticPolicy(AsymmetricActorMixin, QuantileActorCriticPolicy):
    """Quantile actor-critic policy for ``Dict`` observations, asymmetric by default (see ``AsymmetricActorMixin``)."""


class AsymmetricActorCriticPolicy(AsymmetricActorMixin, ActorCriticPolicy):
    """SB3 PPO's policy with the same asymmetric actor-critic, so that PPO baselines can share the privileged
    critic: ``PPO(AsymmetricActorCriticPolicy, env)`` on a ``Dict`` observation with a ``"policy"`` key."""


class QuantileActorCriticCnnPolicy(QuantileActorCriticPolicy):
    """Quantile actor-critic policy for image observations: SB3's NatureCNN features extractor by default."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN,
        **kwargs: Any,
    ):
        super().__init__(
            observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )


MlpPolicy = QuantileActorCriticPolicy
CnnPolicy = QuantileActorCriticCnnPolicy
MultiInputPolicy = MultiInputQuantileActorCriticPolicy
