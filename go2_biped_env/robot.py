"""The Unitree Go2 model: our own primitive-geometry build, the official one, or any Go2 MJCF.

Every model passes through :func:`instrument`, which adds the floor, the PD actuators, the sites,
the sensors and the tracking camera, so that joint order, actuator order and the sensor layout are
the same whichever model is used. The environment reads everything it needs from ``qpos``,
``qvel`` and ``sensordata``; that keeps one code path for a single env and a batched one.

Figures of our own model are read off MuJoCo Menagerie's ``unitree_go2/go2.xml`` (BSD-3, Unitree
Robotics / Google DeepMind): masses, inertias, link offsets, joint ranges, torque limits and the
foot sphere. Collision shapes are primitives; no file or mesh of that model is used.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from go2_biped_env.config import CONES, INTEGRATORS, SOLVERS, PhysicsConfig

LEGS = ("FL", "FR", "RL", "RR")
JOINT_KINDS = ("hip", "thigh", "calf")
#: Joint (and actuator) order everywhere in this package: FL, FR, RL, RR x (hip, thigh, calf).
JOINT_NAMES = tuple(f"{leg}_{kind}_joint" for leg in LEGS for kind in JOINT_KINDS)
#: Nominal quadruped standing pose (menagerie "home" keyframe), per leg (hip, thigh, calf) [rad].
NOMINAL_LEG_POSE = (0.0, 0.9, -1.8)
NOMINAL_JOINT_POS = np.tile(NOMINAL_LEG_POSE, 4)
#: Base height of the menagerie "home" keyframe [m]; episodes start from it.
NOMINAL_BASE_HEIGHT = 0.27
#: Torque limits [N m] per leg (hip, thigh, calf).
TORQUE_LIMITS = np.tile((23.7, 23.7, 45.43), 4)
FOOT_RADIUS = 0.022
FOOT_FRICTION = 0.8

# Sensor names, in sensordata order; see `SensorLayout`.
_FOOT_POS = "{leg}_foot_pos"  # world position of the foot site (3)
_FOOT_VEL = "{leg}_foot_vel"  # world linear velocity of the foot site (3)
_FOOT_POS_BASE = "{leg}_foot_pos_base"  # foot position in the base frame (3)
_FOOT_CONTACT = "{leg}_foot_contact"  # number of foot-floor contacts (1)
_BASE_CONTACT = "base_contact"  # trunk or head on the floor (1)
_THIGH_CONTACT = "{leg}_thigh_contact"  # thigh on the floor (1)
_CALF_CONTACT = "{leg}_calf_contact"  # calf (shank, not foot) on the floor (1)
_TORQUE = "{joint}_torque"  # actuator torque at the joint (1)


@dataclass(frozen=True)
class _Link:
    """Inertial and kinematic figures of one body (menagerie go2.xml)."""

    pos: tuple[float, float, float]
    mass: float
    ipos: tuple[float, float, float]
    iquat: tuple[float, float, float, float]
    inertia: tuple[float, float, float]


_BASE = _Link(
    (0, 0, NOMINAL_BASE_HEIGHT),
    6.921,
    (0.021112, 0, -0.005366),
    (-0.000543471, 0.713435, -0.00173769, 0.700719),
    (0.107027, 0.0980771, 0.0244531),
)
_HIP_X, _HIP_Y, _THIGH_Y, _LINK_LENGTH = 0.1934, 0.0465, 0.0955, 0.213
_FOOT_OFFSET = (-0.002, 0.0, -_LINK_LENGTH)
_JOINT_RANGES = {
    "hip": (-1.0472, 1.0472),
    "front_thigh": (-1.5708, 3.4907),
    "rear_thigh": (-0.5236, 4.5379),
    "calf": (-2.7227, -0.83776),
}
# Joint dynamics of the official model: damping [N m s/rad], armature [kg m^2], friction loss [N m]. Go2Biped-v0
# replaces them with its own settings (see TaskSettings.joint_damping); they stay here so that the model matches.
_JOINT_DAMPING, _JOINT_ARMATURE, _JOINT_FRICTIONLOSS = 2.0, 0.01, 0.2


def _leg_links(leg: str) -> tuple[_Link, _Link, _Link]:
    """Hip, thigh and calf figures of one leg; the left/right and front/rear mirror images."""
    sx = 1.0 if leg[0] == "F" else -1.0
    sy = 1.0 if leg[1] == "L" else -1.0
    hip_quats = {  # principal axes of the hip inertia, one per leg
        "FL": (0.497014, 0.499245, 0.505462, 0.498237),
        "FR": (0.498237, 0.505462, 0.499245, 0.497014),
        "RL": (0.505462, 0.498237, 0.497014, 0.499245),
        "RR": (0.499245, 0.497014, 0.498237, 0.505462),
    }
    hip = _Link(
        (sx * _HIP_X, sy * _HIP_Y, 0),
        0.678,
        (-sx * 0.0054, sy * 0.00194, -0.000105),
        hip_quats[leg],
        (0.00088403, 0.000596003, 0.000479967),
    )
    thigh_quat = (0.829533, 0.0847635, -0.0200632, 0.551623) if sy > 0 else (0.551623, -0.0200632, 0.0847635, 0.829533)
    thigh = _Link(
        (0, sy * _THIGH_Y, 0), 1.152, (-0.00374, -sy * 0.0223, -0.0327), thigh_quat, (0.00594973, 0.00584149, 0.000878787)
    )
    calf_quat = (0.710672, 0.00154099, -0.00450087, 0.703508) if sy > 0 else (0.703508, -0.00450087, 0.00154099, 0.710672)
    calf = _Link(
        (0, 0, -_LINK_LENGTH),
        0.241352,
        (0.00629595, -sy * 0.000622121, -0.141417),
        calf_quat,
        (0.0014901, 0.00146356, 5.31397e-05),
    )
    return hip, thigh, calf


def _add_link(parent: mujoco.MjsBody, name: str, link: _Link) -> mujoco.MjsBody:
    body = parent.add_body(name=name, pos=link.pos)
    body.mass = link.mass
    body.ipos = link.ipos
    body.iquat = link.iquat
    body.inertia = link.inertia
    body.explicitinertial = True
    return body


def _add_joint(body: mujoco.MjsBody, name: str, axis: tuple[float, float, float], joint_range: tuple[float, float]) -> None:
    body.add_joint(
        name=name,
        axis=axis,
        range=joint_range,
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        damping=_JOINT_DAMPING,
        armature=_JOINT_ARMATURE,
        frictionloss=_JOINT_FRICTIONLOSS,
    )


def build_go2_spec() -> mujoco.MjSpec:
    """Our own Go2: the official figures on primitive collision geometry (boxes, cylinders, spheres)."""
    spec = mujoco.MjSpec()
    spec.modelname = "go2_primitive"
    spec.compiler.autolimits = True
    spec.compiler.degree = False
    world = spec.worldbody
    base = _add_link(world, "base", _BASE)
    base.add_freejoint(name="root")
    box, cyl, sphere = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE
    trunk_rgba, leg_rgba = (0.67, 0.69, 0.77, 1.0), (0.15, 0.15, 0.15, 1.0)
    base.add_geom(name="trunk", type=box, size=(0.1881, 0.04675, 0.057), rgba=trunk_rgba)
    base.add_geom(name="head_upper", type=cyl, size=(0.05, 0.045, 0), pos=(0.285, 0, 0.01), rgba=trunk_rgba)
    base.add_geom(name="head_lower", type=sphere, size=(0.047, 0, 0), pos=(0.293, 0, -0.06), rgba=trunk_rgba)
    base.add_site(name="imu", pos=(-0.02557, 0, 0.04232))
    for leg in LEGS:
        hip_link, thigh_link, calf_link = _leg_links(leg)
        sy = 1.0 if leg[1] == "L" else -1.0
        hip = _add_link(base, f"{leg}_hip", hip_link)
        _add_joint(hip, f"{leg}_hip_joint", (1, 0, 0), _JOINT_RANGES["hip"])
        hip.add_geom(
            name=f"{leg}_hip_geom",
            type=cyl,
            size=(0.046, 0.02, 0),
            pos=(0, sy * 0.08, 0),
            quat=(0.707107, 0.707107, 0, 0),
            rgba=trunk_rgba,
        )
        thigh = _add_link(hip, f"{leg}_thigh", thigh_link)
        _add_joint(thigh, f"{leg}_thigh_joint", (0, 1, 0), _JOINT_RANGES["front_thigh" if leg[0] == "F" else "rear_thigh"])
        thigh.add_geom(
            name=f"{leg}_thigh_geom",
            type=box,
            size=(0.1065, 0.01225, 0.017),
            pos=(0, 0, -0.1065),
            quat=(0.707107, 0, 0.707107, 0),
            rgba=trunk_rgba,
        )
        calf = _add_link(thigh, f"{leg}_calf", calf_link)
        _add_joint(calf, f"{leg}_calf_joint", (0, 1, 0), _JOINT_RANGES["calf"])
        calf.add_geom(
            name=f"{leg}_calf_upper",
            type=cyl,
            size=(0.013, 0.06, 0),
            pos=(0.01, 0, -0.06),
            quat=(0.995004, 0, -0.0998334, 0),
            rgba=leg_rgba,
        )
        calf.add_geom(
            name=f"{leg}_calf_lower",
            type=cyl,
            size=(0.011, 0.0325, 0),
            pos=(0.02, 0, -0.148),
            quat=(0.999688, 0, 0.0249974, 0),
            rgba=leg_rgba,
        )
        calf.add_geom(name=leg, type=sphere, size=(FOOT_RADIUS, 0, 0), pos=_FOOT_OFFSET, rgba=leg_rgba)
    return spec


def official_model_available() -> bool:
    """Whether ``robot_model="menagerie"`` loads here, offline: the package, and the model under ``MENAGERIE_ROOT``
    or in its cache."""
    try:
        _menagerie_spec()
    except (ImportError, FileNotFoundError):
        return False
    return True


def _menagerie_spec() -> mujoco.MjSpec:
    """The official model through the ``mujoco-menagerie`` package, offline only."""
    try:
        import mujoco_menagerie
    except ImportError as err:
        raise ImportError(
            "robot_model='menagerie' needs the `mujoco-menagerie` package: pip install 'go2-biped-dppo[menagerie]'"
        ) from err
    robot = mujoco_menagerie.get("unitree_go2")
    cache = mujoco_menagerie.Cache()
    if cache.root is None and not cache.is_cached(robot):
        raise FileNotFoundError(
            "robot_model='menagerie': the Go2 model is neither under MENAGERIE_ROOT nor in the "
            "menagerie cache, and this package never downloads at run time. Set MENAGERIE_ROOT "
            "to a folder holding unitree_go2/ (e.g. ../shared/menagerie)."
        )
    try:
        return robot.spec("go2", cache)
    except mujoco_menagerie.MenagerieError as err:  # e.g. a MENAGERIE_ROOT without unitree_go2/
        raise FileNotFoundError(f"robot_model='menagerie': {err}") from err


def load_robot_spec(robot_model: str | os.PathLike) -> mujoco.MjSpec:
    """``"primitive"`` (ours, the default), ``"menagerie"`` (official), or a path to a Go2 MJCF."""
    if robot_model == "primitive":
        return build_go2_spec()
    if robot_model == "menagerie":
        return _menagerie_spec()
    path = Path(robot_model)
    if not path.is_file():
        raise FileNotFoundError(
            f"robot_model={str(robot_model)!r} is neither 'primitive', 'menagerie' nor an existing MJCF file"
        )
    return mujoco.MjSpec.from_file(str(path))


def _contact_sensor(spec: mujoco.MjSpec, name: str, objtype: mujoco.mjtObj, objname: str) -> None:
    """Counts contacts of a body or geom with the floor (``data="found"``)."""
    sensor = spec.add_sensor(
        name=name,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=objtype,
        objname=objname,
        reftype=mujoco.mjtObj.mjOBJ_GEOM,
        refname="floor",
    )
    sensor.intprm[0] = 1  # data = found
    sensor.intprm[1] = 0  # reduce = none
    sensor.intprm[2] = 1  # num = 1


@dataclass(frozen=True)
class JointDynamics:
    """Passive joint dynamics written into every Go2 joint; a field left None keeps the model's own value."""

    damping: float | None = None  # N m s / rad
    armature: float | None = None  # kg m^2, the reflected rotor inertia
    frictionloss: float | None = None  # N m, dry friction

    def apply(self, spec: mujoco.MjSpec) -> None:
        for name in JOINT_NAMES:
            joint = spec.joint(name)
            if self.damping is not None:
                joint.damping = [self.damping, 0.0, 0.0]  # linear damping only
            if self.armature is not None:
                joint.armature = self.armature
            if self.frictionloss is not None:
                joint.frictionloss = self.frictionloss


