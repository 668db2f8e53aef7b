"""`make demo-train`: a short risk-adaptive DPPO training run on Go2Biped-v0 that reports what it did.

    python scripts/demo.py                    # 1-2 minutes on 2 cores
    python scripts/demo.py --timesteps 200000

It trains DPPO_adaptive exactly as ``scripts/train.py --conf-file zoo_hyperparams/dppo_adaptive.yml``
does (privileged critic, 64 quantiles, alpha from 0 towards -0.2 by eq. (8), the command curriculum),
on ``--n-envs`` batched envs instead of the YAML's 64 and without evaluations, then prints the steps,
wall time, speed, the alpha and CV trajectory, and how reward, episode length and upright time changed,
from the run's TensorBoard log. The run is a zoo run folder under runs/demo/ (``runs/demo/dppo/Go2Biped-v0_N``),
which every script takes as a trained model. A short run does not make the robot walk; it shows the
machinery working end to end.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rl_zoo3.utils import get_latest_run_id
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from go2_biped_env.sb3.zoo import Go2ExperimentManager
from sb3_dppo import run_folder, zoo
from sb3_dppo.common.checkpoints import saved_timesteps

CONFIG = Path(__file__).resolve().parent.parent / "zoo_hyperparams" / "dppo_adaptive.yml"
ENV_ID = "Go2Biped-v0"
#: What the report shows, from the run's TensorBoard scalars: (tag, label).
REPORTED = (
    ("rollout/ep_rew_mean", "episode reward"),
    ("rollout/ep_len_mean", "episode length"),
    ("go2/upright_fraction", "upright fraction"),
)


def first_and_last(events: EventAccumulator, tag: str) -> tuple[float, float]:
    """The first and the last logged value of a scalar; NaN for one never logged."""
    if tag not in events.Tags()["scalars"]:
        return float("nan"), float("nan")
    values = events.Scalars(tag)
    return values[0].value, values[-1].value


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--n-envs", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    args = parser.parse_args(argv)
    print(
        f"Training DPPO_adaptive on {ENV_ID}: {args.timesteps:,} steps, {args.n_envs} batched envs "
        f"(hyperparameters from {CONFIG.name}) ..."
    )
    start = time.perf_counter()
    zoo.train(
        [
            "--algo",
            "dppo",
            "--env",
            ENV_ID,
            "--conf-file",
            str(CONFIG),
            "-n",
            str(args.timesteps),
            "--seed",
            str(args.seed),
            "-f",
            str(args.out),
            "--tensorboard-log",
            str(args.out / "tb"),
            "--eval-freq",
            "-1",
            "--num-threads",
            "1",
            "--device",
            "cpu",
            "--verbose",
            "0",
            "--progress",
            "--hyperparams",
            f"n_envs:{args.n_envs}",
        ],
        Go2ExperimentManager,
    )
    wall = time.perf_counter() - start
    run_dir = args.out / "dppo" / f"{ENV_ID}_{get_latest_run_id(str(args.out / 'dppo'), ENV_ID)}"
    steps = saved_timesteps(run_dir / f"{ENV_ID}.zip")
    events = EventAccumulator(run_folder.read_run_record(run_dir / ENV_ID)["tensorboard"])
    events.Reload()
    rollouts = len(events.Scalars("train/alpha"))
    alpha, cv = first_and_last(events, "train/alpha"), first_and_last(events, "train/cv")
    print("\nWhat the demo did")
    print(
        f"  steps: {steps:,} in {wall:.0f} s, training included its setup ({steps / wall:,.0f} env steps/s, "
        f"{rollouts} rollouts)"
    )
    print(f"  alpha: {alpha[0]:+.3f} -> {alpha[1]:+.3f} (eq. 8, alpha_0 = 0, alpha_T = -0.2); CV {cv[0]:.2f} -> {cv[1]:.2f}")
    for tag, label in REPORTED:
        first, last = first_and_last(events, tag)
        print(f"  {label}: {first:.3f} -> {last:.3f}")
    print(
        f"  run: {run_dir} (a trained model for every script, e.g. scripts/evaluate.py --model DPPO_adaptive="
        f"{run_dir}); TensorBoard: tensorboard --logdir {args.out / 'tb'}"
    )


if __name__ == "__main__":
    main()
