"""rsl_rl's OnPolicyRunner and PPO train Go2Biped-v0 through go2_biped_env.rsl_rl (skipped without rsl-rl-lib)."""

from __future__ import annotations

import json
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

pytest.importorskip("rsl_rl")

from go2_biped_env.core import PRIVILEGED_OBS_DIM
from go2_biped_env.rsl_rl import Go2RslRlVecEnv, linear_ramp, make_runner, ppo_config
from go2_biped_env.vec_env import make_go2_vec_env

ROOT = Path(__file__).resolve().parent.parent
ENV_KWARGS = dict(task_version=2, privileged_obs=True, upright_start_fraction=0.5)


def _env(n: int = 4, max_episode_steps: int = 20, **kwargs) -> Go2RslRlVecEnv:
    return Go2RslRlVecEnv(make_go2_vec_env(n, seed=0, max_episode_steps=max_episode_steps, **{**ENV_KWARGS, **kwargs}))


@pytest.mark.parametrize("privileged", [False, True])
def test_observation_groups_match_the_env(privileged: bool) -> None:
    env = _env(privileged_obs=privileged)
    obs = env.get_observations()
    actor_dim = env.env.settings.actor_obs_dim
    assert obs["policy"].shape == (4, actor_dim) and obs["policy"].dtype == torch.float32
    assert ("critic" in obs.keys()) == privileged
    cfg = ppo_config(env, hidden_dims=(16,))
    runner = make_runner(env, cfg, log_dir=None)
    assert runner.alg.actor.obs_dim == actor_dim
    assert runner.alg.critic.obs_dim == actor_dim + (PRIVILEGED_OBS_DIM if privileged else 0)
    env.close()


def test_step_reports_dones_time_outs_and_episode_stats() -> None:
    env = _env(max_episode_steps=3)
    zero = torch.zeros(4, 12)
    for _ in range(3):
        obs, rewards, dones, extras = env.step(zero)
        assert obs["policy"].shape == (4, env.env.settings.actor_obs_dim) and obs["critic"].shape == (4, PRIVILEGED_OBS_DIM)
        assert rewards.shape == (4,) and torch.isfinite(rewards).all()
        assert not (extras["time_outs"] & ~dones.bool()).any()  # a time-out is a done
    assert dones.all() and extras["time_outs"].any()  # every episode ends by step 3, some by the time limit
    assert env.episode_length_buf.tolist() == [0, 0, 0, 0]
    log = extras["log"]
    assert log["go2/termination_rate"].shape == (4,) and log["go2/reward/base_pitch"].shape == (4,)
    np.testing.assert_allclose(log["go2/termination_rate"].numpy(), (~extras["time_outs"]).float().numpy())
    with pytest.raises(AttributeError, match="episode clock"):
        env.episode_length_buf = torch.zeros(4)
    env.close()


def test_a_few_iterations_train_log_save_and_load(tmp_path: Path) -> None:
    torch.manual_seed(0)
    env = Go2RslRlVecEnv(
        make_go2_vec_env(4, seed=0, max_episode_steps=20, **ENV_KWARGS), command_velocity_scale=linear_ramp(0.25, 200)
    )
    cfg = ppo_config(env, hidden_dims=(32,), save_interval=1)
    runner = make_runner(env, cfg, log_dir=str(tmp_path))
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(3)
    assert runner.current_learning_iteration == 2  # rsl_rl counts from 0
    assert sorted(p.name for p in tmp_path.glob("model_*.pt")) == ["model_0.pt", "model_1.pt", "model_2.pt"]
    after = list(runner.alg.actor.parameters())
    assert all(torch.isfinite(p).all() for p in after)
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))

    events = EventAccumulator(str(tmp_path))
    events.Reload()
    scalars = events.Tags()["scalars"]
    for tag in ("Train/mean_reward", "Loss/learning_rate", "go2/termination_rate", "go2/command_velocity_scale"):
        assert tag in scalars, tag
    rewards = [event.value for event in events.Scalars("Train/mean_reward")]
    assert len(rewards) == 3 and np.all(np.isfinite(rewards))
    scales = [event.value for event in events.Scalars("go2/command_velocity_scale")]
    assert scales[0] < scales[-1] <= 1.0

    loaded = make_runner(env, ppo_config(env, hidden_dims=(32,)), log_dir=None)
    loaded.load(str(tmp_path / "model_2.pt"))
    assert loaded.current_learning_iteration == 2
    obs = env.get_observations()
    policy = loaded.get_inference_policy()
    with torch.inference_mode():
        actions = policy(obs)
        torch.testing.assert_close(actions, runner.get_inference_policy()(obs))
    assert actions.shape == (4, 12) and torch.isfinite(actions).all()
    env.close()


def test_script_trains_with_the_zoo_settings(tmp_path: Path) -> None:
    zoo = yaml.safe_load((ROOT / "zoo_hyperparams" / "dppo_adaptive.yml").read_text())["Go2Biped-v0"]
    script = runpy.run_path(str(ROOT / "scripts" / "train_rsl_rl.py"))  # its defaults are the zoo YAMLs'
    assert script["ENV_KWARGS"] == zoo["env_kwargs"]
    run = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train_rsl_rl.py"), "-n", "192", "--n-envs", "4", "--log-dir", str(run)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "2 iterations x 4 envs x 24 steps" in result.stdout
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_0.pt", "model_1.pt"]
    config = json.loads((run / "config.json").read_text())
    assert config["env_kwargs"] == zoo["env_kwargs"]
    env = Go2RslRlVecEnv(make_go2_vec_env(4, seed=1, **config["env_kwargs"]))
    runner = make_runner(env, config["train_cfg"], log_dir=None)
    runner.load(str(run / "model_1.pt"))
    assert runner.alg.learning_rate != 1e-3  # the adaptive schedule moved it, and the optimizer state came back
    env.close()
