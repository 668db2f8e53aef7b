"""Physics presets: each named setting compiles into the model, and how far "fast" strays from "accurate".

The bounds are what training relies on; what the fast preset changes beyond them is pinned too, so that
the documentation's figures stay true.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from go2_biped_env import Go2BipedEnv
from go2_biped_env.config import PHYSICS_PRESETS, PhysicsConfig
from go2_biped_env.stance import balanced_stance
from go2_biped_env.vec_env import make_go2_vec_env

QUIET = dict(randomization={"enabled": False}, perturbations={"push_force_max": 0.0}, init_joint_noise=0.0)


def test_presets_and_overrides_reach_the_model() -> None:
    fast = Go2BipedEnv(physics="fast").model.opt
    assert (fast.cone, fast.impratio, fast.iterations, fast.ls_iterations) == (mujoco.mjtCone.mjCONE_PYRAMIDAL, 1.0, 10, 5)
    assert fast.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    accurate = Go2BipedEnv().model.opt
    assert (accurate.cone, accurate.impratio, accurate.solver) == (
        mujoco.mjtCone.mjCONE_ELLIPTIC,
        100.0,
        mujoco.mjtSolver.mjSOL_NEWTON,
    )
    assert Go2BipedEnv(physics={"solver": "cg", "iterations": 30}).model.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert Go2BipedEnv(physics=PhysicsConfig(cone="pyramidal")).model.opt.impratio == 100.0


@pytest.mark.parametrize(
    "physics, bad",
    [
        ("quick", "physics='quick'"),
        ({"cone": "round"}, "cone='round'"),
        ({"iterations": 0}, "iterations=0"),
        ({"impratio": 0.5}, "impratio=0.5"),
        ({"warp": 1}, "warp"),
    ],
)
def test_bad_physics_is_named(physics, bad: str) -> None:
    with pytest.raises(ValueError, match=bad):
        Go2BipedEnv(physics=physics)


def _standing_height(physics: str) -> float:
    env = Go2BipedEnv(physics=physics, **QUIET)
    env.reset(seed=0)
    for _ in range(100):
        env.step(np.zeros(12))
    return float(env.data.qpos[2])


def _drop(physics: str) -> np.ndarray:
    """Base heights over 1 s after a drop from 0.4 m with zero action."""
    env = Go2BipedEnv(physics=physics, settled_start=False, **QUIET)
    env.reset(seed=0)
    env.data.qpos[2] = 0.4
    mujoco.mj_forward(env.model, env.data)
    heights = []
    for _ in range(50):
        env.step(np.zeros(12))
        heights.append(env.data.qpos[2])
    return np.array(heights)


def _held_stance(physics: str) -> tuple[float, float]:
    """Base height and largest joint drift after 0.3 s of the balanced vertical stance held by its PD targets."""
    env = Go2BipedEnv(physics=physics, **QUIET)
    stance = balanced_stance(env.model, 0.5, env.settings.kp)
    env.data.qpos[:], env.data.ctrl[:] = stance.qpos, stance.joint_targets
    mujoco.mj_step(env.model, env.data, nstep=60)
    return float(env.data.qpos[2]), float(np.abs(env.data.qpos[7:] - stance.qpos[7:]).max())


def _slip(physics: str) -> float:
    """Mean foot displacement [m] on friction 0.3 after a 60 N push of 0.2 s on the standing robot."""
    env = Go2BipedEnv(
        physics=physics,
        perturbations={"push_force_max": 0.0},
        init_joint_noise=0.0,
        randomization={"friction": (0.3, 0.3), "added_base_mass": (0, 0), "motor_strength": (1, 1), "gravity_offset": (0, 0)},
    )
    env.reset(seed=0)
    feet = env.task.layout.foot_pos
    start = env.data.sensordata[feet][:, :2].copy()
    for step in range(50):
        env.data.xfrc_applied[env.task.layout.base_body, :3] = (60.0, 0.0, 0.0) if step < 10 else 0.0
        env.data.ctrl[:] = env.task.apply_action(np.zeros(12))[0][0]
        mujoco.mj_step(env.model, env.data, nstep=4)
    return float(np.linalg.norm(env.data.sensordata[feet][:, :2] - start, axis=1).mean())


def _random_action_statistics(physics: str) -> tuple[float, float, float]:
    """Mean and std of the base height, and the foot-contact fraction, of 32 randomized envs over 2 s of random
    actions."""
    env = make_go2_vec_env(32, seed=0, physics=physics, perturbations={"push_force_max": 0.0})
    env.reset()
    rng = np.random.default_rng(0)
    heights, contacts = [], []
    for _ in range(100):
        env.step(rng.normal(0.0, 0.3, (32, 12)))
        heights.append(env.physics.qpos[:, 2].copy())  # the buffer is overwritten in place
        contacts.append(env.physics.sensordata[:, env.task.layout.foot_contact] > 0)
    return float(np.mean(heights)), float(np.std(heights)), float(np.mean(contacts))


def test_fast_preset_keeps_what_training_relies_on() -> None:
    """Measured: standing 0.2154 vs 0.2053 m, drop within 1.1 cm, the held stance within 2 mm, slip 1.4 vs 0.6 cm,
    random actions 0.227 vs 0.242 m mean base height (the soft contacts' sink, below) with a std of 0.030 m in both."""
    assert abs(_standing_height("fast") - _standing_height("accurate")) < 0.015
    assert np.max(np.abs(_drop("fast") - _drop("accurate"))) < 0.015
    (height_fast, drift_fast), (height_accurate, drift_accurate) = _held_stance("fast"), _held_stance("accurate")
    assert abs(height_fast - height_accurate) < 0.005 and max(drift_fast, drift_accurate) < 0.05
    assert _slip("fast") < 0.03 and _slip("accurate") < 0.03  # a push of 12 N s slides the feet by a centimetre
    mean_fast, std_fast, _ = _random_action_statistics("fast")
    mean_accurate, std_accurate, _ = _random_action_statistics("accurate")
    assert abs(mean_fast - mean_accurate) < 0.02 and abs(std_fast - std_accurate) < 0.005


def test_fast_preset_stands_lower_and_keeps_feet_on_the_floor_longer() -> None:
    """What "fast" changes past those bounds, and why it is not the default: its soft pyramidal contacts sink the
    standing robot by 1 cm (1.5 cm under random actions) and keep the feet in contact for 30 % more of the steps
    under random actions (0.58 against 0.45)."""
    assert 0.005 < _standing_height("accurate") - _standing_height("fast") < 0.015
    (mean_fast, _, contact_fast), (mean_accurate, _, contact_accurate) = map(_random_action_statistics, ("fast", "accurate"))
    assert contact_fast > 1.2 * contact_accurate and 0.01 < mean_accurate - mean_fast < 0.02
    assert set(PHYSICS_PRESETS) == {"accurate", "fast"}
