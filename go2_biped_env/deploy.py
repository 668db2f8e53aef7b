"""A deployment-shaped 50 Hz MuJoCo loop running an exported ONNX policy from sensor readings only.

The loop is what runs on the robot, with MuJoCo in place of the hardware:

1. read the sensors: joint encoders (``jointpos``/``jointvel`` sensors) and the IMU (``framequat``
   and ``gyro`` sensors on the ``imu`` site); projected gravity comes from the IMU quaternion;
2. assemble the actor observation exactly as Go2Biped-v0 does (:mod:`go2_biped_env.core`): the
   policy's input size tells the layout, 44 (the paper's), 46 (with the gait clock), 47 (with the
   gyro) or 49 (both);
3. run the policy with onnxruntime (its latency is timed);
4. joint targets ``q* = q_nominal + scale * a`` (the env's :func:`~go2_biped_env.core.joint_targets`),
   tracked by the model's PD actuators (Kp 25, Kd 0.6, torque limits), for 4 physics steps of 5 ms.

The action scales and joint dynamics are those of the task version the policy was trained on. The robot
starts from the four-legged stand of its task version, at rest. ``scripts/deploy_sim.py`` runs it headless
and ``scripts/teleop.py`` in MuJoCo's viewer.

A risk-conditioned policy (an ``alpha`` input) runs at a fixed alpha, or at one that a rule sets at every step from
the exported critic's predicted quantiles (``alpha_rule``; ``deploy_sim.py --alpha cv`` passes the paper's eq. (8)).
The critic reads the privileged observation, which a robot does not measure: here it comes from the simulator's
ground truth, with the nominal domain parameters and no external forces, as the task assembles it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from go2_biped_env.commands import fixed_command
from go2_biped_env.core import (
    ACTOR_LAYOUTS,
    MAX_OBS_HISTORY,
    TASK_VERSION,
    TERMINATION_CAUSES,
    TaskSettings,
    action_scales,
    advance_gait_phase,
    assemble_actor_observation,
    assemble_privileged_observation,
    joint_targets,
    termination_causes,
)
from go2_biped_env.kinematics import quat_to_mat, robot_state
from go2_biped_env.randomization import DomainParams
from go2_biped_env.robot import JOINT_NAMES, NOMINAL_BASE_HEIGHT, NOMINAL_JOINT_POS, SensorLayout
from go2_biped_env.stance import settled_four_legged_stand

_ENCODER_POS, _ENCODER_VEL, _IMU_QUAT, _IMU_GYRO = "{joint}_encoder_pos", "{joint}_encoder_vel", "imu_quat", "imu_gyro"


def add_hardware_sensors(spec: mujoco.MjSpec) -> None:
    """Adds the robot's own sensors: an encoder (position, velocity) per joint, the IMU orientation and gyro."""
    joint, site = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
    for name in JOINT_NAMES:
        spec.add_sensor(
            name=_ENCODER_POS.format(joint=name), type=mujoco.mjtSensor.mjSENS_JOINTPOS, objtype=joint, objname=name
        )
        spec.add_sensor(
            name=_ENCODER_VEL.format(joint=name), type=mujoco.mjtSensor.mjSENS_JOINTVEL, objtype=joint, objname=name
        )
    spec.add_sensor(name=_IMU_QUAT, type=mujoco.mjtSensor.mjSENS_FRAMEQUAT, objtype=site, objname="imu")
    spec.add_sensor(name=_IMU_GYRO, type=mujoco.mjtSensor.mjSENS_GYRO, objtype=site, objname="imu")


