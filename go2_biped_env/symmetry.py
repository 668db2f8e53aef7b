"""Left-right symmetry of Go2Biped-v0: the mirror image of actions, actor observations and physics states.

The mirror is the reflection of the world in a vertical plane, y -> -y. It swaps the left and right
legs (FL <-> FR, RL <-> RR) and flips the sign of the hip (abduction) angles; thighs and calves keep
theirs. Vectors lose their y component's sign, and angular velocities (pseudovectors) the signs of x
and z. This holds in every frame the observations use: the mirror turns a yaw of psi into -psi, so a
heading-frame or body-frame vector mirrors as a world-frame one does. The gait clock moves by half a
period, since it tells RL from RR.

Data augmentation (rsl_rl's symmetry option, ``DPPO(symmetry_augmentation=...)``) trains on each
sample and its mirror image, :func:`mirror_batch`; see ``tests/test_symmetry.py`` for the identities
these maps satisfy.
"""

from __future__ import annotations

import numpy as np

from go2_biped_env.core import ACTOR_LAYOUTS, PAPER_OBS_DIM, PRIVILEGED_OBS_DIM, TaskSettings
from go2_biped_env.robot import LEGS

#: Joint order is LEGS x (hip, thigh, calf); the mirror takes each leg's joints from its mirror leg.
_MIRROR_LEG = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}
JOINT_PERMUTATION = np.array([3 * LEGS.index(_MIRROR_LEG[leg]) + k for leg in LEGS for k in range(3)])
JOINT_SIGNS = np.tile([-1.0, 1.0, 1.0], 4)
_VECTOR_SIGNS = np.array([1.0, -1.0, 1.0])  # a vector: y flips
_PSEUDOVECTOR_SIGNS = np.array([-1.0, 1.0, -1.0])  # an angular velocity: x and z flip
_COMMAND_SIGNS = np.array([1.0, -1.0, -1.0, 1.0, 1.0])  # vx, vy, wyaw, z^c, f^c
LEG_PERMUTATION = np.array([LEGS.index(_MIRROR_LEG[leg]) for leg in LEGS])
#: The privileged observation's signs (core.Go2BipedTask.privileged_observation): friction, restitution, added
#: mass, CoM shift (body frame), motor strength, Kp and Kd factors, gravity offset (world frame), base velocity
#: (heading frame), angular velocity (body frame), base height, push force and forearm force (world frame);
#: then the foot contacts, which swap legs.
_PRIVILEGED_SIGNS = np.concatenate(
    [
        [1.0, 1.0, 1.0],
        _VECTOR_SIGNS,
        [1.0, 1.0, 1.0],
        _VECTOR_SIGNS,
        _VECTOR_SIGNS,
        _PSEUDOVECTOR_SIGNS,
        [1.0],
        _VECTOR_SIGNS,
        _VECTOR_SIGNS,
    ]
)


def mirror_joints(values: np.ndarray) -> np.ndarray:
    """Per-joint values (..., 12) of the mirror image: legs swapped, hips negated. Also the actions'."""
    return values[..., JOINT_PERMUTATION] * JOINT_SIGNS


mirror_action = mirror_joints


def mirror_actor_observation(obs: np.ndarray, settings: TaskSettings) -> np.ndarray:
    """Actor observations (..., D) of the mirror image, for the layout of ``settings`` (gait clock, gyro, history:
    each frame mirrored)."""
    obs = np.asarray(obs)
    if obs.shape[-1] != settings.actor_obs_dim:
        raise ValueError(f"observation of size {obs.shape[-1]}, but these settings give {settings.actor_obs_dim}")
    frames = obs.reshape(*obs.shape[:-1], settings.obs_history, settings.actor_frame_dim)
    return _mirror_actor_frames(frames, settings).reshape(obs.shape)


