"""`make demo-train`: a short risk-adaptive DPPO training run on Go2Biped-v0 that reports what it did.

    python scripts/demo.py                    # about 2 minutes on 2 cores
    python scripts/demo.py --timesteps 200000

It trains DPPO_adaptive with the shipped hyperparameters (zoo_hyperparams/dppo_adaptive.yml:
privileged critic, 64 quantiles, alpha from 0 towards -0.2 by eq. (8)) on the batched VecEnv,
then prints the steps, wall time, speed, the alpha and CV trajectory, and how reward, episode
length and upright time changed. The model is saved under runs/demo/. A short run does not make
the robot walk; it shows the machinery working end to end.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from go2_zoo import Go2TrainingCallback  # noqa: E402

from go2_biped_env.vec_env import make_go2_vec_env  # noqa: E402
from sb3_dppo import DPPO, RiskAdaptiveCallback  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "zoo_hyperparams" / "dppo_adaptive.yml"


class History(BaseCallback):
    """Records alpha, CV and the episode statistics after every rollout."""

    def _on_training_start(self) -> None:
        self.rows: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        values = self.logger.name_to_value
        episodes = self.model.ep_info_buffer
        self.rows.append({
            "steps": self.num_timesteps, "alpha": self.model.alpha, "cv": values.get("train/cv", float("nan")),
            "reward": float(np.mean([e["r"] for e in episodes])) if episodes else float("nan"),
            "length": float(np.mean([e["l"] for e in episodes])) if episodes else float("nan"),
            "upright": values.get("go2/upright_fraction", float("nan")),
        })


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--n-envs", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # the physics threads use the other core
    config = yaml.safe_load(CONFIG.read_text())["Go2Biped-v0"]
    env = VecNormalize(VecMonitor(make_go2_vec_env(args.n_envs, seed=args.seed, **config["env_kwargs"])),
                       norm_obs=True, norm_reward=False)
    policy_kwargs = eval(config["policy_kwargs"], {"dict": dict, "nn": torch.nn})
    hyper = {key: config[key] for key in ("n_steps", "n_epochs", "learning_rate", "gamma", "gae_lambda", "clip_range",
                                          "ent_coef", "vf_coef", "max_grad_norm", "n_quantiles", "risk_measure",
                                          "quantile_loss", "alpha", "target_kl")}
    hyper["batch_size"] = args.n_envs * config["n_steps"] // 4
    model = DPPO(config["policy"], env, policy_kwargs=policy_kwargs, seed=args.seed, device="cpu",
                 tensorboard_log=str(args.out / "tb"), **hyper)
    history = History()
    print(f"Training DPPO_adaptive on Go2Biped-v0: {args.timesteps:,} steps, {args.n_envs} batched envs "
          f"(hyperparameters from {CONFIG.name}) ...")
    start = time.perf_counter()
    model.learn(args.timesteps, callback=CallbackList([RiskAdaptiveCallback(alpha_0=0.0, alpha_T=-0.2),
                                                       Go2TrainingCallback(), history]), progress_bar=True)
    wall = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "dppo_adaptive")
    env.save(str(args.out / "vecnormalize.pkl"))
    rows = history.rows
    first, last = rows[0], rows[-1]
    print("\nWhat the demo did")
    print(f"  steps: {model.num_timesteps:,} in {wall:.0f} s ({model.num_timesteps / wall:,.0f} env steps/s, "
          f"{len(rows)} rollouts)")
    print(f"  alpha: {first['alpha']:+.3f} -> {last['alpha']:+.3f} (eq. 8, alpha_0 = 0, alpha_T = -0.2); "
          f"CV {first['cv']:.2f} -> {last['cv']:.2f}")
    for key, label in (("reward", "episode reward"), ("length", "episode length"), ("upright", "upright fraction")):
        print(f"  {label}: {first[key]:.3f} -> {last[key]:.3f}")
    print(f"  model: {args.out / 'dppo_adaptive.zip'}; TensorBoard: tensorboard --logdir {args.out / 'tb'}")


if __name__ == "__main__":
    main()
