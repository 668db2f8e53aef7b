"""Train Go2Biped-v0 with rsl_rl's PPO (``rsl-rl-lib``, the ``rsl_rl`` extra), a peer of the zoo's DPPO and PPO.

    python scripts/train_rsl_rl.py -n 2e7 --n-envs 64 --seed 1 --log-dir logs/rsl_rl/Go2Biped-v0_1
    tensorboard --logdir logs/rsl_rl

The recipe is legged_gym's (:func:`go2_biped_env.rsl_rl.ppo_config`) with the paper's nets, on the batched env
with the zoo YAMLs' env settings (zoo_hyperparams/dppo_adaptive.yml's ``env_kwargs``) and a command curriculum of its
own. It trains in one stage: the YAMLs' two stages (``sb3_dppo.EnvStages``, pure balance first) are SB3 callbacks,
which rsl_rl's runner does not take. The run folder
gets TensorBoard events, ``model_<iteration>.pt`` every ``--save-interval`` iterations and at the end,
``config.json`` (env kwargs and the runner's config, enough to rebuild the runner and load a model), and
``git/`` (this project's commit and diff).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch
from rl_zoo3.utils import StoreDict

from go2_biped_env.rsl_rl import INIT_NOISE_STD, Go2RslRlVecEnv, linear_ramp, make_runner, ppo_config
from go2_biped_env.vec_env import make_go2_vec_env

#: The zoo YAMLs' env_kwargs; --env-kwargs overrides them one by one.
ENV_KWARGS = {
    "task_version": 3,
    "privileged_obs": True,
    "upright_start_fraction": 0.5,
    "upright_start_pose": "loaded_stance",
    "init_joint_noise": 0.02,
}
#: Its command curriculum (go2_biped_env.sb3.CommandCurriculum's arguments): the zoo YAMLs' before their stages.
CURRICULUM = {"start_scale": 0.25, "ramp_fraction": 0.5}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("-n", "--timesteps", type=float, default=2e7, help="env steps, rounded up to whole iterations")
    parser.add_argument("--n-envs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log-dir", type=Path, default=None, help="run folder (default logs/rsl_rl/Go2Biped-v0_<seed>)")
    parser.add_argument(
        "--env-kwargs", nargs="+", action=StoreDict, default={}, help="overrides, as the zoo's: privileged_obs:False"
    )
    parser.add_argument("--entropy-coef", type=float, default=0.01, help="legged_gym's; the zoo YAMLs use 0.0")
    parser.add_argument("--init-noise-std", type=float, default=INIT_NOISE_STD, help="policy std in action units")
    parser.add_argument(
        "--curriculum-start", type=float, default=CURRICULUM["start_scale"], help="command velocity scale at step 0"
    )
    parser.add_argument(
        "--curriculum-ramp", type=float, default=CURRICULUM["ramp_fraction"], help="fraction of the steps to reach scale 1"
    )
    parser.add_argument("--save-interval", type=int, default=50, help="iterations between checkpoints")
    parser.add_argument("--device", default="cpu", help="the networks' device; the env runs on the CPU")
    args = parser.parse_args()
    if args.n_envs < 1 or not args.timesteps >= 1:
        parser.error(f"--n-envs {args.n_envs} and --timesteps {args.timesteps} must be >= 1")
    if not 0 < args.curriculum_ramp <= 1:
        parser.error(f"--curriculum-ramp {args.curriculum_ramp} must be in (0, 1]")
    log_dir = args.log_dir or Path("logs/rsl_rl") / f"Go2Biped-v0_{args.seed}"
    if any(log_dir.glob("model_*.pt")):
        parser.error(f"--log-dir {log_dir} already holds checkpoints; name a new folder")
    iterations = math.ceil(args.timesteps / (args.n_envs * 24))
    total_steps = iterations * args.n_envs * 24
    env_kwargs = {**ENV_KWARGS, **args.env_kwargs}

    torch.manual_seed(args.seed)
    curriculum = linear_ramp(args.curriculum_start, max(1, round(args.curriculum_ramp * total_steps)))
    env = Go2RslRlVecEnv(make_go2_vec_env(args.n_envs, seed=args.seed, **env_kwargs), command_velocity_scale=curriculum)
    train_cfg = ppo_config(
        env, init_noise_std=args.init_noise_std, entropy_coef=args.entropy_coef, save_interval=args.save_interval
    )
    runner = make_runner(env, train_cfg, log_dir=str(log_dir), device=args.device)
    log_dir.mkdir(parents=True, exist_ok=True)
    config = {"n_envs": args.n_envs, "seed": args.seed, "env_kwargs": env_kwargs, "train_cfg": train_cfg}
    (log_dir / "config.json").write_text(json.dumps(config, indent=2))
    print(f"rsl_rl PPO: {iterations} iterations x {args.n_envs} envs x 24 steps = {total_steps} env steps -> {log_dir}")
    runner.learn(iterations)
    env.close()


if __name__ == "__main__":
    main()
