"""Speed of Go2Biped-v0 on this machine, as ratios measured in one run, written to BENCHMARKS.md.

    python scripts/benchmark.py                # N = 64 envs, about 2 minutes
    python scripts/benchmark.py --n-envs 128 --learn-steps 30720

Measures (env steps per second):
  (a) physics only: ``mj_step`` x n_substeps on one MjData, no Python env around it;
  (b) one Go2Biped-v0 env (``gymnasium.make``), zero actions;
  (c) SB3 DummyVecEnv of N Go2Biped-v0 envs;
  (d) the batched Go2BipedVecEnv of N envs, and (d') the same on task version 1 (restitution
      randomized, joint damping and friction loss);
  (e) SB3 PPO ``learn()`` and (f) DPPO ``learn()`` end to end on (d), with equal settings
      (same nets, n_steps, batch size and epochs).
Targets of the fast-rollouts issue: P1 (b) costs <= 1.25x (a) per step; P2 (d) >= 15k steps/s
and >= 2x (c); P3 (f) >= 6k steps/s and (f)/(e) wall time <= 1.10.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path
from typing import Callable

import gymnasium as gym
import mujoco
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import go2_biped_env  # noqa: F401
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo import DPPO


def rate(step: Callable[[], None], steps_per_call: int, seconds: float) -> float:
    """Calls ``step`` for about ``seconds`` (after one warm-up call); env steps per second."""
    step()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        calls += 1
    return calls * steps_per_call / elapsed


def physics_only(seconds: float) -> float:
    env = gym.make("Go2Biped-v0").unwrapped
    env.reset(seed=0)
    model, data, n_substeps = env.model, env.data, env.settings.n_substeps
    return rate(lambda: mujoco.mj_step(model, data, nstep=n_substeps), 1, seconds)


def single_env(seconds: float) -> float:
    env = gym.make("Go2Biped-v0")
    env.reset(seed=0)
    action = np.zeros(12, np.float32)

    def step() -> None:
        if env.step(action)[2]:
            env.reset()

    return rate(step, 1, seconds)


def vec_env_rate(env, n_envs: int, seconds: float) -> float:
    env.seed(0)
    env.reset()
    actions = np.zeros((n_envs, 12), np.float32)
    result = rate(lambda: env.step(actions), n_envs, seconds)
    env.close()
    return result


def learn_rate(algo: type, n_envs: int, total_steps: int) -> tuple[float, float]:
    """(env steps per second, wall seconds) of ``learn()`` at the shared settings."""
    env = make_go2_vec_env(n_envs, seed=0)
    model = algo("MlpPolicy", env, n_steps=24, batch_size=n_envs * 24 // 4, n_epochs=5, seed=0, device="cpu",
                 policy_kwargs=dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]),
                                    activation_fn=torch.nn.ELU))
    model.learn(n_envs * 24)  # warm-up rollout and update
    start = time.perf_counter()
    model.learn(total_steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    env.close()
    return total_steps / wall, wall


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    if Path("/proc/cpuinfo").exists():
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]
        cpu = names[0] if names else cpu
    return (f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}, torch {torch.__version__} "
            f"({torch.get_num_threads()} threads), SB3 {stable_baselines3.__version__}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-envs", type=int, default=64)
    parser.add_argument("--seconds", type=float, default=8.0, help="duration of each env measurement")
    parser.add_argument("--learn-steps", type=int, default=15360, help="env steps of each learn() measurement")
    parser.add_argument("--output", type=Path, default=Path("BENCHMARKS.md"))
    args = parser.parse_args()
    n = args.n_envs
    a = physics_only(args.seconds)
    b = single_env(args.seconds)
    c = vec_env_rate(DummyVecEnv([lambda: gym.make("Go2Biped-v0") for _ in range(n)]), n, args.seconds)
    d = vec_env_rate(make_go2_vec_env(n), n, args.seconds)
    d_v1 = vec_env_rate(make_go2_vec_env(n, task_version=1), n, args.seconds)
    e, e_wall = learn_rate(PPO, n, args.learn_steps)
    f, f_wall = learn_rate(DPPO, n, args.learn_steps)
    rows = [
        ("(a) physics only (mj_step x 4)", a, ""),
        ("(b) one Go2Biped-v0 env", b, f"P1: (a)/(b) cost ratio {a / b:.2f} (target <= 1.25)"),
        (f"(c) DummyVecEnv, {n} envs", c, ""),
        (f"(d) Go2BipedVecEnv, {n} envs", d, f"P2: {d:.0f} steps/s (target >= 15000), (d)/(c) {d / c:.2f} (target >= 2)"),
        ("(d') as (d), task version 1", d_v1, f"(d)/(d') {d / d_v1:.2f}; see the note below"),
        ("(e) PPO learn()", e, ""),
        ("(f) DPPO learn()", f, f"P3: {f:.0f} steps/s (target >= 6000), (f)/(e) wall {f_wall / e_wall:.2f} (target <= 1.10)"),
    ]
    table = ["| measurement | env steps/s | ratio / target |", "|---|---:|---|"]
    table += [f"| {name} | {value:,.0f} | {note} |" for name, value, note in rows]
    report = "\n".join([
        "# Benchmarks", "",
        f"Measured by `python scripts/benchmark.py --n-envs {n} --seconds {args.seconds} "
        f"--learn-steps {args.learn_steps}` on {time.strftime('%Y-%m-%d')}.", "",
        f"Machine: {machine()}.", "",
        "Timings on shared machines are noisy: compare the ratios, which come from one run.", "",
        *table, "",
        "learn() settings for (e) and (f): MlpPolicy, nets [512, 256, 128] (ELU) for actor and critic, n_steps 24, "
        f"batch size {n * 24 // 4}, 5 epochs; DPPO with 64 quantiles.", "",
        "Task version 1 randomized restitution, mapped to a contact damping ratio below 1: the underdamped contacts "
        "bounce and the constraint solver works harder. Its joints also had friction loss, one more constraint row "
        "each. Version 2 has neither, which is most of the gap between (d') and (d).", "",
    ])
    print(report)
    args.output.write_text(report)


if __name__ == "__main__":
    main()
