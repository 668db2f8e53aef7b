"""Speed of Go2Biped-v0 on this machine, as ratios measured in one run, written to BENCHMARKS.md.

    python scripts/benchmark.py                       # N = 64 envs, about 4 minutes
    python scripts/benchmark.py --n-envs 1024 --learn-steps 98304
    python scripts/benchmark.py --seconds 1 --learn-steps 1536 --anchor-steps 512 --output /tmp/b.md  # smoke
    python scripts/benchmark.py --backend warp --device cuda:0 --n-envs 4096 --learn-steps 983040  # a GPU

Measures (env steps per second):
  (a) physics only: ``mj_step`` x n_substeps on one MjData, no Python env around it, and (a') the
      same with the ``"fast"`` physics preset;
  (b) one Go2Biped-v0 env (``gymnasium.make``), zero actions;
  (c) SB3 DummyVecEnv of min(N, 64) Go2Biped-v0 envs;
  (d) the batched Go2BipedVecEnv of N envs, (d') the same on task version 1 (restitution
      randomized, joint damping and friction loss), and (d'') with the ``"fast"`` physics preset;
  (e) SB3 PPO ``learn()`` and (f) DPPO ``learn()`` end to end on (d), with equal settings
      (the paper's nets, n_steps 24, 4 minibatches, 5 epochs), and (f') DPPO with the recipe options
      (``desired_kl``, ``critic_learning_rate``, ``symmetry_augmentation``), and (f'') those with the CPU
      preset's smaller nets [256, 128, 64];
  (g) the user's anchor: SB3 ``PPO("MlpPolicy")`` with its defaults on a DummyVecEnv of 16
      ``gymnasium.make("Go2Biped-v0")`` envs, one rollout and update;
  (h) rsl_rl's PPO (``OnPolicyRunner.learn()``) on (d) through :mod:`go2_biped_env.rsl_rl`, with the
      settings of (e) and (f) and its recipe's adaptive learning rate; a row only where rsl-rl-lib is installed.
It also splits (f) into where the time goes, per 1000 env steps: physics (``mujoco.rollout``), the
task's Python (actions, state, rewards, terminations, infos, observations, resets), policy inference
and the rest of collection (SB3's buffer, callbacks, normalization), and training (``train()``).
Targets of the speed issue: P2 (d) at 1024 envs >= 4x (d) at 64 envs; P3 (f) >= 1.0x (a);
(f)/(e) wall time <= 1.10; (f) >= 15x (g).

``--backend warp`` steps the batched env of (d)-(f) and (h) with MuJoCo Warp (the ``gpu`` extra) on ``--device``,
where learn() puts its networks too; (a)-(c) and (g) stay C MuJoCo, the references. Warp's CPU device is for tests:
its speed says nothing about a GPU's.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import math
import os
import platform
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

import go2_biped_env  # noqa: F401
from go2_biped_env.physics import BACKENDS
from go2_biped_env.vec_env import Go2BipedVecEnv, make_go2_vec_env
from sb3_dppo import DPPO
from sb3_dppo.common.activations import FastELU

#: The YAMLs' activation and optimizer: torch's ELU in its faster form, SB3's Adam (eps 1e-5) as one fused kernel.
NET_CLASSES = dict(activation_fn=FastELU, optimizer_kwargs=dict(eps=1e-5, fused=True))
PAPER_NETS = dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]), **NET_CLASSES)
#: The CPU training preset's candidate nets (issue 12): a third of the paper's multiply-adds per sample.
CPU_NETS = dict(net_arch=dict(pi=[256, 128, 64], vf=[256, 128, 64]), **NET_CLASSES)
#: The recipe options of issue 13 that cost time: the KL-adaptive rate (one actor pass over the rollout per update)
#: with the critic's own rate, and symmetry augmentation (minibatches of twice the samples).
RECIPE = dict(
    learning_rate=1e-3, desired_kl=0.01, critic_learning_rate=1e-3, symmetry_augmentation="go2_biped_env.symmetry.mirror_batch"
)


def rate(step: Callable[[], None], steps_per_call: int, seconds: float) -> float:
    """Calls ``step`` for about ``seconds`` (after one warm-up call); env steps per second."""
    step()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        calls += 1
    return calls * steps_per_call / elapsed


def physics_only(seconds: float, physics: str = "accurate") -> float:
    env = gym.make("Go2Biped-v0", physics=physics).unwrapped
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


class PhaseTimer:
    """Wall time spent in wrapped methods, by phase; the methods are wrapped on their instances only."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, owner: Any, method: str, phase: str) -> None:
        inner = getattr(owner, method)

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - start

        setattr(owner, method, timed)