def _mirror_actor_frames(obs: np.ndarray, settings: TaskSettings) -> np.ndarray:
    out = np.empty_like(obs)
    out[..., 0:12] = mirror_joints(obs[..., 0:12])  # joint positions minus the (symmetric) nominal pose
    out[..., 12:24] = mirror_joints(obs[..., 12:24])  # joint velocities
    out[..., 24:27] = obs[..., 24:27] * _VECTOR_SIGNS  # projected gravity
    out[..., 27:32] = obs[..., 27:32] * _COMMAND_SIGNS
    out[..., 32:44] = mirror_joints(obs[..., 32:44])  # last action
    index = PAPER_OBS_DIM
    if settings.gait_clock:  # half a period on: sin and cos change sign
        out[..., index : index + 2] = -obs[..., index : index + 2]
        index += 2
    if settings.imu_gyro:
        out[..., index : index + 3] = obs[..., index : index + 3] * _PSEUDOVECTOR_SIGNS
    return out


def mirror_privileged_observation(obs: np.ndarray) -> np.ndarray:
    """Privileged (critic) observations (..., 29) of the mirror image."""
    obs = np.asarray(obs)
    if obs.shape[-1] != PRIVILEGED_OBS_DIM:
        raise ValueError(f"privileged observation of size {obs.shape[-1]}, expected {PRIVILEGED_OBS_DIM}")
    n_signed = len(_PRIVILEGED_SIGNS)
    contacts = obs[..., n_signed:]
    return np.concatenate([obs[..., :n_signed] * _PRIVILEGED_SIGNS, contacts[..., LEG_PERMUTATION]], axis=-1)


def mirror_batch(
    observations: np.ndarray | dict[str, np.ndarray], actions: np.ndarray
) -> tuple[np.ndarray | dict[str, np.ndarray], np.ndarray]:
    """The mirror images of a batch of Go2Biped-v0 observations (an actor array, or the privileged layout's
    ``{"policy", "critic"}`` dict) and actions: the ``symmetry_augmentation`` of DPPO and sb3_dppo's PPO.

    The actor layout (gait clock, gyro, history) is read from the observation size: 44 to 49 per frame.
    """

    def actor(obs: np.ndarray) -> np.ndarray:
        size = np.shape(obs)[-1]
        if size not in ACTOR_LAYOUTS:
            raise ValueError(f"actor observation of size {size}: a Go2Biped-v0 layout has one of {sorted(ACTOR_LAYOUTS)}")
        clock, gyro, history = ACTOR_LAYOUTS[size]
        settings = TaskSettings.from_kwargs(gait_clock=clock, imu_gyro=gyro, obs_history=history)
        return mirror_actor_observation(obs, settings)

    if isinstance(observations, dict):
        if set(observations) != {"policy", "critic"}:
            raise ValueError(f"observation keys {sorted(observations)}: expected Go2Biped-v0's 'policy' and 'critic'")
        mirrored = {"policy": actor(observations["policy"]), "critic": mirror_privileged_observation(observations["critic"])}
    else:
        mirrored = actor(observations)
    return mirrored, mirror_action(np.asarray(actions))


def mirror_command(command: np.ndarray) -> np.ndarray:
    """A command (..., 5) of the mirror image: vy and wyaw change sign."""
    return np.asarray(command) * _COMMAND_SIGNS


def mirror_state(
    qpos: np.ndarray, qvel: np.ndarray, joint_qpos: np.ndarray, joint_qvel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The mirror image (qpos, qvel) of a Go2 physics state, free joint first (world-frame linear velocity,
    body-frame angular velocity, as MuJoCo's free joint has them)."""
    qpos, qvel = np.array(qpos, dtype=np.float64), np.array(qvel, dtype=np.float64)
    qpos[0:3] *= _VECTOR_SIGNS
    qpos[3:7] *= (1.0, -1.0, 1.0, -1.0)  # R -> M R M with M = diag(1, -1, 1)
    qpos[joint_qpos] = mirror_joints(qpos[joint_qpos])
    qvel[0:3] *= _VECTOR_SIGNS
    qvel[3:6] *= _PSEUDOVECTOR_SIGNS
    qvel[joint_qvel] = mirror_joints(qvel[joint_qvel])
    return qpos, qvel
