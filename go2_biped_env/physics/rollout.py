"""The ``"mujoco"`` physics backend: C MuJoCo through ``mujoco.rollout``, on a persistent thread pool."""

from __future__ import annotations

import os
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import rollout

from go2_biped_env.physics import STATE_SPEC

_CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED


class RolloutPhysics:
    """Steps the task's own MjModels (so randomization needs no sync) from a state vector per env.

    ``mujoco.rollout`` sets each env's state, zeroes the warm start and runs ``n_substeps`` ``mj_step``
    with the controls of the step; ``n_threads`` defaults to the core count.
    """

    def __init__(self, models: Sequence[mujoco.MjModel], n_substeps: int, n_threads: int | None = None) -> None:
        model = models[0]
        n_envs = len(models)
        self._models = models
        self._n_substeps = n_substeps
        n_threads = n_threads or os.cpu_count() or 1
        self._pool = rollout.Rollout(nthread=n_threads)
        self._thread_data = [mujoco.MjData(model) for _ in range(n_threads)]
        self._state = np.zeros((n_envs, mujoco.mj_stateSize(model, STATE_SPEC)))  # time, qpos, qvel
        self.qpos = self._state[:, 1 : 1 + model.nq]
        self.qvel = self._state[:, 1 + model.nq : 1 + model.nq + model.nv]
        self.sensordata = np.zeros((n_envs, model.nsensordata))
        # control = [ctrl (nu), xfrc_applied (nbody x 6)] at every substep
        self._nu = model.nu
        self._control = np.zeros((n_envs, n_substeps, model.nu + 6 * model.nbody))
        self._state_out = np.zeros((n_envs, n_substeps, self._state.shape[1]))
        self._sensordata_out = np.zeros((n_envs, n_substeps, model.nsensordata))

    def step(self, ctrl: np.ndarray, xfrc_applied: np.ndarray) -> None:
        self._control[:, :, : self._nu] = ctrl[:, None]
        self._control[:, :, self._nu :] = xfrc_applied.reshape(len(xfrc_applied), 1, -1)
        self._pool.rollout(
            self._models,
            self._thread_data,
            self._state,
            self._control,
            control_spec=_CONTROL_SPEC,
            nstep=self._n_substeps,
            state=self._state_out,
            sensordata=self._sensordata_out,
            skip_checks=True,
        )
        self._state[:] = self._state_out[:, -1]
        self.sensordata[:] = self._sensordata_out[:, -1]

    def set_state(self, index: int, data: mujoco.MjData) -> None:
        mujoco.mj_getState(self._models[index], data, self._state[index], STATE_SPEC)
        self.sensordata[index] = data.sensordata

    def sync_models(self, envs: np.ndarray) -> None:
        """Nothing to do: this backend steps the task's MjModels themselves."""

    def close(self) -> None:
        self._pool.close()
