"""Symmetry data augmentation (rsl_rl's), for SB3's on-policy algorithms.

With a mirror function ``mirror(observations, actions) -> (observations, actions)``, every minibatch of
the update is trained together with its mirror image: the mirrored observations and actions, with the
same advantages, returns (or quantile targets), old values and old log-probabilities, as rsl_rl does.
A minibatch thus holds ``2 * batch_size`` samples, and the number of gradient steps is unchanged.

A mirrored sample's ratio is then ``pi(a'|s') / pi_old(a|s)``: it is 1 before any update only for a policy that
is itself symmetric. A trained Go2 policy is symmetric to about 0.1-0.2 of its small std per joint, and that is
enough to put half to three quarters of its mirrored samples outside the clip range before the first step
(RESULTS.md, issue 13).
So DPPO measures the policy's change (``train/clip_fraction``, ``train/approx_kl`` and with it the ``target_kl``
early stop) on the collected samples alone, and logs the mirrored ones' as ``train/mirror_clip_fraction``, an
index of the policy's asymmetry; ``sb3_dppo.PPO`` logs the same. Its early stop is SB3's, which cannot tell the two
halves apart, so it refuses ``target_kl`` together with the augmentation.

The mirror function works on NumPy arrays (a dict of them for Dict observations) of the environment's
own observations, so that it knows nothing of the algorithm: with ``VecNormalize``, the minibatch is
unnormalized before the mirror and normalized again after it, with the current statistics, so a mirror
need not commute with the normalization. It is given as a callable or as an import path
(``"package.module.function"``), which is what the zoo YAMLs name; ``go2_biped_env.symmetry.mirror_batch``
is the Go2's.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterable
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import unwrap_vec_normalize

from sb3_dppo.common.imports import import_object

Observations = np.ndarray | dict[str, np.ndarray]
Mirror = Callable[[Observations, np.ndarray], tuple[Observations, np.ndarray]]


def resolve_mirror(mirror: Mirror | str) -> Mirror:
    """A mirror function, or the one an import path ``"package.module.function"`` names."""
    if callable(mirror):
        return mirror
    function = import_object(mirror, "symmetry_augmentation")
    if not callable(function):
        raise ValueError(f"symmetry_augmentation={mirror!r} is not callable")
    return function


def check_mirror(mirror: Mirror, observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Fails with a clear message unless ``mirror`` keeps shapes and is an involution on samples of the spaces."""
    observations = _batch(observation_space)
    actions = np.stack([action_space.sample() for _ in range(4)]).astype(np.float32).reshape(4, -1)
    mirrored_obs, mirrored_actions = mirror(observations, actions)
    twice_obs, twice_actions = mirror(mirrored_obs, mirrored_actions)
    for name, given, once, twice in _leaves(observations, mirrored_obs, twice_obs, actions, mirrored_actions, twice_actions):
        if np.shape(once) != np.shape(given):
            raise ValueError(f"the symmetry mirror turns {name} of shape {np.shape(given)} into {np.shape(once)}")
        if not np.allclose(twice, given, atol=1e-5):
            raise ValueError(f"the symmetry mirror applied twice does not give back the {name}: not a mirror")


def _batch(space: spaces.Space) -> Observations:
    samples = [space.sample() for _ in range(4)]
    if isinstance(space, spaces.Dict):
        return {key: np.stack([s[key] for s in samples]).astype(np.float32) for key in space.spaces}
    return np.stack(samples).astype(np.float32)


def _leaves(
    obs: Observations,
    once: Observations,
    twice: Observations,
    actions: np.ndarray,
    once_actions: np.ndarray,
    twice_actions: np.ndarray,
) -> list[tuple[str, Any, Any, Any]]:
    if isinstance(obs, dict):
        if not isinstance(once, dict) or set(once) != set(obs) or set(twice) != set(obs):
            raise ValueError(f"the symmetry mirror must return observations with the keys {sorted(obs)}")
        leaves = [(f"observations[{key!r}]", obs[key], once[key], twice[key]) for key in obs]
    else:
        leaves = [("observations", obs, once, twice)]
    return [*leaves, ("actions", actions, once_actions, twice_actions)]


