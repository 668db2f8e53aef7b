"""Loco-manipulation scenarios of the paper's section V-D (Fig. 6): cart pushing, obstacle probing, payload.

Each scenario is Go2Biped-v0 plus scene elements, built through the :meth:`Go2BipedEnv.build_scene
<go2_biped_env.Go2BipedEnv.build_scene>` extension point, with the same observation and action
spaces, so one trained policy runs in all of them unchanged. At every reset the scene is placed
in front of the robot, along its heading (see :mod:`go2_biped_env.kinematics`), and every step
adds the scenario's metrics to ``info``. A run is a success when the episode is not terminated
early (a crash); :func:`run_scenario_episodes` runs K episodes of a policy and returns the metrics.

Scenario defaults that differ from Go2Biped-v0 (:data:`SCENARIO_DEFAULTS`): episodes start upright
(``upright_start_fraction=1``), with the fixed command "walk forward at 0.3 m/s", without domain
randomization and without random pushes. Any of them, and every other Go2Biped-v0 keyword,
can be passed; a passed keyword replaces the default as a whole. A trained run's scenario env is
:func:`scenario_env_kwargs`: its task as it trained (task version, observations, rewards), with these defaults on top
of its training curriculum.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from go2_biped_env.evaluation import tracking_metrics, trained_env_kwargs
from go2_biped_env.go2_biped import Go2BipedEnv

SCENARIO_DEFAULTS: Mapping[str, Any] = {
    "upright_start_fraction": 1.0,
    "command": (0.3, 0.0, 0.0),
    "randomization": {"enabled": False},
    "perturbations": {"push_force_max": 0.0},
}
PAYLOAD_MASS_RANGE = (0.5, 3.0)  # kg, paper-scale loads for the 15 kg Go2

# Cart figures (m, kg): a flat chassis on four wheels, with two posts holding a handle bar at its
# rear edge, the edge that faces the robot.
_CART_HALF_LENGTH, _CART_HALF_WIDTH, _CHASSIS_HALF_THICKNESS = 0.25, 0.2, 0.02
_WHEEL_RADIUS, _WHEEL_HALF_WIDTH, _WHEEL_MASS = 0.05, 0.015, 0.1
_HANDLE_RADIUS, _POST_HALF_SIDE, _HANDLE_PARTS_MASS = 0.015, 0.01, 0.1
_CART_FIXTURES_MASS = 4 * _WHEEL_MASS + 3 * _HANDLE_PARTS_MASS  # wheels, two posts and the bar
_OBSTACLE_HALF_THICKNESS = 0.05
_Z_ONTO_Y = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # rotates a cylinder's axis from z onto y


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r} must be a finite number > 0")


def _yaw_quat(heading: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the yaw that turns world x onto the unit ``heading`` (2,)."""
    yaw = math.atan2(heading[1], heading[0])
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def scenario_env_kwargs(recorded: Mapping[str, Any] | None, **overrides: Any) -> dict[str, Any]:
    """The scenario env of a trained run: the settings it trained on (``trained_env_kwargs`` of its ``config.yml``)
    with :data:`SCENARIO_DEFAULTS` in place of its training starts, command, randomization and pushes, then
    ``overrides``."""
    return {**trained_env_kwargs(recorded), **SCENARIO_DEFAULTS, **overrides}