class HardwareSensors:
    """Reads the encoders and the IMU of a model built with :func:`add_hardware_sensors`."""

    def __init__(self, model: mujoco.MjModel) -> None:
        def adr(name: str) -> int:
            return int(model.sensor_adr[model.sensor(name).id])

        self.joint_pos = np.array([adr(_ENCODER_POS.format(joint=name)) for name in JOINT_NAMES])
        self.joint_vel = np.array([adr(_ENCODER_VEL.format(joint=name)) for name in JOINT_NAMES])
        self.imu_quat = slice(adr(_IMU_QUAT), adr(_IMU_QUAT) + 4)
        self.imu_gyro = slice(adr(_IMU_GYRO), adr(_IMU_GYRO) + 3)
        # The IMU's mounting rotation in the base, to recover the base orientation from the IMU's.
        self._imu_in_base = model.site_quat[model.site("imu").id].copy()
        self._imu_to_base = np.zeros(4)
        mujoco.mju_negQuat(self._imu_to_base, self._imu_in_base)

    def projected_gravity(self, data: mujoco.MjData) -> np.ndarray:
        """Unit gravity direction in the base frame, from the IMU quaternion."""
        base_quat = np.zeros(4)
        mujoco.mju_mulQuat(base_quat, data.sensordata[self.imu_quat], self._imu_to_base)
        return -quat_to_mat(base_quat)[2, :]

    def base_angular_velocity(self, data: mujoco.MjData) -> np.ndarray:
        """Angular velocity of the base in its own frame [rad/s], from the IMU gyro."""
        rate = np.zeros(3)
        mujoco.mju_rotVecQuat(rate, data.sensordata[self.imu_gyro], self._imu_in_base)
        return rate

    def observation(
        self, data: mujoco.MjData, command: np.ndarray, last_action: np.ndarray, gait_phase: float | None, gyro: bool = False
    ) -> np.ndarray:
        """One frame of the actor observation (44 to 49,) of Go2Biped-v0 from the current sensor readings."""
        phase = None if gait_phase is None else np.array([gait_phase])
        rate = self.base_angular_velocity(data)[None] if gyro else None
        return assemble_actor_observation(
            data.sensordata[self.joint_pos][None],
            data.sensordata[self.joint_vel][None],
            self.projected_gravity(data)[None],
            command[None],
            last_action[None],
            phase,
            rate,
        )[0]


class OnnxPolicy:
    """An exported policy (:mod:`sb3_dppo.export`, ``scripts/export_policy.py``) on onnxruntime:
    observation (D,) -> action (12,); a risk-conditioned policy takes its risk parameter as a second input,
    ``alpha`` (:attr:`risk_input`)."""

    def __init__(self, path: str) -> None:
        import onnxruntime

        if not Path(path).is_file():
            raise FileNotFoundError(f"policy file {path!r} does not exist; export one with scripts/export_policy.py")
        self.session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
        inputs = self.session.get_inputs()
        self.input_name = inputs[0].name
        self.obs_dim = inputs[0].shape[-1]
        self.risk_input = any(entry.name == "alpha" for entry in inputs[1:])
        if self.obs_dim not in ACTOR_LAYOUTS:
            raise ValueError(
                f"{path!r} takes {self.obs_dim} inputs; a Go2Biped actor takes one of "
                f"{sorted(ACTOR_LAYOUTS)} (the paper's layout, with the gait clock, the gyro, or both, in 1 to "
                f"{MAX_OBS_HISTORY} frames)"
            )

    def __call__(self, obs: np.ndarray, alpha: float | None = None) -> np.ndarray:
        feed = {self.input_name: obs[None].astype(np.float32)}
        if self.risk_input:
            if alpha is None:
                raise ValueError("the policy is risk-conditioned: give its alpha (deploy_sim.py --alpha)")
            feed["alpha"] = np.array([[alpha]], dtype=np.float32)
        return self.session.run(None, feed)[0][0]


