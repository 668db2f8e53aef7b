"""The MuJoCo Warp backend, on Warp's CPU device, agrees with the C backend; its errors name what is wrong.

The tests that step Warp are slow (its kernels compile once per machine, about a minute, and are cached in
~/.cache/warp) and skip without the ``gpu`` extra.
"""

from __future__ import annotations

import copy
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from go2_biped_env.physics import make_physics
from go2_biped_env.robot import compile_go2
from go2_biped_env.vec_env import Go2BipedVecEnv, make_go2_vec_env

slow = pytest.mark.slow

N_ENVS, N_STEPS = 3, 20
#: Pushes from step 5, gravity resampled at step 10, episodes truncated after 15 steps, half the envs upright,
#: the CoM, Kp and foot softness randomized too: every env has its own model, and the models change during the run.
SETTINGS = dict(
    privileged_obs=True,
    upright_start_fraction=0.5,
    perturbations=dict(push_interval_s=0.1, push_duration_s=0.1, push_force_max=120.0, forearm_force=(0.0, 0.0, -10.0)),
    randomization=dict(
        com_shift=(-0.03, 0.03), kp_factor=(0.8, 1.3), foot_softness=(0.0, 1.0), gravity_resample_interval_s=0.2
    ),
)
DIVERGE_AT, DIVERGING_ENV = 12, 1


@dataclass
class Run:
    """What one backend's env returned, step by step: observations (flattened), rewards, dones, infos."""

    obs: list[np.ndarray]
    rewards: list[np.ndarray]
    dones: list[np.ndarray]
    infos: list[list[dict]]
    models: list


def _flat(obs: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([obs["policy"], obs["critic"]], axis=1)


def _run(backend: str, **env_kwargs) -> Run:
    """20 steps of fixed random actions; at step 12, env 1's velocity becomes NaN."""
    env = make_go2_vec_env(N_ENVS, seed=3, max_episode_steps=15, backend=backend, **SETTINGS, **env_kwargs)
    run = Run([_flat(env.reset())], [], [], [], [])
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (N_STEPS, N_ENVS, 12)).astype(np.float32)
    for t in range(N_STEPS):
        if t == DIVERGE_AT:
            diverged = copy.copy(env.task.datas[DIVERGING_ENV])
            diverged.qvel[:] = np.nan
            env.physics.set_state(DIVERGING_ENV, diverged)
        obs, rewards, dones, infos = env.step(actions[t])
        run.obs.append(_flat(obs))
        run.rewards.append(rewards)
        run.dones.append(dones)
        run.infos.append(infos)
        run.models.append([model.opt.gravity.copy() for model in env.task.models])
    env.close()
    return run


@pytest.fixture(scope="module")
def mujoco_warp():
    return pytest.importorskip("mujoco_warp")


@pytest.fixture(scope="module")
def runs(mujoco_warp) -> tuple[Run, Run]:
    return _run("mujoco"), _run("warp", device="cpu")


@slow
def test_warp_agrees_with_c_mujoco_to_float32_precision(runs: tuple[Run, Run]) -> None:
    """Measured on Warp's CPU device: observations within 3.7e-5, rewards within 1.4e-8 (they are 3e-9 to 1.4e-2
    here), the same dones and termination causes; the tolerances leave a factor of about 5."""
    c, warp = runs
    for t in range(N_STEPS + 1):
        np.testing.assert_allclose(warp.obs[t], c.obs[t], atol=2e-4, err_msg=f"step {t}")
    for t in range(N_STEPS):
        np.testing.assert_allclose(warp.rewards[t], c.rewards[t], rtol=1e-4, atol=7e-8, err_msg=f"step {t}")
        np.testing.assert_array_equal(warp.dones[t], c.dones[t])
        for info_w, info_c in zip(warp.infos[t], c.infos[t], strict=True):
            assert info_w["termination"] == info_c["termination"]
            if "terminal_observation" in info_c:
                terminal_w, terminal_c = (
                    _flat({k: v[None] for k, v in info["terminal_observation"].items()}) for info in (info_w, info_c)
                )
                np.testing.assert_allclose(terminal_w, terminal_c, atol=2e-4)
    # what the run went through: pushes, a crash or truncation of every env, gravity resampled, the divergence
    assert any(np.any(info["push_force"]) for infos in c.infos for info in infos)
    assert np.all(np.any(c.dones, axis=0))
    assert any(not np.array_equal(c.models[0][i], c.models[-1][i]) for i in range(N_ENVS))
    assert len({tuple(c.obs[0][i, 46:58]) for i in range(N_ENVS)}) == N_ENVS  # every env its own domain
    for run in runs:
        info = run.infos[DIVERGE_AT][DIVERGING_ENV]
        assert info["physics_diverged"] and info["termination"] == "physics_diverged"
        assert run.dones[DIVERGE_AT][DIVERGING_ENV] and run.rewards[DIVERGE_AT][DIVERGING_ENV] == 0.0