class ScenarioEnv(Go2BipedEnv):
    """Go2Biped-v0 with scene elements placed in front of the robot at each reset and metrics in ``info``.

    Subclasses implement :meth:`build_scene`, and where they need them :meth:`place_scene`,
    :meth:`scene_info` and :meth:`episode_metrics`. Every step's ``info`` has ``"success"``
    (the episode has not crashed) besides Go2Biped-v0's entries (``"tracking_error"``: heading-frame
    vx, vy minus their command).
    """

    def __init__(self, render_mode: str | None = None, width: int = 640, height: int = 480, **settings: Any) -> None:
        super().__init__(render_mode=render_mode, width=width, height=height, **{**SCENARIO_DEFAULTS, **settings})

    def place_scene(self, base_xy: np.ndarray, heading: np.ndarray) -> None:
        """Places the scene for a new episode, given the robot's base position (2,) and unit heading (2,)."""

    def scene_info(self) -> dict[str, Any]:
        """The scenario's entries of this step's ``info``."""
        return {}

    def episode_metrics(self, infos: Sequence[Mapping[str, Any]]) -> dict[str, float]:
        """Scenario metrics of one episode from its steps' ``info`` dicts (the reset's excluded)."""
        return {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = super().reset(seed=seed, options=options)
        state = self._read_state()
        self.place_scene(self.data.qpos[0:2].copy(), state.heading[0].copy())
        mujoco.mj_forward(self.model, self.data)
        return obs, {**info, "success": True, **self.scene_info()}

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, {**info, "success": not terminated, **self.scene_info()}


class CartPushEnv(ScenarioEnv):
    """Go2BipedCart-v0: a wheeled cart in front of the robot, its handle bar at forearm height, to push.

    The cart is a free body after the robot (a chassis box on four wheel cylinders on hinge joints,
    and a handle bar across two posts at its rear edge). At reset its handle is ``cart_distance``
    ahead of the base along the heading, across the walking direction.

    ``info["cart_displacement"]``: how far [m] the cart has moved along the robot's heading at reset.

    Args:
        cart_mass: total mass of the cart [kg] (> 0.7, the wheels and handle weigh 0.7).
        handle_height: height of the handle bar's axis above the floor [m].
        cart_distance: horizontal distance from the base to the handle bar's axis at reset [m].
        wheel_damping: rolling resistance of each wheel's hinge [N m s/rad].
        **settings: Go2Biped-v0's keywords (see :class:`~go2_biped_env.Go2BipedEnv`).
    """

    def __init__(
        self,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        *,
        cart_mass: float = 5.0,
        handle_height: float = 0.55,
        cart_distance: float = 0.3,
        wheel_damping: float = 0.001,
        **settings: Any,
    ) -> None:
        if not (isinstance(cart_mass, (int, float)) and math.isfinite(cart_mass) and cart_mass > _CART_FIXTURES_MASS):
            raise ValueError(
                f"cart_mass={cart_mass!r} must be a finite number > {_CART_FIXTURES_MASS:g} kg (the wheels and handle)"
            )
        for name, value in (("handle_height", handle_height), ("cart_distance", cart_distance)):
            _check_positive(name, value)
        if handle_height <= 2 * _WHEEL_RADIUS + 2 * _CHASSIS_HALF_THICKNESS:
            raise ValueError(
                f"handle_height={handle_height!r} must be above the chassis "
                f"({2 * _WHEEL_RADIUS + 2 * _CHASSIS_HALF_THICKNESS:g} m)"
            )
        if not wheel_damping >= 0:
            raise ValueError(f"wheel_damping={wheel_damping!r} must be >= 0")
        self.cart_mass, self.handle_height = float(cart_mass), float(handle_height)
        self.cart_distance, self.wheel_damping = float(cart_distance), float(wheel_damping)
        super().__init__(render_mode=render_mode, width=width, height=height, **settings)
        joint = self.model.joint("cart_root")
        self._cart_qpos = slice(int(joint.qposadr[0]), int(joint.qposadr[0]) + 7)
        self._cart_start = np.zeros(2)
        self._push_direction = np.array([1.0, 0.0])

    def build_scene(self, spec: mujoco.MjSpec) -> None:
        box, cyl, capsule = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE
        rgba = (0.8, 0.45, 0.1, 1.0)
        # Body origin: the chassis centre at axle height; x points away from the robot.
        cart = spec.worldbody.add_body(name="cart", pos=(0, 0, _WHEEL_RADIUS))
        cart.add_freejoint(name="cart_root")
        chassis_mass = self.cart_mass - _CART_FIXTURES_MASS
        cart.add_geom(
            name="cart_chassis",
            type=box,
            pos=(0, 0, _CHASSIS_HALF_THICKNESS),
            mass=chassis_mass,
            rgba=rgba,
            size=(_CART_HALF_LENGTH, _CART_HALF_WIDTH, _CHASSIS_HALF_THICKNESS),
        )
        bar_z = self.handle_height - _WHEEL_RADIUS
        post_bottom = 2 * _CHASSIS_HALF_THICKNESS
        post_half_height = 0.5 * (bar_z - post_bottom)
        for side, y in (("left", _CART_HALF_WIDTH - _POST_HALF_SIDE), ("right", -_CART_HALF_WIDTH + _POST_HALF_SIDE)):
            cart.add_geom(
                name=f"cart_post_{side}",
                type=box,
                mass=_HANDLE_PARTS_MASS,
                rgba=rgba,
                pos=(-_CART_HALF_LENGTH, y, post_bottom + post_half_height),
                size=(_POST_HALF_SIDE, _POST_HALF_SIDE, post_half_height),
            )
        cart.add_geom(
            name="cart_handle",
            type=capsule,
            pos=(-_CART_HALF_LENGTH, 0, bar_z),
            quat=_Z_ONTO_Y,
            size=(_HANDLE_RADIUS, _CART_HALF_WIDTH, 0),
            mass=_HANDLE_PARTS_MASS,
            rgba=rgba,
        )
        wheel_x, wheel_y = _CART_HALF_LENGTH - _WHEEL_RADIUS, _CART_HALF_WIDTH + _WHEEL_HALF_WIDTH
        for name, x, y in (
            ("fl", wheel_x, wheel_y),
            ("fr", wheel_x, -wheel_y),
            ("rl", -wheel_x, wheel_y),
            ("rr", -wheel_x, -wheel_y),
        ):
            wheel = cart.add_body(name=f"cart_wheel_{name}", pos=(x, y, 0))
            wheel.add_joint(
                name=f"cart_wheel_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=(0, 1, 0), damping=self.wheel_damping
            )
            wheel.add_geom(
                name=f"cart_wheel_{name}",
                type=cyl,
                size=(_WHEEL_RADIUS, _WHEEL_HALF_WIDTH, 0),
                quat=_Z_ONTO_Y,
                mass=_WHEEL_MASS,
                rgba=(0.1, 0.1, 0.1, 1.0),
            )

    def place_scene(self, base_xy: np.ndarray, heading: np.ndarray) -> None:
        centre = base_xy + (self.cart_distance + _CART_HALF_LENGTH) * heading
        self.data.qpos[self._cart_qpos] = [*centre, _WHEEL_RADIUS, *_yaw_quat(heading)]
        self._cart_start, self._push_direction = centre, heading

    @property
    def cart_displacement(self) -> float:
        """Signed distance [m] the cart has moved along the robot's heading at reset."""
        return float((self.data.qpos[self._cart_qpos][:2] - self._cart_start) @ self._push_direction)

    def scene_info(self) -> dict[str, Any]:
        return {"cart_displacement": self.cart_displacement}

    def episode_metrics(self, infos: Sequence[Mapping[str, Any]]) -> dict[str, float]:
        return {"cart_displacement": float(infos[-1]["cart_displacement"]) if infos else 0.0}


class ObstacleProbeEnv(ScenarioEnv):
    """Go2BipedProbe-v0: a fixed wall across the path, which the front legs run into and probe.

    The wall is a mocap box (immovable, placed at each reset), its near face ``obstacle_distance``
    ahead of the base. A contact sensor (``data="force"``, ``reduce="netforce"``) measures the net
    force of all robot-wall contacts: ``info["obstacle_force"]`` (3,), the force [N] on the wall in
    the world frame, and ``info["obstacle_force_norm"]`` its magnitude. Success: no fall despite it.

    Args:
        obstacle_distance: horizontal distance from the base to the wall's near face at reset [m].
        obstacle_height: height of the wall [m].
        obstacle_width: width of the wall across the path [m].
        **settings: Go2Biped-v0's keywords (see :class:`~go2_biped_env.Go2BipedEnv`).
    """

    def __init__(
        self,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        *,
        obstacle_distance: float = 0.45,
        obstacle_height: float = 0.8,
        obstacle_width: float = 1.0,
        **settings: Any,
    ) -> None:
        for name, value in (
            ("obstacle_distance", obstacle_distance),
            ("obstacle_height", obstacle_height),
            ("obstacle_width", obstacle_width),
        ):
            _check_positive(name, value)
        self.obstacle_distance, self.obstacle_height = float(obstacle_distance), float(obstacle_height)
        self.obstacle_width = float(obstacle_width)
        super().__init__(render_mode=render_mode, width=width, height=height, **settings)
        self._mocap = int(self.model.body("obstacle").mocapid[0])
        sensor = self.model.sensor("obstacle_force")
        self._force = slice(int(sensor.adr[0]), int(sensor.adr[0]) + 3)

    def build_scene(self, spec: mujoco.MjSpec) -> None:
        wall = spec.worldbody.add_body(name="obstacle", mocap=True, pos=(0, 0, 0.5 * self.obstacle_height))
        wall.add_geom(
            name="obstacle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            rgba=(0.55, 0.35, 0.25, 1.0),
            size=(_OBSTACLE_HALF_THICKNESS, 0.5 * self.obstacle_width, 0.5 * self.obstacle_height),
        )
        # The force that the robot (the subtree of its base) exerts on the wall.
        sensor = spec.add_sensor(
            name="obstacle_force",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_XBODY,
            objname="base",
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname="obstacle",
        )
        sensor.intprm[0] = 2  # data = force
        sensor.intprm[1] = 3  # reduce = netforce
        sensor.intprm[2] = 1  # num = 1

    def place_scene(self, base_xy: np.ndarray, heading: np.ndarray) -> None:
        centre = base_xy + (self.obstacle_distance + _OBSTACLE_HALF_THICKNESS) * heading
        self.data.mocap_pos[self._mocap] = [*centre, 0.5 * self.obstacle_height]
        self.data.mocap_quat[self._mocap] = _yaw_quat(heading)

    def scene_info(self) -> dict[str, Any]:
        force = self.data.sensordata[self._force].copy()
        return {"obstacle_force": force, "obstacle_force_norm": float(np.linalg.norm(force))}

    def episode_metrics(self, infos: Sequence[Mapping[str, Any]]) -> dict[str, float]:
        norms = np.array([info["obstacle_force_norm"] for info in infos])
        touching = norms[norms > 0]
        return {
            "max_obstacle_force": float(norms.max(initial=0.0)),
            "mean_obstacle_force": float(touching.mean()) if len(touching) else 0.0,  # over steps in contact
            "obstacle_contact_fraction": float(len(touching) / len(norms)) if len(norms) else 0.0,
        }


class PayloadEnv(ScenarioEnv):
    """Go2BipedPayload-v0: a payload fixed on the robot's back, which adds mass and shifts the CoM.

    The payload is a box body welded to the base (no joint, no collisions: a strapped load) of mass
    ``payload_mass`` centred at ``payload_pos`` in the base frame (on the back by default, so that
    it shifts the CoM backwards when upright). Domain randomization, when enabled, leaves it alone.

    Args:
        payload_mass: mass of the payload [kg], in [0.5, 3.0].
        payload_pos: position of its centre in the base frame [m] (x nose, z through the back).
        **settings: Go2Biped-v0's keywords (see :class:`~go2_biped_env.Go2BipedEnv`).
    """

    def __init__(
        self,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        *,
        payload_mass: float = 1.5,
        payload_pos: Sequence[float] = (0.0, 0.0, 0.08),
        **settings: Any,
    ) -> None:
        low, high = PAYLOAD_MASS_RANGE
        if not (isinstance(payload_mass, (int, float)) and low <= payload_mass <= high):
            raise ValueError(f"payload_mass={payload_mass!r} must be a mass in [{low}, {high}] kg")
        position = np.asarray(payload_pos, dtype=np.float64)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ValueError(f"payload_pos={payload_pos!r} must be 3 finite numbers (base frame, m)")
        self.payload_mass, self.payload_pos = float(payload_mass), tuple(position)
        super().__init__(render_mode=render_mode, width=width, height=height, **settings)

    def build_scene(self, spec: mujoco.MjSpec) -> None:
        payload = spec.body("base").add_body(name="payload", pos=self.payload_pos)
        payload.add_geom(
            name="payload",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(0.06, 0.05, 0.02),
            mass=self.payload_mass,
            contype=0,
            conaffinity=0,
            rgba=(0.2, 0.5, 0.8, 1.0),
        )


Policy = Callable[[Any], np.ndarray]


def run_scenario_episodes(env_id: str, policy: Policy, n_episodes: int, seed: int = 0, **env_kwargs: Any) -> dict[str, Any]:
    """Runs ``n_episodes`` episodes of ``policy`` (one observation -> one action) and returns the metrics.

    Episode k is reset with ``seed + k``; ``env_kwargs`` go to ``gymnasium.make`` (``max_episode_steps``
    included). Works with any Go2 env id (Go2Biped-v0 has the common metrics only). Returns

    - ``success_rate``: fraction of episodes not terminated early;
    - ``x_rmse``, ``y_rmse`` [m/s]: heading-frame velocity tracking errors over every step of every
      episode, as :func:`go2_biped_env.evaluation.tracking_metrics` computes them for the paper's tables;
    - ``mean_<name>``: the mean over episodes of each of the scenario's
      :meth:`ScenarioEnv.episode_metrics` and of the episode length;
    - ``episodes``: per episode, ``success``, ``length`` and the scenario's metrics.
    """
    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes={n_episodes!r} must be an integer >= 1")
    env = gym.make(env_id, **env_kwargs)
    summarize = getattr(env.unwrapped, "episode_metrics", lambda infos: {})
    episodes, errors = [], []
    try:
        for k in range(n_episodes):
            obs, reset_info = env.reset(seed=seed + k)
            infos, terminated, truncated = [], False, False
            while not (terminated or truncated):
                obs, _, terminated, truncated, info = env.step(policy(obs))
                infos.append(info)
            errors.append(np.array([info["tracking_error"] for info in infos]))
            episodes.append({"success": not terminated, "length": len(infos), **summarize(infos)})
    finally:
        env.close()
    # Episodes as columns of (T, K) arrays; a crashed episode ends with its termination, padded after it.
    n_steps = max(len(e) for e in errors)
    padded_errors, ended = np.zeros((n_steps, n_episodes, 2)), np.zeros((n_steps, n_episodes), dtype=bool)
    for k, (episode, episode_errors) in enumerate(zip(episodes, errors, strict=True)):
        padded_errors[: len(episode_errors), k] = episode_errors
        ended[len(episode_errors) - 1, k] = not episode["success"]
    tracking = tracking_metrics(padded_errors, ended, target_vx=float(reset_info["command"][0]))
    names = [name for name, value in episodes[0].items() if not isinstance(value, bool)]
    means = {f"mean_{name}": float(np.mean([episode[name] for episode in episodes])) for name in names}
    return {
        "success_rate": tracking.success_rate,
        "x_rmse": tracking.x_rmse,
        "y_rmse": tracking.y_rmse,
        **means,
        "episodes": episodes,
    }
