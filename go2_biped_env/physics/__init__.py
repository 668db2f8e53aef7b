"""Physics backends of the batched env: what steps N envs' MuJoCo physics, behind one small interface.

:class:`~go2_biped_env.vec_env.Go2BipedVecEnv` keeps the task logic (:class:`~go2_biped_env.core.Go2BipedTask`:
actions, observations, rewards, terminations, resets, randomization) in one NumPy implementation and hands
the physics of a control step to a :class:`PhysicsBackend`:

- ``"mujoco"`` (:class:`~go2_biped_env.physics.rollout.RolloutPhysics`): C MuJoCo through ``mujoco.rollout``
  on a thread pool, stepping the task's own MjModels; the default.
- ``"warp"`` (:class:`~go2_biped_env.physics.warp.WarpPhysics`): MuJoCo Warp on a GPU (``device="cuda:0"``) or
  on Warp's CPU device (``device="cpu"``, for tests, not speed), with its own copy of the models; needs the
  ``gpu`` extra.

Neither backend recomputes the model's derived constants (``mj_setConst``, MuJoCo Warp's ``set_const``) after
randomization changes a mass or a centre of mass: ``body_subtreemass`` and the ``invweight0`` fields keep their
compiled values in both, as the C path always had, so that the backends step the same model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np

BACKENDS = ("mujoco", "warp")
#: The state a backend takes from an env's MjData after a reset: time, qpos, qvel, act (and plugin state).
STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)


class PhysicsBackend(Protocol):
    """Steps N envs one control step at a time; ``qpos`` (N, nq), ``qvel`` (N, nv) and ``sensordata``
    (N, nsensordata), float64, are the envs' state after the last step (or :meth:`set_state`)."""

    qpos: np.ndarray
    qvel: np.ndarray
    sensordata: np.ndarray

    def step(self, ctrl: np.ndarray, xfrc_applied: np.ndarray) -> None:
        """Advances every env by ``n_substeps`` physics steps, holding ``ctrl`` (N, nu) and ``xfrc_applied``
        (N, nbody, 6) constant; each control step starts the solver's warm start from zero."""

    def set_state(self, index: int, data: mujoco.MjData) -> None:
        """Env ``index`` goes on from the state (:data:`STATE_SPEC`) and the sensordata of ``data``, e.g. after a
        reset; the other envs are untouched."""

    def sync_models(self, envs: np.ndarray) -> None:
        """The MjModels of the envs ``envs`` changed (randomization, gravity): step them with their new
        parameters from now on."""

    def close(self) -> None:
        """Releases what the backend holds outside Python objects (threads, a CUDA graph)."""


def make_physics(
    backend: str, models: Sequence[mujoco.MjModel], n_substeps: int, device: str | None, n_threads: int | None
) -> PhysicsBackend:
    """The backend named ``backend`` for the envs of ``models`` (one MjModel per env, owned by the task).

    ``device`` is Warp's (``"cpu"``, ``"cuda:0"``; the default is Warp's preferred device); backend ``"mujoco"``
    runs on the CPU only, on ``n_threads`` threads (the core count by default).
    """
    if backend == "mujoco":
        if device not in (None, "cpu"):
            raise ValueError(f"device={device!r}: backend='mujoco' runs on the CPU; a GPU device needs backend='warp'")
        from go2_biped_env.physics.rollout import RolloutPhysics

        return RolloutPhysics(models, n_substeps, n_threads)
    if backend == "warp":
        try:
            from go2_biped_env.physics.warp import WarpPhysics
        except ImportError as err:
            raise ImportError(
                f"backend='warp' needs MuJoCo Warp ({err}); install the gpu extra: pip install -e \".[gpu]\""
            ) from err
        return WarpPhysics(models, n_substeps, device)
    raise ValueError(f"backend={backend!r} must be one of {BACKENDS}")
