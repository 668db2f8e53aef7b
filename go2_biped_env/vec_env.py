"""A batched SB3 VecEnv of Go2Biped-v0: N envs whose physics steps in one call to a physics backend.

The physics backend (:mod:`go2_biped_env.physics`) is C MuJoCo through ``mujoco.rollout`` with a persistent
thread pool (``backend="mujoco"``, the default) or MuJoCo Warp on a GPU (``backend="warp"``); observations,
rewards and terminations are the vectorized code of :class:`~go2_biped_env.core.Go2BipedTask` that the single
env uses too. With the same seeds and actions the ``"mujoco"`` backend gives the same observations, rewards and
dones as N ``gymnasium.make("Go2Biped-v0")`` envs in a DummyVecEnv; ``"warp"`` agrees with it to float32
precision.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from go2_biped_env.core import Go2BipedTask, TaskSettings
from go2_biped_env.kinematics import RobotState, robot_state
from go2_biped_env.physics import make_physics


class Go2BipedVecEnv(VecEnv):
    """N Go2Biped-v0 envs with SB3's auto-reset semantics (``terminal_observation``, ``TimeLimit.truncated``).

    Args:
        n_envs: number of envs.
        max_episode_steps: truncation, as the registered env's TimeLimit (1000 steps, 20 s).
        n_threads: physics threads of backend ``"mujoco"``; the core count by default.
        backend: ``"mujoco"`` (C MuJoCo on the CPU) or ``"warp"`` (MuJoCo Warp, the ``gpu`` extra).
        device: Warp's device for backend ``"warp"``: ``"cuda:0"`` (speed) or ``"cpu"`` (tests); Warp's
            preferred device by default.
        **settings: any keyword of :class:`~go2_biped_env.Go2BipedEnv` except rendering.
    """

    def __init__(
        self,
        n_envs: int,
        max_episode_steps: int = 1000,
        n_threads: int | None = None,
        backend: str = "mujoco",
        device: str | None = None,
        **settings: Any,
    ) -> None:
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps={max_episode_steps!r} must be >= 1")
        self._created_with, self._physics_options = dict(settings), (backend, device, n_threads)
        #: The keyword settings of the task as it runs now: those it was created with, and a stage's (``configure``).
        self.env_kwargs: dict[str, Any] = dict(settings)
        self.settings = TaskSettings.from_kwargs(**settings)
        self.task = Go2BipedTask(n_envs, self.settings)
        self.max_episode_steps = max_episode_steps
        super().__init__(n_envs, self.settings.observation_space(), self.settings.action_space())
        self._build_physics()
        self._actions = np.zeros((n_envs, 12))

    def _build_physics(self) -> None:
        backend, device, n_threads = self._physics_options
        #: The physics of the N envs (:class:`~go2_biped_env.physics.PhysicsBackend`).
        self.physics = make_physics(backend, self.task.models, self.settings.n_substeps, device, n_threads)
        # applied forces, set every step: the pushes on the base and the forearm force on the front calves
        self._xfrc_applied = np.zeros((self.num_envs, self.task.models[0].nbody, 6))

    def configure(self, **overrides: Any) -> None:
        """A staged curriculum's hook (``sb3_dppo.EnvStages``): the task rebuilt from the settings this env was
        created with, updated by ``overrides`` as keywords would update them (so each stage is relative to the
        creation settings, not to the stage before). The spaces must stay the same. Each env keeps its random
        stream and draws its start kind anew; the training hooks (command velocity and randomization scales, balance
        assist) keep their values. Every env must be reset after it, as a new episode."""
        env_kwargs = {**self._created_with, **overrides}
        settings = TaskSettings.from_kwargs(**env_kwargs)
        if settings.observation_space() != self.observation_space or settings.action_space() != self.action_space:
            raise ValueError(f"configure({overrides!r}) changes the observation or action space; a stage may not")
        old = self.task
        self.physics.close()
        self.settings, self.task, self.env_kwargs = settings, Go2BipedTask(self.num_envs, settings), env_kwargs
        for i, rng in enumerate(old.rngs):
            self.task.set_rng(i, rng)
        self.task.command_velocity_scale[:] = old.command_velocity_scale
        self.task.randomization_scale[:] = old.randomization_scale
        self.task.balance_assist[:] = old.balance_assist
        self._build_physics()

    def _reset_env(self, index: int) -> None:
        self.task.reset(index)
        self.physics.set_state(index, self.task.datas[index])

    def _current_state(self, envs: np.ndarray | slice = slice(None)) -> RobotState:
        physics = self.physics
        return robot_state(
            physics.qpos[envs], physics.qvel[envs], physics.sensordata[envs], self.task.layout, self.settings.upright_threshold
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
        self._xfrc_applied[:, self.task.layout.base_body, :3] = push
        self._xfrc_applied[:, self.task.layout.calf_bodies[:2], :3] = self.task.acting_forearm_force[:, None, :]
        changed = np.flatnonzero(self.task.model_changed)
        if len(changed):
            self.physics.sync_models(changed)
            self.task.model_changed[changed] = False
        physics = self.physics
        physics.step(targets, self._xfrc_applied)
        robot, rewards, terminated, infos = self.task.post_physics_step(physics.qpos, physics.qvel, physics.sensordata)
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
        self.physics.close()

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
        """Only the training hooks ``set_command_velocity_scale(scale)``, ``set_randomization_scale(scale)`` and
        ``set_balance_assist(stiffness)``, as
        :class:`Go2BipedEnv`'s, and ``configure(**settings)``, which rebuilds all envs at once (indices None)."""
        if method_name == "configure":
            if indices is not None or method_args:
                raise ValueError("configure takes keyword settings only and acts on every env (indices=None)")
            self.configure(**method_kwargs)
            return [None for _ in range(self.num_envs)]
        methods = {
            "set_command_velocity_scale": self.task.set_command_velocity_scale,
            "set_randomization_scale": self.task.set_randomization_scale,
            "set_balance_assist": self.task.set_balance_assist,
        }
        if method_name not in methods:
            raise AttributeError(f"Go2BipedVecEnv has no per-env method {method_name!r}; it has {sorted(methods)}")
        envs = np.atleast_1d(np.asarray(self._get_indices(indices), dtype=np.int64))
        methods[method_name](*method_args, envs=envs, **method_kwargs)
        return [None for _ in envs]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError(
            "Go2BipedVecEnv does not render; record videos with gymnasium.make('Go2Biped-v0', render_mode='rgb_array')"
        )


def make_go2_vec_env(n_envs: int, seed: int | None = None, **env_kwargs: Any) -> Go2BipedVecEnv:
    """A batched Go2Biped-v0 VecEnv of ``n_envs`` envs; ``seed`` seeds env i with ``seed + i``.

    ``env_kwargs`` are :class:`Go2BipedVecEnv`'s, e.g. ``backend="warp", device="cuda:0"``.
    """
    env = Go2BipedVecEnv(n_envs, **env_kwargs)
    if seed is not None:
        env.seed(seed)
    return env
