"""Go2Biped-v0 for rsl_rl (``rsl-rl-lib``): the batched env as an ``rsl_rl.env.VecEnv``, and the legged-gym PPO recipe.

Needs the ``rsl_rl`` extra (``pip install -e ".[rsl_rl]"``); the rest of go2_biped_env works without it.

    from go2_biped_env.rsl_rl import Go2RslRlVecEnv, make_runner, ppo_config
    from go2_biped_env.vec_env import make_go2_vec_env

    env = Go2RslRlVecEnv(make_go2_vec_env(64, seed=0, privileged_obs=True))
    runner = make_runner(env, ppo_config(env), log_dir="runs/rsl_rl")
    runner.learn(1000)

Observation groups: ``"policy"`` (the actor's observation) and, with ``privileged_obs``, ``"critic"``
(the privileged extras only); :func:`ppo_config` gives the actor ``["policy"]`` and the critic
``["policy", "critic"]``, the asymmetric split of the zoo YAMLs. The env's time limit arrives as
``extras["time_outs"]``, so that rsl_rl bootstraps those ends (from the value of the reset obs, as
legged_gym does: rsl_rl has no terminal observation).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

try:
    os.environ.setdefault("GIT_PYTHON_REFRESH", "quiet")  # rsl_rl's logger imports GitPython, which wants a git binary
    from rsl_rl.env import VecEnv
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"go2_biped_env.rsl_rl needs rsl-rl-lib ({error}); install the extra: pip install -e '.[rsl_rl]'"
    ) from error

import go2_biped_env
from go2_biped_env.core import TERMINATION_CAUSES
from go2_biped_env.vec_env import Go2BipedVecEnv

#: Initial policy std in action units: the zoo YAMLs' exp(-1.8) = 0.165, x action scale 1.5 rad = 0.25 rad,
#: legged_gym's exploration (init_noise_std 1.0 x its action scale 0.25 rad).
INIT_NOISE_STD = 0.165


class Go2RslRlVecEnv(VecEnv):
    """A :class:`~go2_biped_env.vec_env.Go2BipedVecEnv` as rsl_rl's VecEnv: torch tensors on the CPU, where
    MuJoCo runs (the runner moves them to its device).

    ``step`` returns dones = terminated or truncated (as long), ``extras["time_outs"]`` = truncated, and in
    ``extras["log"]`` the keys of :class:`go2_biped_env.sb3.Go2TrainingCallback` that the runner averages
    per iteration: ``go2/reward/<term>`` (weighted value per step), ``go2/upright_fraction``, and over the
    episodes that ended ``go2/termination_rate`` and ``go2/termination/<cause>``.

    Args:
        env: the batched env; resets it.
        command_velocity_scale: optional schedule, env steps so far (all envs) -> command velocity scale in
            [0, 1], applied at each step and logged as ``go2/command_velocity_scale`` (see :func:`linear_ramp`).
    """

    device = "cpu"

    def __init__(self, env: Go2BipedVecEnv, command_velocity_scale: Callable[[int], float] | None = None) -> None:
        if not isinstance(env, Go2BipedVecEnv):
            raise TypeError(f"env={env!r} must be a go2_biped_env.vec_env.Go2BipedVecEnv")
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.action_space.shape[0]
        self.max_episode_length = env.max_episode_steps
        self.cfg = env.settings
        self.command_velocity_scale = command_velocity_scale
        self.env_steps = 0
        self._apply_curriculum()
        self._obs = self._tensordict(env.reset())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Steps into each env's episode (a copy)."""
        return torch.as_tensor(self.env.task.episode_step.copy())

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        raise AttributeError(
            "Go2Biped's episode clock also times pushes, command resampling and the stand deadline; "
            "it cannot be set (use runner.learn(..., init_at_random_ep_len=False))"
        )

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict[str, Any]]:
        obs, rewards, dones, infos = self.env.step(actions.detach().cpu().numpy())
        self.env_steps += self.num_envs
        log = self._apply_curriculum()
        self._obs = self._tensordict(obs)
        truncated = np.array([bool(info.get("TimeLimit.truncated", False)) for info in infos])
        terms = infos[0]["reward_terms"].keys()
        values = np.array([[info["reward_terms"][name] for name in terms] for info in infos], dtype=np.float32)
        log.update({f"go2/reward/{name}": torch.from_numpy(values[:, j]) for j, name in enumerate(terms)})
        log["go2/upright_fraction"] = torch.tensor([info["is_upright"] for info in infos], dtype=torch.float32)
        ended = [infos[i]["termination"] for i in np.flatnonzero(dones)]
        if ended:  # one value per ended episode, so that the runner's mean is over episodes
            log["go2/termination_rate"] = torch.tensor([cause is not None for cause in ended], dtype=torch.float32)
            for cause in TERMINATION_CAUSES:
                log[f"go2/termination/{cause}"] = torch.tensor([c == cause for c in ended], dtype=torch.float32)
        extras = {"time_outs": torch.from_numpy(truncated), "log": log}
        return self._obs, torch.from_numpy(rewards), torch.from_numpy(dones.astype(np.int64)), extras

    def close(self) -> None:
        self.env.close()

    def _apply_curriculum(self) -> dict[str, Any]:
        if self.command_velocity_scale is None:
            return {}
        scale = self.command_velocity_scale(self.env_steps)
        self.env.env_method("set_command_velocity_scale", scale)
        return {"go2/command_velocity_scale": scale}

    def _tensordict(self, obs: np.ndarray | dict[str, np.ndarray]) -> TensorDict:
        groups = obs if isinstance(obs, dict) else {"policy": obs}
        return TensorDict({key: torch.from_numpy(value) for key, value in groups.items()}, batch_size=[self.num_envs])