class OnnxCritic:
    """An exported quantile critic (:class:`sb3_dppo.export.QuantileCritic`, ``export_policy.py --critic``) on
    onnxruntime: the Go2's actor (``"policy"``) and privileged (``"critic"``) observations, and ``alpha`` -> the sorted
    predicted quantiles of the return (N,)."""

    def __init__(self, path: str) -> None:
        import onnxruntime

        if not Path(path).is_file():
            raise FileNotFoundError(f"critic file {path!r} does not exist; export one with export_policy.py --critic")
        self.session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
        self.input_names = [entry.name for entry in self.session.get_inputs()]
        if sorted(self.input_names) != ["alpha", "critic", "policy"]:
            raise ValueError(
                f"{path!r} takes the inputs {self.input_names}; the critic of a risk-conditioned Go2Biped DPPO with "
                "privileged observations takes 'policy', 'critic' and 'alpha'"
            )

    def __call__(self, actor_obs: np.ndarray, privileged_obs: np.ndarray, alpha: float) -> np.ndarray:
        feed = {
            "policy": actor_obs[None].astype(np.float32),
            "critic": privileged_obs[None].astype(np.float32),
            "alpha": np.array([[alpha]], dtype=np.float32),
        }
        return self.session.run(None, feed)[0][0]


#: A rule that sets alpha from one state's predicted quantiles: quantiles (N,) -> (alpha, CV).
AlphaRule = Callable[[np.ndarray], tuple[float, float]]


@dataclass(frozen=True)
class DeployReport:
    """Latency [ms] of the policy calls, tracking RMSE [m/s] of (vx, vy) in the heading frame and [rad/s] of the yaw
    rate (world z) against the commanded one, first fall; the wall time of a whole control step [ms] (sense, the
    critic and the rule if any, the policy, actuate, the physics); with an alpha rule, the alpha it set and the CV
    it read (median, min, max) and the critic's latency."""

    steps: int
    latency_median_ms: float
    latency_p99_ms: float
    tracking_rmse: float
    fell_at_step: int | None
    yaw_rate_rmse: float = float("nan")
    step_median_ms: float = float("nan")
    step_p99_ms: float = float("nan")
    alpha: tuple[float, float, float] | None = None
    cv: tuple[float, float, float] | None = None
    critic_latency_median_ms: float | None = None

    def summary(self) -> str:
        fall = "no fall" if self.fell_at_step is None else f"fell at step {self.fell_at_step}"
        text = (
            f"{self.steps} control steps: policy latency median {self.latency_median_ms:.3f} ms, "
            f"p99 {self.latency_p99_ms:.3f} ms; velocity tracking RMSE {self.tracking_rmse:.3f} m/s, "
            f"yaw rate RMSE {self.yaw_rate_rmse:.3f} rad/s; {fall}; a control step takes {self.step_median_ms:.2f} ms "
            f"(p99 {self.step_p99_ms:.2f}) of its 20 ms"
        )
        if self.alpha is not None and self.cv is not None:
            text += (
                f"\nalpha from the critic's CV: median {self.alpha[0]:.4f} (min {self.alpha[1]:.4f}, max "
                f"{self.alpha[2]:.4f}); CV median {self.cv[0]:.4f} (min {self.cv[1]:.4f}, max {self.cv[2]:.4f}); "
                f"critic latency median {self.critic_latency_median_ms:.3f} ms"
            )
        return text


