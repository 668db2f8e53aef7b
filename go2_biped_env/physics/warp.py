"""The ``"warp"`` physics backend: MuJoCo Warp, the N envs as the worlds of one batched model.

The envs' randomized parameters (:data:`~go2_biped_env.randomization.MODEL_FIELDS` and gravity) are per-world
arrays of Warp's model, copied from the task's MjModels when they change. Warp computes in float32; the task
reads float64 copies. On a CUDA device the substeps of a control step run as one captured CUDA graph over
device buffers that stay in place, fed from and read into pinned host buffers; on Warp's CPU device (tests, not
speed) they run as plain kernel launches. Host buffers are written only between steps: :meth:`WarpPhysics.step`
copies them to the device first and synchronizes the device last.

Differences from C MuJoCo that this backend takes care of: Warp never auto-resets (``mjDSBL_AUTORESET`` is
cleared on its copy of the model; diverged physics shows as NaN, which ends the episode as in C), and its contact
and constraint buffers have a fixed size (:data:`CONTACTS_PER_WORLD`); an overflow raises rather than dropping
contacts silently.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from go2_biped_env import randomization as dr
from go2_biped_env.physics import STATE_SPEC

#: Contacts per world (MuJoCo Warp's ``nconmax``; the worlds share a pool of N times this). Twice the most that
#: one env had in 3000 control steps of random actions with pushes and crashes in C MuJoCo (14 with the
#: "accurate" preset, 24 with "fast"). Raise it before making the env if an overflow error says so.
CONTACTS_PER_WORLD = 48
#: Overflows of buffers, after which results are wrong; the solver's iteration limits are not among them.
CAPACITY_OVERFLOWS = mjw.OverflowType.ALL & ~(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS)
_GRAVITY = "opt.gravity"


def constraint_rows(model: mujoco.MjModel, contacts: int) -> int:
    """A bound on the constraint rows of one world (``njmax``): ``contacts`` contacts at the model's largest
    condim (``condim`` rows on an elliptic cone, ``2 (condim - 1)`` on a pyramidal one), one limit row per joint
    and one friction-loss row per dof."""
    condim = int(model.geom_condim.max())
    elliptic = model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    rows_per_contact = condim if elliptic or condim == 1 else 2 * (condim - 1)
    return contacts * rows_per_contact + model.njnt + model.nv


def _model_value(model: mujoco.MjModel, name: str) -> np.ndarray:
    return model.opt.gravity if name == _GRAVITY else getattr(model, name)


class _Buffer:
    """A device array and a host array of its shape and type (pinned for a CUDA device), copied either way."""

    def __init__(self, array: wp.array, pinned: bool) -> None:
        self.device = array
        self.host = wp.empty(array.shape, dtype=array.dtype, device="cpu", pinned=pinned)
        #: The host array as NumPy, without a copy.
        self.values = self.host.numpy()

    def upload(self) -> None:
        wp.copy(self.device, self.host)

    def download(self) -> None:
        wp.copy(self.host, self.device)


class WarpPhysics:
    """Steps the envs of ``models`` (the task's MjModels, one per env, of one compiled model) on ``device``."""

    def __init__(self, models: Sequence[mujoco.MjModel], n_substeps: int, device: str | None = None) -> None:
        try:
            self._device = wp.get_device(device)
        except ValueError as err:
            devices = [d.alias for d in wp.get_devices()]
            raise ValueError(f"device={device!r} is not a Warp device on this machine; it has {devices}") from err
        self._models = models
        self._n_substeps = n_substeps
        self._contacts_per_world = CONTACTS_PER_WORLD
        n_envs = len(models)
        template = copy.copy(models[0])
        template.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)  # Warp rejects the bit; it never resets
        with wp.ScopedDevice(self._device):
            try:
                self._m = mjw.put_model(template, batch_sizes={name: n_envs for name in dr.MODEL_FIELDS})
            except NotImplementedError as err:
                raise ValueError(f"MuJoCo Warp cannot step this model: {err}") from err
            self._m.opt.gravity = wp.zeros(n_envs, dtype=wp.vec3)
            self._m.opt.warn_overflow = 0  # overflows raise in step() instead of printing from kernels
            self._d = mjw.make_data(
                template,
                nworld=n_envs,
                nconmax=self._contacts_per_world,
                njmax=constraint_rows(template, self._contacts_per_world),
            )
            state = wp.zeros((n_envs, mujoco.mj_stateSize(template, STATE_SPEC)), dtype=float)
            reset = wp.zeros(n_envs, dtype=bool)
        pinned, m, d = self._device.is_cuda, self._m, self._d
        model_arrays = {name: getattr(m, name) for name in dr.MODEL_FIELDS} | {_GRAVITY: m.opt.gravity}
        self._model_in = {name: _Buffer(array, pinned) for name, array in model_arrays.items()}
        self._state_in, self._reset_in = _Buffer(state, pinned), _Buffer(reset, pinned)  # the envs set_state() set
        self._ctrl_in, self._xfrc_in = _Buffer(d.ctrl, pinned), _Buffer(d.xfrc_applied, pinned)
        self._outputs = [_Buffer(array, pinned) for array in (d.qpos, d.qvel, d.sensordata, d.overflow)]
        self._state_row = np.zeros(state.shape[1])
        self.qpos = np.zeros((n_envs, template.nq))
        self.qvel = np.zeros((n_envs, template.nv))
        self.sensordata = np.zeros((n_envs, template.nsensordata))
        self._models_changed = self._state_changed = False
        self.sync_models(np.arange(n_envs))
        self._graph = None
        if self._device.is_cuda:
            with wp.ScopedDevice(self._device), wp.ScopedCapture(device=self._device) as capture:
                self._control_step()
            self._graph = capture.graph

    def _control_step(self) -> None:
        self._d.qacc_warmstart.zero_()  # as mujoco.rollout starts each call
        for _ in range(self._n_substeps):
            mjw.step(self._m, self._d)

    def step(self, ctrl: np.ndarray, xfrc_applied: np.ndarray) -> None:
        self._ctrl_in.values[:] = ctrl
        self._xfrc_in.values[:] = xfrc_applied
        with wp.ScopedDevice(self._device):
            if self._models_changed:
                for buffer in self._model_in.values():
                    buffer.upload()
            if self._state_changed:
                self._state_in.upload()
                self._reset_in.upload()
                mjw.set_state(self._m, self._d, self._state_in.device, STATE_SPEC, active=self._reset_in.device)
            self._ctrl_in.upload()
            self._xfrc_in.upload()
            if self._graph is not None:
                wp.capture_launch(self._graph)
            else:
                self._control_step()
            for buffer in self._outputs:
                buffer.download()
            wp.synchronize_device(self._device)
        self._reset_in.values[:] = False
        self._models_changed = self._state_changed = False
        qpos, qvel, sensordata, overflow = (buffer.values for buffer in self._outputs)
        self._check_overflow(overflow)
        self.qpos[:], self.qvel[:], self.sensordata[:] = qpos, qvel, sensordata

    def _check_overflow(self, overflow: np.ndarray) -> None:
        flags = overflow & int(CAPACITY_OVERFLOWS)
        if not flags.any():
            return
        names = sorted(kind.name for kind in mjw.OverflowType if int(kind).bit_count() == 1 and np.any(flags & int(kind)))
        raise RuntimeError(
            f"MuJoCo Warp's buffers overflowed ({', '.join(names)}) in env(s) {np.flatnonzero(flags)[:10].tolist()}: "
            "contacts or constraint rows were dropped, so the physics is wrong from here on. Raise "
            f"go2_biped_env.physics.warp.CONTACTS_PER_WORLD (now {self._contacts_per_world}) before making the env."
        )

    def set_state(self, index: int, data: mujoco.MjData) -> None:
        mujoco.mj_getState(self._models[index], data, self._state_row, STATE_SPEC)
        self._state_in.values[index] = self._state_row
        self._reset_in.values[index] = True
        self._state_changed = True
        self.qpos[index], self.qvel[index], self.sensordata[index] = data.qpos, data.qvel, data.sensordata

    def sync_models(self, envs: np.ndarray) -> None:
        for name, buffer in self._model_in.items():
            for i in envs:
                buffer.values[i] = _model_value(self._models[i], name)
        self._models_changed = True

    def close(self) -> None:
        """Drops the CUDA graph; the device arrays go with this object."""
        self._graph = None