def linear_ramp(start_scale: float, ramp_steps: int) -> Callable[[int], float]:
    """The zoo YAMLs' command curriculum: ``start_scale`` at step 0, 1 from ``ramp_steps`` env steps on, linear between."""
    if not 0.0 <= start_scale <= 1.0:
        raise ValueError(f"start_scale={start_scale!r} must be in [0, 1]")
    if ramp_steps < 1:
        raise ValueError(f"ramp_steps={ramp_steps!r} must be >= 1")
    return lambda steps: start_scale + (1.0 - start_scale) * min(1.0, steps / ramp_steps)


def ppo_config(
    env: Go2RslRlVecEnv,
    hidden_dims: tuple[int, ...] = (512, 256, 128),
    init_noise_std: float = INIT_NOISE_STD,
    entropy_coef: float = 0.01,
    learning_rate: float = 1e-3,
    num_steps_per_env: int = 24,
    save_interval: int = 50,
) -> dict[str, Any]:
    """``OnPolicyRunner``'s config: legged_gym's PPO (rsl_rl's locomotion default) with the paper's nets.

    5 epochs x 4 minibatches of ``num_steps_per_env`` (24) steps per env, KL-adaptive learning rate from
    1e-3 (desired KL 0.01), clip 0.2, gamma 0.99, lambda 0.95, value loss coefficient 1 (clipped), entropy
    coefficient 0.01, gradient norm 1; ELU nets; observations normalized (running mean and std), as the zoo
    YAMLs' VecNormalize. The std is learned in log space from ``init_noise_std`` in action units: relative steps,
    as legged_gym's scalar std from 1.0 (see :data:`INIT_NOISE_STD`). At that std a step of the mean weighs
    (1 / 0.165)^2 = 37 times more KL than at legged_gym's 1.0: the first minibatches at 1e-3 reach a KL near 3,
    and from then on the rate, adapted per minibatch, saws between its floor 1e-5 and 7.6e-5 (3e-5 on average).
    """
    if not (init_noise_std > 0 and math.isfinite(init_noise_std)):
        raise ValueError(f"init_noise_std={init_noise_std!r} must be a positive number")
    if not (num_steps_per_env >= 1 and save_interval >= 1):
        raise ValueError(f"num_steps_per_env={num_steps_per_env!r} and save_interval={save_interval!r} must be >= 1")
    critic_groups = ["policy", "critic"] if "critic" in env.get_observations().keys() else ["policy"]
    model = {"class_name": "MLPModel", "hidden_dims": list(hidden_dims), "activation": "elu", "obs_normalization": True}
    return {
        "num_steps_per_env": num_steps_per_env,
        "save_interval": save_interval,
        "obs_groups": {"actor": ["policy"], "critic": critic_groups},
        "actor": {
            **model,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": init_noise_std, "std_type": "log"},
        },
        "critic": model,
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": 5,
            "num_mini_batches": 4,
            "learning_rate": learning_rate,
            "schedule": "adaptive",
            "desired_kl": 0.01,
            "clip_param": 0.2,
            "gamma": 0.99,
            "lam": 0.95,
            "value_loss_coef": 1.0,
            "use_clipped_value_loss": True,
            "entropy_coef": entropy_coef,
            "max_grad_norm": 1.0,
        },
        "logger": "tensorboard",
    }


def make_runner(env: Go2RslRlVecEnv, train_cfg: dict[str, Any], log_dir: str | None, device: str = "cpu") -> OnPolicyRunner:
    """rsl_rl's ``OnPolicyRunner`` on ``env``; TensorBoard and ``model_<it>.pt`` under ``log_dir`` (none if None).

    The run's ``git/`` folder records this project's commit and diff (rsl_rl's own site-packages path could
    name whatever repository holds the virtual environment); outside a git checkout it records nothing.
    """
    runner = OnPolicyRunner(env, train_cfg, log_dir=log_dir, device=device)
    runner.logger.git_status_repos = [go2_biped_env.__file__]
    return runner