class Deployment:
    """The simulated robot and its 50 Hz controller running an exported policy.

    Args:
        policy_path: ONNX file from ``scripts/export_policy.py``.
        robot_model: ``"primitive"``, ``"menagerie"`` or an MJCF path, as Go2Biped-v0's ``robot_model``.
        command: (vx, vy, wyaw) or (vx, vy, wyaw, z^c, f^c); :attr:`command` can change between steps.
        task_version: the Go2Biped-v0 version the policy trained on (action scales, joint dynamics).
        alpha: the risk parameter of a risk-conditioned policy (its ``alpha`` input); :attr:`alpha` can change
            between steps. A policy without that input refuses one. With ``alpha_rule``, the first step's critic
            reads this alpha.
        critic_path, alpha_rule: an exported critic of the same model and a rule that sets alpha from its predicted
            quantiles at every step, before the policy acts (the critic reads the alpha of the step before).
    """

    def __init__(
        self,
        policy_path: str,
        robot_model: str = "primitive",
        command: Sequence[float] = (0.0, 0.0, 0.0),
        task_version: int = TASK_VERSION,
        alpha: float | None = None,
        critic_path: str | None = None,
        alpha_rule: AlphaRule | None = None,
    ) -> None:
        # Kp 25, Kd 0.6, 5 ms x 4, action scales and joint dynamics of that version
        self.settings = TaskSettings.from_kwargs(robot_model=robot_model, task_version=task_version)
        self.model = self.settings.compile_robot(add_hardware_sensors)
        self.data = mujoco.MjData(self.model)
        self.sensors = HardwareSensors(self.model)
        self.layout = SensorLayout.from_model(self.model)  # ground truth, for the report only
        self.policy = OnnxPolicy(policy_path)
        if self.policy.risk_input == (alpha is None):
            raise ValueError(
                f"{policy_path!r} is risk-conditioned: give its alpha"
                if alpha is None
                else f"alpha={alpha!r}, but {policy_path!r} has no risk input"
            )
        if (critic_path is None) != (alpha_rule is None):
            raise ValueError("an alpha rule needs the critic it reads (critic_path), and a critic needs a rule")
        self.critic = None if critic_path is None else OnnxCritic(critic_path)
        self.alpha_rule = alpha_rule
        self.alpha = alpha
        self.cv = self.critic_latency = float("nan")  # the CV that the rule read last, and the critic's latency [s]
        # the privileged observation's domain entries: the nominal ones, as the task reports them with randomization off
        self.nominal_domain = DomainParams(friction=float(self.model.geom_friction[0, 0])).vector()[None]
        self.gait_clock, self.gyro, self.obs_history = ACTOR_LAYOUTS[self.policy.obs_dim]
        self.scales = action_scales(self.settings)
        self.command = fixed_command(command)
        self.reset()

    def reset(self) -> None:
        """The four-legged start of the policy's task version, at rest, facing world x: where the PD holds the nominal
        pose under gravity (version 2 on), or the nominal pose at the menagerie's home height (version 1)."""
        mujoco.mj_resetData(self.model, self.data)
        s = self.settings
        if s.settled_start:
            height, pitch, joints = settled_four_legged_stand(s.robot_model, s.kp, s.kd, s.sim_dt, s.joint_dynamics, s.physics)
            self.data.qpos[2], self.data.qpos[3:7] = height, pitch
            self.data.qpos[self.layout.joint_qpos] = joints
        else:
            self.data.qpos[2], self.data.qpos[3] = NOMINAL_BASE_HEIGHT, 1.0
            self.data.qpos[self.layout.joint_qpos] = NOMINAL_JOINT_POS
        self.data.ctrl[:] = NOMINAL_JOINT_POS
        mujoco.mj_forward(self.model, self.data)
        self.last_action = np.zeros(12)
        self.gait_phase = 0.0
        self.frames: np.ndarray | None = None  # the actor's last obs_history frames, newest first, as the task keeps them
        self.steps = 0
        self.has_stood = False  # whether this episode has been upright yet (the task's front-leg rule)

    def privileged_observation(self) -> np.ndarray:
        """The critic's privileged observation (29,) from the simulator's state: the nominal domain, no push, no
        forearm force (:func:`~go2_biped_env.core.assemble_privileged_observation`)."""
        d = self.data
        state = robot_state(d.qpos[None], d.qvel[None], d.sensordata[None], self.layout, self.settings.upright_threshold)
        return assemble_privileged_observation(self.nominal_domain, state, np.zeros((1, 3)), np.zeros((1, 3)))[0]

    def step(self) -> float:
        """One control step: sense, (the critic and the alpha rule,) infer, actuate, 4 physics steps. Returns the
        policy's latency [s]; the critic's is :attr:`critic_latency`."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)  # positions and velocities, and the sensors that read them, at the current state
        frame = self.sensors.observation(
            d, self.command, self.last_action, self.gait_phase if self.gait_clock else None, self.gyro
        )
        self.frames = np.tile(frame, (self.obs_history, 1)) if self.frames is None else np.vstack([frame, self.frames[:-1]])
        obs = self.frames.ravel()
        if self.critic is not None and self.alpha_rule is not None:
            start = time.perf_counter()
            quantiles = self.critic(obs, self.privileged_observation(), self.alpha)
            self.alpha, self.cv = self.alpha_rule(quantiles)
            self.critic_latency = time.perf_counter() - start
        start = time.perf_counter()
        action = self.policy(obs) if self.alpha is None else self.policy(obs, self.alpha)
        latency = time.perf_counter() - start
        self.last_action = np.clip(action.astype(np.float64), -1.0, 1.0)
        d.ctrl[:] = joint_targets(self.last_action, self.scales)
        mujoco.mj_step2(m, d)
        mujoco.mj_step(m, d, nstep=self.settings.n_substeps - 1)
        self.gait_phase = float(advance_gait_phase(self.gait_phase, self.command[4], self.settings.control_dt))
        self.steps += 1
        return latency

    def ground_truth_velocity_error(self) -> np.ndarray:
        """(vx, vy) in the heading frame and the yaw rate (world z) minus their command, from the simulator's state."""
        d = self.data
        state = robot_state(d.qpos[None], d.qvel[None], d.sensordata[None], self.layout, self.settings.upright_threshold)
        return np.append(state.lin_vel[0, :2], state.yaw_rate[0]) - self.command[:3]

    def termination(self) -> str | None:
        """The cause by which Go2Biped-v0 would end the episode now (its own rule, ground truth), or None."""
        d = self.data
        state = robot_state(d.qpos[None], d.qvel[None], d.sensordata[None], self.layout, self.settings.upright_threshold)
        self.has_stood = self.has_stood or bool(state.is_upright[0])
        elapsed_s = self.steps * self.settings.control_dt
        causes = termination_causes(state, self.settings, self.command[None], elapsed_s, has_stood=np.array([self.has_stood]))
        return next((name for name in TERMINATION_CAUSES if causes[name][0]), None)

    def run(self, steps: int, realtime: bool = False) -> DeployReport:
        """Runs ``steps`` control steps (paced at 50 Hz with ``realtime``) and reports."""
        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f"steps={steps!r} must be an integer >= 1")
        latencies, step_times, errors, fell_at = [], [], [], None
        alphas, cvs, critic_latencies = [], [], []
        next_tick = time.perf_counter()
        for k in range(steps):
            start = time.perf_counter()
            latencies.append(self.step())
            step_times.append(time.perf_counter() - start)
            if self.alpha_rule is not None:
                alphas.append(self.alpha)
                cvs.append(self.cv)
                critic_latencies.append(self.critic_latency)
            errors.append(self.ground_truth_velocity_error())
            if fell_at is None and self.termination() is not None:
                fell_at = k
            if realtime:
                next_tick += self.settings.control_dt
                time.sleep(max(0.0, next_tick - time.perf_counter()))
        latency_ms, step_ms = 1e3 * np.array(latencies), 1e3 * np.array(step_times)

        def spread(values: list[float]) -> tuple[float, float, float] | None:
            return (float(np.median(values)), float(np.min(values)), float(np.max(values))) if values else None

        return DeployReport(
            steps=steps,
            latency_median_ms=float(np.median(latency_ms)),
            latency_p99_ms=float(np.percentile(latency_ms, 99)),
            tracking_rmse=float(np.sqrt(np.mean(np.sum(np.square(np.asarray(errors)[:, :2]), axis=1)))),
            fell_at_step=fell_at,
            yaw_rate_rmse=float(np.sqrt(np.mean(np.square(np.asarray(errors)[:, 2])))),
            step_median_ms=float(np.median(step_ms)),
            step_p99_ms=float(np.percentile(step_ms, 99)),
            alpha=spread(alphas),
            cv=spread(cvs),
            critic_latency_median_ms=float(1e3 * np.median(critic_latencies)) if critic_latencies else None,
        )