def instrument(
    spec: mujoco.MjSpec,
    kp: float,
    kd: float,
    sim_dt: float,
    joint_dynamics: JointDynamics = JointDynamics(),
    physics: PhysicsConfig = PhysicsConfig(),
) -> mujoco.MjSpec:
    """Adds floor, light, PD actuators, foot sites, sensors and a tracking camera to a Go2 spec.

    The PD law ``tau = kp (q* - q) - kd qdot`` is a MuJoCo general actuator (gain ``kp``, bias
    ``-kp q - kd qdot``) with ``ctrl = q*``, clipped to the torque limits by ``forcerange``: exact,
    evaluated in C at every physics step. Existing actuators, keyframes and sensors are replaced so
    that the actuator order is :data:`JOINT_NAMES` for every model. ``joint_dynamics`` replaces the
    joints' passive damping, armature and friction loss, and ``physics`` the solver and contact options.
    """
    joint_names = {j.name for j in spec.joints}
    missing = [name for name in JOINT_NAMES if name not in joint_names]
    if missing:
        raise ValueError(f"the robot model lacks the Go2 joints {missing}")
    joint_dynamics.apply(spec)
    for element in list(spec.actuators) + list(spec.keys) + list(spec.sensors):
        spec.delete(element)
    spec.option.timestep = sim_dt
    spec.option.cone = CONES[physics.cone]
    spec.option.impratio = physics.impratio
    spec.option.solver = SOLVERS[physics.solver]
    spec.option.iterations = physics.iterations
    spec.option.ls_iterations = physics.ls_iterations
    spec.option.integrator = INTEGRATORS[physics.integrator]
    # Diverged physics must show in the state (the env ends the episode), not be reset silently.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    tex = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=(0.2, 0.3, 0.4),
        rgb2=(0.1, 0.15, 0.2),
        width=300,
        height=300,
    )
    spec.add_material(name="grid", textures=["", tex.name], texrepeat=(5, 5), reflectance=0.1)
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=(0, 0, 0.05),
        material="grid",
        friction=(FOOT_FRICTION, 0.02, 0.01),
        condim=3,
    )
    spec.worldbody.add_light(pos=(0, 0, 3), dir=(0, 0, -1), type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    spec.worldbody.add_camera(
        name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=(0.0, -1.6, 0.6), xyaxes=(1, 0, 0, 0, 0.3, 1)
    )
    for joint, limit in zip(JOINT_NAMES, TORQUE_LIMITS, strict=True):
        joint_range = spec.joint(joint).range
        spec.add_actuator(
            name=joint.removesuffix("_joint"),
            target=joint,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            gainprm=[kp] + [0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            biasprm=[0, -kp, -kd] + [0] * 7,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=joint_range,
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=(-limit, limit),
        )
    for leg in LEGS:
        foot = spec.geom(leg)
        if foot is None:
            raise ValueError(f"the robot model lacks the foot geom {leg!r}")
        foot.friction = (FOOT_FRICTION, 0.02, 0.01)
        foot.priority = 1
        foot.condim = 3
        spec.body(f"{leg}_calf").add_site(name=f"{leg}_foot", pos=foot.pos, size=(0.01, 0, 0))
    if spec.site("imu") is None:
        spec.body("base").add_site(name="imu", pos=(-0.02557, 0, 0.04232))
    _add_sensors(spec)
    return spec


def _add_sensors(spec: mujoco.MjSpec) -> None:
    site, body = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_BODY
    for leg in LEGS:
        spec.add_sensor(
            name=_FOOT_POS.format(leg=leg), type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=site, objname=f"{leg}_foot"
        )
    for leg in LEGS:
        spec.add_sensor(
            name=_FOOT_VEL.format(leg=leg), type=mujoco.mjtSensor.mjSENS_FRAMELINVEL, objtype=site, objname=f"{leg}_foot"
        )
    for leg in LEGS:
        spec.add_sensor(
            name=_FOOT_POS_BASE.format(leg=leg),
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=site,
            objname=f"{leg}_foot",
            reftype=mujoco.mjtObj.mjOBJ_XBODY,
            refname="base",
        )
    for leg in LEGS:
        _contact_sensor(spec, _FOOT_CONTACT.format(leg=leg), mujoco.mjtObj.mjOBJ_GEOM, leg)
    _contact_sensor(spec, _BASE_CONTACT, body, "base")
    for leg in LEGS:
        _contact_sensor(spec, _THIGH_CONTACT.format(leg=leg), body, f"{leg}_thigh")
    for leg in LEGS:
        # The calf body holds the foot too; the foot's own contacts are subtracted in SensorLayout.
        _contact_sensor(spec, _CALF_CONTACT.format(leg=leg), body, f"{leg}_calf")
    for joint in JOINT_NAMES:
        spec.add_sensor(
            name=_TORQUE.format(joint=joint),
            type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
            objname=joint.removesuffix("_joint"),
        )


@dataclass(frozen=True)
class SensorLayout:
    """Index arrays into ``qpos``, ``qvel`` and ``sensordata`` of an instrumented model."""

    joint_qpos: np.ndarray  # (12,) qpos addresses of JOINT_NAMES
    joint_qvel: np.ndarray  # (12,) qvel addresses of JOINT_NAMES
    foot_pos: np.ndarray  # (4, 3) world foot positions
    foot_vel: np.ndarray  # (4, 3) world foot velocities
    foot_pos_base: np.ndarray  # (4, 3) foot positions in the base frame
    foot_contact: np.ndarray  # (4,)
    base_contact: int
    thigh_contact: np.ndarray  # (4,)
    calf_contact: np.ndarray  # (4,) calf body contacts, foot included
    torque: np.ndarray  # (12,)
    base_body: int
    calf_bodies: np.ndarray  # (4,) body ids of the calves (the forearms are the front two)

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> SensorLayout:
        def adr(name: str) -> int:
            return int(model.sensor_adr[model.sensor(name).id])

        def vec3(pattern: str) -> np.ndarray:
            return np.array([np.arange(adr(pattern.format(leg=leg)), adr(pattern.format(leg=leg)) + 3) for leg in LEGS])

        base = model.body("base").id
        if not (model.njnt and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and model.jnt_bodyid[0] == base):
            raise ValueError(
                "the base's free joint must be the first joint (qpos[0:7], qvel[0:6]); scene bodies go after the robot"
            )
        joints = [model.joint(name) for name in JOINT_NAMES]
        return cls(
            joint_qpos=np.array([model.jnt_qposadr[j.id] for j in joints]),
            joint_qvel=np.array([model.jnt_dofadr[j.id] for j in joints]),
            foot_pos=vec3(_FOOT_POS),
            foot_vel=vec3(_FOOT_VEL),
            foot_pos_base=vec3(_FOOT_POS_BASE),
            foot_contact=np.array([adr(_FOOT_CONTACT.format(leg=leg)) for leg in LEGS]),
            base_contact=adr(_BASE_CONTACT),
            thigh_contact=np.array([adr(_THIGH_CONTACT.format(leg=leg)) for leg in LEGS]),
            calf_contact=np.array([adr(_CALF_CONTACT.format(leg=leg)) for leg in LEGS]),
            torque=np.array([adr(_TORQUE.format(joint=j)) for j in JOINT_NAMES]),
            base_body=base,
            calf_bodies=np.array([model.body(f"{leg}_calf").id for leg in LEGS]),
        )


#: Adds scene elements (bodies, geoms, sensors) to an instrumented spec, in place, before it compiles.
SceneBuilder = Callable[[mujoco.MjSpec], None]


def compile_go2(
    robot_model: str | os.PathLike = "primitive",
    kp: float = 25.0,
    kd: float = 0.6,
    sim_dt: float = 0.005,
    scene: SceneBuilder | None = None,
    joint_dynamics: JointDynamics = JointDynamics(),
    physics: PhysicsConfig = PhysicsConfig(),
) -> mujoco.MjModel:
    """Loads, instruments and compiles a Go2 model; ``scene`` adds its elements to the spec first.

    Scene bodies are added to the world body after the robot, so their joints come after the
    base's free joint in ``qpos`` and ``qvel``; scene sensors come after the robot's in ``sensordata``.
    """
    spec = instrument(
        load_robot_spec(robot_model), kp=kp, kd=kd, sim_dt=sim_dt, joint_dynamics=joint_dynamics, physics=physics
    )
    if scene is not None:
        scene(spec)
    return spec.compile()
