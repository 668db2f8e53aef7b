"""Go2Biped-v0 as a Gymnasium ``VectorEnv`` over the batched task, for Gymnasium's own vector API (CleanRL, skrl,
TorchRL): ``gymnasium.make_vec("Go2Biped-v0", num_envs=64)`` steps the N envs in one physics call instead of a
``SyncVectorEnv`` of N Python envs.

Its autoreset mode is Gymnasium's ``SAME_STEP``, the batched env's own: an episode that ends in a step is reset in
that step, which returns the new episode's first observation, and ``infos["final_obs"]`` / ``infos["final_info"]``
(masked by ``infos["_final_obs"]``) hold the last observation and info of the one that ended. With the same seeds
and actions it steps as ``SyncVectorEnv`` of ``gymnasium.make("Go2Biped-v0")`` envs in that mode.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from go2_biped_env.vec_env import Go2BipedVecEnv


class Go2BipedVectorEnv(VectorEnv):
    """N Go2Biped-v0 envs behind Gymnasium's ``VectorEnv`` interface (module docstring).

    Args:
        num_envs: number of envs.
        max_episode_steps: truncation, as the registered env's TimeLimit (1000 steps, 20 s).
        **kwargs: :class:`~go2_biped_env.vec_env.Go2BipedVecEnv`'s (``backend``, ``device``, ``n_threads``) and any
            keyword of :class:`~go2_biped_env.Go2BipedEnv` except rendering.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, max_episode_steps: int = 1000, **kwargs: Any) -> None:
        self.batched = Go2BipedVecEnv(num_envs, max_episode_steps=max_episode_steps, **kwargs)
        self.num_envs = num_envs
        self.single_observation_space = self.batched.observation_space
        self.single_action_space = self.batched.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Resets every env; an int ``seed`` seeds env i with ``seed + i``, as ``SyncVectorEnv`` does."""
        if isinstance(seed, int):
            self.batched.seed(seed)
        elif seed is not None:
            for i, s in enumerate(seed):
                if s is not None:
                    self.batched.task.seed(i, s)
        obs = self.batched.reset()
        infos: dict[str, Any] = {}
        for i, info in enumerate(self.batched.reset_infos):
            infos = self._add_info(infos, info, i)
        return obs, infos

    def step(self, actions: np.ndarray):
        obs, rewards, dones, step_infos = self.batched.step(np.asarray(actions))
        truncated = np.array([info.get("TimeLimit.truncated", False) for info in step_infos], dtype=bool)
        terminated = dones & ~truncated
        infos: dict[str, Any] = {}
        for i, info in enumerate(step_infos):
            info = dict(info)
            final_obs = info.pop("terminal_observation", None)
            info.pop("TimeLimit.truncated", None)
            if dones[i]:
                infos = self._add_info(infos, {"final_obs": final_obs, "final_info": info}, i)
                info = self.batched.reset_infos[i]
            infos = self._add_info(infos, info, i)
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        self.batched.close()