def matmul_ceiling(seconds: float) -> float:
    """GFLOP/s of a (768 x 512) @ (512 x 256) float32 product on torch's threads: the paper's nets' largest layer on
    a minibatch of 384 samples with their mirror images, the ceiling that train() can approach."""
    x, w = torch.randn(768, 512), torch.randn(512, 256)
    n_calls = max(1, int(rate(lambda: torch.mm(x, w), 1, seconds)))  # calls per second
    return n_calls * 2 * 768 * 512 * 256 / 1e9


def training_flops_per_env_step(model: BaseAlgorithm) -> float:
    """FLOP of ``train()`` per collected env step, counting the linear layers only: each layer's multiply-adds per
    sample, x 2 (a multiply-add is two FLOP), x 3 (forward, and backward for inputs and weights), x ``n_epochs``,
    x 2 with symmetry augmentation (each minibatch with its mirror)."""
    macs = sum(m.in_features * m.out_features for m in model.policy.modules() if isinstance(m, torch.nn.Linear))
    mirror = 2 if getattr(model, "symmetry_augmentation", None) is not None else 1
    return 2 * 3 * macs * model.n_epochs * mirror


def learn_rate(
    algo: type[BaseAlgorithm],
    n_envs: int,
    total_steps: int,
    physics: dict[str, Any],
    profile: bool = False,
    nets: dict[str, Any] = PAPER_NETS,
    **algo_kwargs: Any,
) -> tuple[float, float, dict[str, float], float]:
    """(env steps per second, wall seconds, seconds per phase, train()'s FLOP per env step) of ``learn()`` at the
    shared settings (``nets``: the paper's by default), on the batched env with ``physics`` (its backend and
    device)."""
    env = make_go2_vec_env(n_envs, seed=0, **physics)
    model = algo(
        "MlpPolicy",
        env,
        n_steps=24,
        batch_size=n_envs * 24 // 4,
        n_epochs=5,
        seed=0,
        device=torch_device(physics),
        policy_kwargs=nets,
        **algo_kwargs,
    )
    model.learn(n_envs * 24)  # warm-up rollout and update
    timer = PhaseTimer()
    if profile:
        _instrument(timer, model, env)
    start = time.perf_counter()
    model.learn(total_steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    env.close()
    return total_steps / wall, wall, dict(timer.seconds), training_flops_per_env_step(model)


def rsl_rl_learn_rate(n_envs: int, total_steps: int, physics: dict[str, Any]) -> tuple[float, float]:
    """(env steps per second, wall seconds) of rsl_rl's ``OnPolicyRunner.learn()`` at the shared settings."""
    from go2_biped_env.rsl_rl import Go2RslRlVecEnv, make_runner, ppo_config

    torch.manual_seed(0)
    env = Go2RslRlVecEnv(make_go2_vec_env(n_envs, seed=0, **physics))
    with contextlib.redirect_stdout(io.StringIO()):  # it prints its models and observation groups
        runner = make_runner(env, ppo_config(env), log_dir=None, device=torch_device(physics))
        runner.learn(1)  # warm-up rollout and update
    iterations = math.ceil(total_steps / (n_envs * 24))
    start = time.perf_counter()
    runner.learn(iterations)
    wall = time.perf_counter() - start
    env.close()
    return iterations * n_envs * 24 / wall, wall


def torch_device(physics: dict[str, Any]) -> str:
    """learn()'s torch device: Warp's ``--device`` (a GPU), else the CPU."""
    return physics["device"] or "cpu"


def _instrument(timer: PhaseTimer, model: BaseAlgorithm, env: Go2BipedVecEnv) -> None:
    timer.wrap(env.physics, "step", "physics")
    for method in ("apply_action", "post_physics_step", "observe"):
        timer.wrap(env.task, method, "task")
    timer.wrap(env, "_reset_env", "task")
    timer.wrap(model, "collect_rollouts", "collection")
    timer.wrap(model, "train", "training")


def anchor_rate(steps: int) -> float:
    """SB3 PPO with every default on DummyVecEnv x 16 Go2Biped-v0: steps/s over ``steps`` (one rollout)."""
    env = DummyVecEnv([lambda: gym.make("Go2Biped-v0") for _ in range(16)])
    n_steps = max(2, steps // 16)
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(64, n_steps * 16), seed=0, device="cpu")
    start = time.perf_counter()
    model.learn(n_steps * 16)
    return n_steps * 16 / (time.perf_counter() - start)


def machine(physics: dict[str, Any]) -> str:
    cpu = platform.processor() or "unknown CPU"
    if Path("/proc/cpuinfo").exists():
        names = [
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    return (
        f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), SB3 {stable_baselines3.__version__}" + warp_version(physics)
    )


def warp_version(physics: dict[str, Any]) -> str:
    """With ``--backend warp``: MuJoCo Warp's version and the device's name, as the machine's line reports them."""
    if physics["backend"] != "warp":
        return ""
    import mujoco_warp
    import warp

    device = warp.get_device(physics["device"])
    return f", MuJoCo Warp {mujoco_warp.__version__} (warp-lang {warp.__version__}) on {device.alias} ({device.name})"


def profile_table(phases: dict[str, float], total_steps: int, wall: float, backend: str) -> list[str]:
    per_k = 1000.0 / total_steps
    inference = phases["collection"] - phases["physics"] - phases["task"]
    rows = [
        (f"physics (backend {backend!r})", phases["physics"]),
        ("task (Python, vectorized)", phases["task"]),
        ("policy inference and SB3 collection", inference),
        ("training (train())", phases["training"]),
        ("other", wall - phases["collection"] - phases["training"]),
    ]
    lines = ["| phase of (f) | ms per 1000 env steps | share |", "|---|---:|---:|"]
    lines += [f"| {name} | {1e3 * seconds * per_k:.1f} | {seconds / wall:.0%} |" for name, seconds in rows]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--n-envs", type=int, default=64, help="batched envs, up to 1024 or more")
    parser.add_argument("--seconds", type=float, default=8.0, help="duration of each env measurement")
    parser.add_argument("--learn-steps", type=int, default=15360, help="env steps of each learn() measurement")
    parser.add_argument(
        "--anchor-steps",
        type=int,
        default=32768,
        help="env steps of the anchor's measurement (SB3's default rollout: 16 x 2048)",
    )
    parser.add_argument("--backend", choices=BACKENDS, default="mujoco", help="physics of the batched env's rows")
    parser.add_argument("--device", help="with --backend warp: Warp's device (cuda:0, cpu), learn()'s too")
    parser.add_argument("--output", type=Path, default=Path("BENCHMARKS.md"))
    args = parser.parse_args()
    if args.n_envs < 1 or args.learn_steps < args.n_envs * 24:
        parser.error(f"--n-envs {args.n_envs} must be >= 1 and --learn-steps >= 24 x n-envs")
    if args.device is not None and args.backend != "warp":
        parser.error(f"--device {args.device} needs --backend warp")
    physics = {"backend": args.backend, "device": args.device}
    n = args.n_envs
    n_dummy = min(n, 64)
    a = physics_only(args.seconds)
    a_fast = physics_only(args.seconds, "fast")
    b = single_env(args.seconds)
    c = vec_env_rate(DummyVecEnv([lambda: gym.make("Go2Biped-v0") for _ in range(n_dummy)]), n_dummy, args.seconds)
    d64 = vec_env_rate(make_go2_vec_env(64, **physics), 64, args.seconds)
    d = vec_env_rate(make_go2_vec_env(n, **physics), n, args.seconds) if n != 64 else d64
    d_v1 = vec_env_rate(make_go2_vec_env(n, task_version=1, **physics), n, args.seconds)
    d_fast = vec_env_rate(make_go2_vec_env(n, physics="fast", **physics), n, args.seconds)
    e, e_wall, _, _ = learn_rate(PPO, n, args.learn_steps, physics)
    f, f_wall, phases, _ = learn_rate(DPPO, n, args.learn_steps, physics, profile=True)
    f_recipe, _, recipe_phases, recipe_flops = learn_rate(DPPO, n, args.learn_steps, physics, profile=True, **RECIPE)
    f_cpu = learn_rate(DPPO, n, args.learn_steps, physics, nets=CPU_NETS, **RECIPE)[0]
    ceiling = matmul_ceiling(args.seconds / 4)
    recipe_gflops = recipe_flops * args.learn_steps / recipe_phases["training"] / 1e9
    g = anchor_rate(args.anchor_steps)
    h = rsl_rl_learn_rate(n, args.learn_steps, physics)[0] if importlib.util.find_spec("rsl_rl") else None
    rows = [
        ("(a) physics only (mj_step x 4)", a, ""),
        ('(a\') as (a), physics "fast"', a_fast, f"(a')/(a) {a_fast / a:.2f}"),
        ("(b) one Go2Biped-v0 env", b, f"(a)/(b) cost ratio {a / b:.2f}"),
        (f"(c) DummyVecEnv, {n_dummy} envs", c, ""),
        ("(d) Go2BipedVecEnv, 64 envs", d64, f"(d)/(c) {d64 / c:.2f}"),
        *(
            [(f"(d) Go2BipedVecEnv, {n} envs", d, f"P2: {d / d64:.2f}x (d) at 64 envs (target >= 4 at 1024)")]
            if n != 64
            else []
        ),
        (f"(d') as (d) at {n} envs, task version 1", d_v1, f"(d)/(d') {d / d_v1:.2f}; see the note below"),
        (f"(d'') as (d) at {n} envs, physics \"fast\"", d_fast, f"(d'')/(d) {d_fast / d:.2f}"),
        ("(e) PPO learn()", e, ""),
        (
            "(f) DPPO learn()",
            f,
            f"P3: {f / a:.2f}x (a) (target >= 1.0, 0.5 with the paper's nets); "
            f"(f)/(e) wall {f_wall / e_wall:.2f} (target <= 1.10)",
        ),
        (
            "(f') as (f), with the recipe options",
            f_recipe,
            f"(f')/(f) {f_recipe / f:.2f}; (f')/(a) {f_recipe / a:.3f}; its train() {recipe_gflops:.1f} GFLOP/s, "
            f"{recipe_gflops / ceiling:.0%} of the {ceiling:.0f} GFLOP/s matrix-product ceiling "
            f"({recipe_flops / 1e6:.0f} MFLOP per env step)",
        ),
        (
            "(f'') as (f'), nets [256, 128, 64]",
            f_cpu,
            f"(f'')/(f') {f_cpu / f_recipe:.2f}; P3 with a CPU preset: {f_cpu / a:.2f}x (a) (target >= 1.0)",
        ),
        ("(g) anchor: SB3 PPO defaults, DummyVecEnv x 16", g, f"(f)/(g) {f / g:.1f} (target >= 15)"),
        *([("(h) rsl_rl PPO learn()", h, f"(h)/(f) {h / f:.2f}; (h)/(e) {h / e:.2f}; (h)/(a) {h / a:.2f}")] if h else []),
    ]
    table = ["| measurement | env steps/s | ratio / target |", "|---|---:|---|"]
    table += [f"| {name} | {value:,.0f} | {note} |" for name, value, note in rows]
    report = "\n".join(
        [
            "# Benchmarks",
            "",
            f"Measured by `python scripts/benchmark.py --n-envs {n} --seconds {args.seconds} "
            f"--learn-steps {args.learn_steps} --anchor-steps {args.anchor_steps}"
            + (" --backend warp" if args.backend == "warp" else "")
            + (f" --device {args.device}" if args.device else "")
            + f"` on {time.strftime('%Y-%m-%d')}.",
            "",
            f"Machine: {machine(physics)}.",
            "",
            "Timings on shared machines are noisy: compare the ratios, which come from one run.",
            "",
            *table,
            "",
            "learn() settings for (e) and (f): MlpPolicy, nets [512, 256, 128] (ELU, as the YAMLs' FastELU; fused Adam) "
            "for actor and critic, n_steps 24, "
            f"batch size {n * 24 // 4}, 5 epochs; DPPO with 64 quantiles. (g) is SB3's PPO as a new user would start "
            "it: [64, 64] tanh nets, n_steps 2048, batch size 64, 10 epochs. "
            + (
                "(h) is rsl_rl's PPO with the same nets, steps, minibatches and epochs, its observation normalization "
                "and KL-adaptive learning rate (`go2_biped_env.rsl_rl.ppo_config`), no logging."
                if h
                else "(h), rsl_rl's PPO, needs the `rsl_rl` extra (`pip install -e '.[rsl_rl]'`)."
            ),
            "",
            f"Where the time of (f) goes, {args.learn_steps} env steps:",
            "",
            *profile_table(phases, args.learn_steps, f_wall, args.backend),
            "",
            "Task version 1 randomized restitution, mapped to a contact damping ratio below 1: the underdamped contacts "
            "bounce and the constraint solver works harder. Its joints also had friction loss, one more constraint row "
            "each. Versions 2 and 3 have neither, which is most of the gap between (d') and (d).",
            "",
        ]
    )
    print(report)
    args.output.write_text(report)


if __name__ == "__main__":
    main()