@slow
def test_resetting_some_envs_leaves_the_others_untouched(mujoco_warp) -> None:
    """With a stand deadline of 0 s, the envs that start on four legs end and reset at every step; the upright ones
    go on, bit for bit as in an env where nothing resets, and the resetting ones agree with the C backend."""
    settings = dict(upright_start_fraction=0.5, stand_min_height_fraction=0.0, randomization=SETTINGS["randomization"])
    resetting, reference, c = (
        make_go2_vec_env(4, seed=1, backend=backend, stand_deadline_s=deadline, **settings, **kwargs)
        for backend, deadline, kwargs in (
            ("warp", 0.0, {"device": "cpu"}),
            ("warp", None, {"device": "cpu"}),
            ("mujoco", 0.0, {}),
        )
    )
    for env in (resetting, reference, c):
        env.reset()
    upright = resetting.task.starts_upright.copy()
    assert 0 < upright.sum() < 4
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (6, 4, 12)).astype(np.float32)
    alive = upright.copy()  # the upright envs that have not ended yet
    compared = 0
    for action in actions:
        (obs_r, rew_r, done_r, _), (obs_ref, rew_ref, _, _), (obs_c, rew_c, done_c, _) = (
            env.step(action) for env in (resetting, reference, c)
        )
        assert np.all(done_r[~upright]) and np.array_equal(done_r, done_c)
        alive &= ~done_r
        np.testing.assert_array_equal(obs_r[alive], obs_ref[alive])
        np.testing.assert_array_equal(rew_r[alive], rew_ref[alive])
        np.testing.assert_array_equal(resetting.physics.qpos[alive], reference.physics.qpos[alive])
        np.testing.assert_allclose(obs_r, obs_c, atol=2e-4)
        np.testing.assert_allclose(rew_r, rew_c, rtol=1e-4, atol=7e-8)
        compared += alive.sum()
    assert compared >= 10


def test_unknown_backend_and_a_cpu_backend_on_a_gpu_are_refused() -> None:
    model = compile_go2()
    with pytest.raises(ValueError, match=r"backend='bogus' must be one of \('mujoco', 'warp'\)"):
        make_physics("bogus", [model], 4, None, None)
    with pytest.raises(ValueError, match=r"device='cuda:0'.*backend='warp'"):
        make_physics("mujoco", [model], 4, "cuda:0", None)


def test_warp_without_the_extra_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)  # as if not installed
    monkeypatch.delitem(sys.modules, "go2_biped_env.physics.warp", raising=False)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[gpu\]"'):
        make_physics("warp", [compile_go2()], 4, "cpu", None)


def test_bad_device_and_unsupported_physics_are_refused(mujoco_warp) -> None:
    with pytest.raises(ValueError, match=r"device='tpu' is not a Warp device"):
        Go2BipedVecEnv(1, backend="warp", device="tpu")
    with pytest.raises(ValueError, match=r"MuJoCo Warp cannot step this model: mjSOL_PGS"):
        Go2BipedVecEnv(1, backend="warp", device="cpu", physics={"solver": "pgs"})


@slow
def test_an_overflow_of_the_contact_buffer_raises(mujoco_warp, monkeypatch: pytest.MonkeyPatch) -> None:
    from go2_biped_env.physics import warp

    monkeypatch.setattr(warp, "CONTACTS_PER_WORLD", 1)  # four feet on the floor need four
    env = make_go2_vec_env(2, seed=0, backend="warp", device="cpu")
    env.reset()
    with pytest.raises(RuntimeError, match=r"overflowed \(BROADPHASE\) in env\(s\) \[0, 1\].*CONTACTS_PER_WORLD \(now 1\)"):
        env.step(np.zeros((2, 12), np.float32))


MENAGERIE = os.environ.get("MENAGERIE_ROOT")


@slow
@pytest.mark.skipif(
    not (MENAGERIE and (Path(MENAGERIE) / "unitree_go2").is_dir()),
    reason="set MENAGERIE_ROOT to a folder with unitree_go2/ (../shared/menagerie)",
)
def test_the_official_model_steps_on_warp_as_in_c(mujoco_warp) -> None:
    """robot_model='menagerie' (the primitive model is the other tests'); measured: observations within 2e-5."""
    warp, c = (
        make_go2_vec_env(2, seed=0, robot_model="menagerie", backend=b, **kw)
        for b, kw in (("warp", {"device": "cpu"}), ("mujoco", {}))
    )
    np.testing.assert_allclose(warp.reset(), c.reset(), atol=1e-6)
    for action in np.random.default_rng(2).uniform(-0.5, 0.5, (5, 2, 12)).astype(np.float32):
        (obs_w, rew_w, done_w, _), (obs_c, rew_c, done_c, _) = warp.step(action), c.step(action)
        np.testing.assert_allclose(obs_w, obs_c, atol=2e-4)
        np.testing.assert_allclose(rew_w, rew_c, rtol=1e-4, atol=7e-8)
        np.testing.assert_array_equal(done_w, done_c)