class SymmetryAugmentation:
    """Mixin for an SB3 on-policy algorithm: with ``symmetry_augmentation`` set, :meth:`_with_mirrors` turns the
    rollout buffer's minibatches into minibatches with their mirror images appended."""

    symmetry_augmentation: Mirror | str | None
    _mirror: Mirror | None

    def _setup_symmetry(self) -> None:
        self._mirror = None
        if self.symmetry_augmentation is not None:
            self._mirror = self._observed_mirror(resolve_mirror(self.symmetry_augmentation))
            check_mirror(self._mirror, self.observation_space, self.action_space)  # type: ignore[attr-defined]

    def _observed_mirror(self, mirror: Mirror) -> Mirror:
        """The mirror of the observations as the policy sees them (an algorithm that adds inputs extends it)."""
        return mirror

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_mirror"]  # type: ignore[misc]

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        if self.symmetry_augmentation is not None and self._mirror is None:
            raise RuntimeError(
                f"symmetry_augmentation={self.symmetry_augmentation!r} was not imported: the model was loaded from safe "
                "files without allow_imports=True; load it with allow_imports=True (or give the mirror in "
                "custom_objects) to train on"
            )
        return super()._setup_learn(*args, **kwargs)  # type: ignore[misc]

    def _n_collected(self, n_samples: int) -> int:
        """How many of a minibatch's ``n_samples`` were collected: the first half when augmenting, else all."""
        return n_samples // 2 if self._mirror is not None else n_samples

    def _policy_change(self, log_prob: th.Tensor, old_log_prob: th.Tensor, clip_range: float) -> tuple[float, float, float]:
        """How far the policy has moved on a minibatch: SB3's approximate KL and clip fraction, both on the collected
        samples; and the clip fraction of their mirror images (nan without augmentation), which the policy's
        asymmetry sets."""
        with th.no_grad():
            log_ratio = log_prob - old_log_prob
            clipped = (th.abs(th.exp(log_ratio) - 1) > clip_range).float()
            n_collected = self._n_collected(len(log_ratio))
            collected = log_ratio[:n_collected]
            approx_kl = th.mean(th.exp(collected) - 1 - collected).item()
            mirrored = th.mean(clipped[n_collected:]).item() if n_collected < len(clipped) else float("nan")
        return approx_kl, th.mean(clipped[:n_collected]).item(), mirrored

    def _with_mirrors(self, minibatches: Iterable[NamedTuple]) -> Generator[NamedTuple, None, None]:
        """Each minibatch, with its mirror image appended when augmenting."""
        for samples in minibatches:
            yield samples if self._mirror is None else self._augmented(samples)

    def _augmented(self, samples: NamedTuple) -> NamedTuple:
        normalizer = unwrap_vec_normalize(self.get_env()) if self.get_env() is not None else None  # type: ignore[attr-defined]
        normalize_obs = normalizer is not None and normalizer.norm_obs
        observations = _to_numpy(samples.observations)  # type: ignore[attr-defined]
        actions = samples.actions.cpu().numpy()  # type: ignore[attr-defined]
        if normalize_obs:
            observations = normalizer.unnormalize_obs(observations)
        mirrored_obs, mirrored_actions = self._mirror(observations, actions)  # type: ignore[misc]
        if normalize_obs:
            mirrored_obs = normalizer.normalize_obs(mirrored_obs)
        device = self.device  # type: ignore[attr-defined]
        fields = {}
        for name, value in samples._asdict().items():
            if name == "observations":
                mirrored = _to_tensor(mirrored_obs, device)
                fields[name] = (
                    {key: th.cat([value[key], mirrored[key]]) for key in value}
                    if isinstance(value, dict)
                    else th.cat([value, mirrored])
                )
            elif name == "actions":
                fields[name] = th.cat(
                    [value, th.as_tensor(mirrored_actions, dtype=value.dtype, device=device).reshape(value.shape)]
                )
            else:
                fields[name] = th.cat([value, value])
        return type(samples)(**fields)


def _to_numpy(observations: th.Tensor | dict[str, th.Tensor]) -> Observations:
    if isinstance(observations, dict):
        return {key: value.cpu().numpy() for key, value in observations.items()}
    return observations.cpu().numpy()


def _to_tensor(observations: Observations, device: th.device) -> th.Tensor | dict[str, th.Tensor]:
    if isinstance(observations, dict):
        return {key: th.as_tensor(np.asarray(value), dtype=th.float32, device=device) for key, value in observations.items()}
    return th.as_tensor(np.asarray(observations), dtype=th.float32, device=device)
