"""A batched SB3 VecEnv of Go2Biped-v0: N envs stepped in one multi-threaded MuJoCo call.

Physics runs in C through ``mujoco.rollout`` with a persistent thread pool; observations,
rewards and terminations are the vectorized code of :class:`~go2_biped_env.core.Go2BipedTask`
that the single env uses too. With the same seeds and actions it gives the same observations,
rewards and dones as N ``gymnasium.make("Go2Biped-v0")`` envs in a DummyVecEnv.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from go2_biped_env.core import Go2BipedTask, TaskSettings
from go2_biped_env.kinematics import RobotState, robot_state

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS  # time, qpos, qvel
_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED


class Go2BipedVecEnv(VecEnv):
    """N Go2Biped-v0 envs with SB3's auto-reset semantics (``terminal_observation``, ``TimeLimit.truncated``).

    Args:
        n_envs: number of envs.
        max_episode_steps: truncation, as the registered env's TimeLimit (1000 steps, 20 s).
        n_threads: physics threads; the core count by default.
        **settings: any keyword of :class:`~go2_biped_env.Go2BipedEnv` except rendering.
    """

    def __init__(self, n_envs: int, max_episode_steps: int = 1000, n_threads: int | None = None, **settings: Any) -> None:
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps={max_episode_steps!r} must be >= 1")
        self.settings = TaskSettings.from_kwargs(**settings)
        self.task = Go2BipedTask(n_envs, self.settings)
        self.max_episode_steps = max_episode_steps
        super().__init__(n_envs, self.settings.observation_space(), self.settings.action_space())
        model = self.task.models[0]
        self._n_threads = n_threads or os.cpu_count() or 1
        self._pool = rollout.Rollout(nthread=self._n_threads)
        self._thread_data = [mujoco.MjData(model) for _ in range(self._n_threads)]
        self._state = np.zeros((n_envs, mujoco.mj_stateSize(model, _STATE)))
        self._sensordata = np.zeros((n_envs, model.nsensordata))
        self._qpos = slice(1, 1 + model.nq)
        self._qvel = slice(1 + model.nq, 1 + model.nq + model.nv)
        # control = [ctrl (nu), xfrc_applied (nbody x 6)]; the forearm force is constant
        nstep = self.settings.n_substeps
        self._control = np.zeros((n_envs, nstep, model.nu + 6 * model.nbody))
        for body in self.task.layout.calf_bodies[:2]:
            start = model.nu + 6 * body
            self._control[:, :, start : start + 3] = self.task.forearm_force
        self._state_out = np.zeros((n_envs, nstep, self._state.shape[1]))
        self._sensordata_out = np.zeros((n_envs, nstep, model.nsensordata))
        self._base_force = slice(model.nu + 6 * self.task.layout.base_body, model.nu + 6 * self.task.layout.base_body + 3)
        self._actions = np.zeros((n_envs, 12))

    def _reset_env(self, index: int) -> None:
        self.task.reset(index)
        model, data = self.task.models[index], self.task.datas[index]
        mujoco.mj_getState(model, data, self._state[index], _STATE)
        self._sensordata[index] = data.sensordata

    def _current_state(self, envs: np.ndarray | slice = slice(None)) -> RobotState:
        return robot_state(
            self._state[envs, self._qpos],
            self._state[envs, self._qvel],
            self._sensordata[envs],
            self.task.layout,
            self.settings.upright_threshold,
        )

    def reset(self) -> VecEnvObs:
        for i in range(self.num_envs):
            if self._seeds[i] is not None:
                self.task.seed(i, self._seeds[i])
            self._reset_env(i)
            self.reset_infos[i] = {"command": self.task.command[i].copy()}
        self._reset_seeds()
        self._reset_options()
        return self.task.observe(self._current_state())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        targets, push = self.task.apply_action(self._actions)
        self._control[:, :, :12] = targets[:, None]
        self._control[:, :, self._base_force] = push[:, None]
        self._pool.rollout(
            self.task.models,
            self._thread_data,
            self._state,
            self._control,
            control_spec=_CONTROL,
            nstep=self.settings.n_substeps,
            state=self._state_out,
            sensordata=self._sensordata_out,
            skip_checks=True,
        )
        self._state[:] = self._state_out[:, -1]
        self._sensordata[:] = self._sensordata_out[:, -1]
        robot, rewards, terminated, infos = self.task.post_physics_step(
            self._state[:, self._qpos], self._state[:, self._qvel], self._sensordata
        )
        obs = self.task.observe(robot)
        truncated = (self.task.episode_step >= self.max_episode_steps) & ~terminated
        dones = terminated | truncated
        done_envs = np.flatnonzero(dones)
        for i in done_envs:
            infos[i]["terminal_observation"] = (
                {k: v[i].copy() for k, v in obs.items()} if isinstance(obs, dict) else obs[i].copy()
            )
            infos[i]["TimeLimit.truncated"] = bool(truncated[i])
            self._reset_env(i)
            self.reset_infos[i] = {"command": self.task.command[i].copy()}
        if len(done_envs):
            fresh = self.task.observe(self._current_state(done_envs), done_envs)
            if isinstance(obs, dict):
                for key in obs:
                    obs[key][done_envs] = fresh[key]
            else:
                obs[done_envs] = fresh
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self._pool.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Render mode (None) or a setting, the same for every env."""
        if attr_name == "render_mode":
            value = None
        elif hasattr(self.settings, attr_name):
            value = getattr(self.settings, attr_name)
        else:
            raise AttributeError(f"Go2BipedVecEnv has no env attribute {attr_name!r}")
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"Go2BipedVecEnv settings are fixed at construction; cannot set {attr_name!r}")

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Only ``set_command_velocity_scale(scale)``, as :meth:`Go2BipedEnv.set_command_velocity_scale`."""
        if method_name != "set_command_velocity_scale":
            raise AttributeError(f"Go2BipedVecEnv has no per-env method {method_name!r}")
        envs = np.atleast_1d(np.asarray(self._get_indices(indices), dtype=np.int64))
        self._set_command_velocity_scale(envs, *method_args, **method_kwargs)
        return [None for _ in envs]

    def _set_command_velocity_scale(self, envs: np.ndarray, scale: float) -> None:
        self.task.set_command_velocity_scale(scale, envs)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError(
            "Go2BipedVecEnv does not render; record videos with gymnasium.make('Go2Biped-v0', render_mode='rgb_array')"
        )


def make_go2_vec_env(n_envs: int, seed: int | None = None, **env_kwargs: Any) -> Go2BipedVecEnv:
    """A batched Go2Biped-v0 VecEnv of ``n_envs`` envs; ``seed`` seeds env i with ``seed + i``."""
    env = Go2BipedVecEnv(n_envs, **env_kwargs)
    if seed is not None:
        env.seed(seed)
    return env
