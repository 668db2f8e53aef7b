"""Risk as an input: every env draws its own Wang alpha, and the policy and critic read it with the observation.

Schneider et al. (ICRA 2024, rsl_rl's DPPO) give the policy its risk parameter as an input and resample it during
training, so that one policy spans risk-averse to risk-seeking behaviour and the level is chosen at deployment.
:class:`RiskConditionedVecEnv` is that input: a VecEnv wrapper that draws alpha per env from ``alpha_range`` at
every episode start (and, with ``resample_every``, every that many steps), and appends it to the observation (to a
``Box`` as its last entry; to every entry of a ``Dict``, so that an asymmetric actor and its critic both read it).
DPPO with the same ``alpha_range`` reads each env's alpha from the wrapper and distorts that env's values with it
(:func:`per_env_risk_weights`), so each sample's advantage uses its own alpha.

At deployment, :meth:`RiskConditionedVecEnv.set_alpha` fixes alpha (one value, or one per env); the observation
keeps the layout the policy trained on.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_dppo.common.risk_measures import DistortionRiskMeasure

Observations = np.ndarray | dict[str, np.ndarray]


def check_alpha_range(alpha_range: Any) -> tuple[float, float]:
    """``alpha_range`` as a ``(low, high)`` pair of floats with low <= high, or a ValueError that names it."""
    try:
        low, high = (float(value) for value in alpha_range)
    except (TypeError, ValueError) as error:
        raise ValueError(f"alpha_range={alpha_range!r} must be a pair (low, high) of numbers") from error
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise ValueError(f"alpha_range={alpha_range!r} must be finite with low <= high")
    return low, high


def alpha_argument(value: str) -> float | str:
    """A command line's ``--alpha``: a number, or ``cv``, eq. (8) online (``OnlineRiskRule``)."""
    if value == "cv":
        return value
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--alpha {value!r} must be a number or 'cv'") from None


def with_alpha_space(space: spaces.Space, alpha_range: tuple[float, float]) -> spaces.Space:
    """``space`` with one more entry, alpha in ``alpha_range``, at the end of a Box (of every Box of a Dict)."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: with_alpha_space(entry, alpha_range) for key, entry in space.spaces.items()})
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"risk conditioning appends alpha to flat Box observations, not to {space}")
    low = np.append(space.low, np.float32(alpha_range[0])).astype(space.dtype)
    high = np.append(space.high, np.float32(alpha_range[1])).astype(space.dtype)
    return spaces.Box(low, high, dtype=space.dtype)  # type: ignore[arg-type]


def append_alpha(obs: Observations, alphas: np.ndarray) -> Observations:
    """A batch of observations with each row's alpha appended (to every entry of a dict)."""
    if isinstance(obs, dict):
        return {key: append_alpha(entry, alphas) for key, entry in obs.items()}
    return np.concatenate([obs, alphas.reshape(-1, 1).astype(obs.dtype)], axis=-1)


def conditioned_observations(
    obs: Observations, alphas: np.ndarray, model_space: spaces.Space, normalization: VecNormalize | None = None
) -> Observations:
    """A batch of raw env observations as a risk-conditioned model reads them: each row's alpha appended, and
    normalized by the run's frozen ``normalization`` where it has one, in the run's order. Statistics over
    ``model_space`` (the model's observation space, alpha included) normalized alpha too (rl_zoo3 wraps the
    ``vec_env_wrapper`` in ``VecNormalize``); statistics over the env's own observations did not."""
    if normalization is None:
        return append_alpha(obs, alphas)
    if normalization.observation_space == model_space:
        return normalization.normalize_obs(append_alpha(obs, alphas))
    return append_alpha(normalization.normalize_obs(obs), alphas)


def strip_alpha(obs: Observations) -> tuple[Observations, np.ndarray]:
    """The observations without their alpha, and the alphas (those of the first entry of a dict)."""
    if isinstance(obs, dict):
        stripped = {key: entry[..., :-1] for key, entry in obs.items()}
        return stripped, next(iter(obs.values()))[..., -1]
    return obs[..., :-1], obs[..., -1]


def alpha_preserving_mirror(mirror: Callable[[Observations, np.ndarray], tuple[Observations, np.ndarray]]) -> Callable:
    """A symmetry mirror for observations with alpha appended: the mirror of the rest, with alpha unchanged (a
    mirrored state is as risky as the state)."""

    def mirrored(obs: Observations, actions: np.ndarray) -> tuple[Observations, np.ndarray]:
        if isinstance(obs, dict):  # each entry keeps its own alpha (they are equal in rollouts, not in every batch)
            mirrored_obs, mirrored_actions = mirror({key: entry[..., :-1] for key, entry in obs.items()}, actions)
            with_alphas = {key: np.concatenate([mirrored_obs[key], entry[..., -1:]], axis=-1) for key, entry in obs.items()}
            return with_alphas, mirrored_actions
        stripped, alphas = strip_alpha(obs)
        mirrored_obs, mirrored_actions = mirror(stripped, actions)
        return append_alpha(mirrored_obs, alphas), mirrored_actions

    return mirrored


class RiskConditionedVecEnv(VecEnvWrapper):
    """Draws a Wang alpha per env and appends it to the observations.

    :param venv: The envs (flat Box or Dict of flat Box observations)
    :param alpha_range: ``(low, high)``: alpha is drawn uniformly from it
    :param resample_every: Also draw a new alpha every that many steps of an episode (None: at episode starts
        only). A change within an episode makes the step before it bootstrap from the new alpha's value.
    :param observe: Append alpha to the observations (False gives the same draws to an algorithm that cannot see
        them: the control of a test, not a use)
    :param seed: Seed of the draws; ``seed()`` (which SB3 calls with the algorithm's seed) seeds them again
    """

    def __init__(
        self,
        venv: VecEnv,
        alpha_range: tuple[float, float],
        resample_every: int | None = None,
        observe: bool = True,
        seed: int | None = None,
    ) -> None:
        self.alpha_range = check_alpha_range(alpha_range)
        if resample_every is not None and (not isinstance(resample_every, int) or resample_every < 1):
            raise ValueError(f"resample_every={resample_every!r} must be a positive number of steps or None")
        self.resample_every = resample_every
        self.observe = observe
        space = with_alpha_space(venv.observation_space, self.alpha_range) if observe else venv.observation_space
        super().__init__(venv, observation_space=space)
        self._rng = np.random.default_rng(seed)
        self._fixed: np.ndarray | None = None
        self.alphas = self._draw(self.num_envs)
        self._episode_steps = np.zeros(self.num_envs, dtype=np.int64)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds the alpha draws and the wrapped envs, so that an algorithm's ``seed`` fixes the whole run."""
        self._rng = np.random.default_rng(seed)
        return self.venv.seed(seed)

    def _draw(self, n: int) -> np.ndarray:
        return self._rng.uniform(*self.alpha_range, size=n).astype(np.float32)

    def set_alpha(self, alpha: float | np.ndarray | None) -> None:
        """Fixes alpha (a number, or one per env) from now on, even outside ``alpha_range``; None draws again."""
        if alpha is None:
            self._fixed = None
            return
        fixed = np.broadcast_to(np.asarray(alpha, dtype=np.float32), (self.num_envs,)).copy()
        if not np.all(np.isfinite(fixed)):
            raise ValueError(f"alpha={alpha!r} must be finite")
        self._fixed = fixed
        self.alphas = fixed.copy()

    def _observed(self, obs: Observations) -> Observations:
        return append_alpha(obs, self.alphas) if self.observe else obs

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self.alphas = self._fixed.copy() if self._fixed is not None else self._draw(self.num_envs)
        self._episode_steps[:] = 0
        return self._observed(obs)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._episode_steps += 1
        for index in np.flatnonzero(dones):
            terminal = infos[index].get("terminal_observation")
            if terminal is not None and self.observe:  # the ended episode's last state, with that episode's alpha
                single = (
                    {key: value[None] for key, value in terminal.items()} if isinstance(terminal, dict) else terminal[None]
                )
                appended = append_alpha(single, self.alphas[index : index + 1])
                infos[index]["terminal_observation"] = (
                    {key: value[0] for key, value in appended.items()} if isinstance(appended, dict) else appended[0]
                )
        redraw = dones.copy()
        if self.resample_every is not None:
            redraw |= self._episode_steps % self.resample_every == 0
        self._episode_steps[dones] = 0
        if self._fixed is None and redraw.any():
            self.alphas[redraw] = self._draw(int(redraw.sum()))
        return self._observed(obs), rewards, dones, infos


class PerEnvRiskWeights:
    """The weights of each env's sorted quantiles for its own alpha, shape ``(n_envs, N)``, recomputed only for the
    envs whose alpha changed since the last call (an alpha lasts an episode)."""

    def __init__(self, measure: DistortionRiskMeasure, n_quantiles: int) -> None:
        self.measure = measure
        self.n_quantiles = n_quantiles
        self._alphas: np.ndarray | None = None
        self._weights: th.Tensor | None = None

    def __call__(self, alphas: np.ndarray) -> th.Tensor:
        if self._alphas is None or self._weights is None or self._alphas.shape != alphas.shape:
            changed = np.arange(len(alphas))
            self._weights = th.empty(len(alphas), self.n_quantiles)
        else:
            changed = np.flatnonzero(alphas != self._alphas)
        for index in changed:
            self._weights[index] = self.measure.weights(self.n_quantiles, float(alphas[index]))
        self._alphas = alphas.copy()
        return self._weights.clone()
