"""The paper's Fig. 7 study: the critic's uncertainty (CV) and the velocity deviation under pushes.

    python scripts/plot_uncertainty.py --model logs/dppo/Go2Biped-v0_1 --out fig7_uncertainty.png

A trained DPPO policy stands up from four legs, then holds the command 0 m/s while the base is pushed for
0.5 s every 2 s (the scheduled-push defaults of ``PerturbationConfig``) with forces of 20, 40, 60, 80 and
100 N (``--forces``) in random horizontal directions, over ``--n-envs`` envs. Plotted against time: the
coefficient of variation sigma/|mu| of the critic's predicted return distribution (the quantity that drives
the adaptive risk, eq. (8)), the velocity deviation |v_xy - 0|, and the push magnitude. Writes the PNG and a
CSV of the curves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch as th
from tqdm import trange

from go2_biped_env.config import PerturbationConfig
from go2_biped_env.core import TaskSettings
from go2_biped_env.evaluation import evaluation_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo import DPPO
from sb3_dppo.common.utils import coefficient_of_variation
from sb3_dppo.run_folder import ALLOW_PICKLE_HELP, PickleRefusedError, load_trained


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--model", required=True, help="zoo run folder or model zip of a DPPO policy")
    parser.add_argument("--forces", type=float, nargs="+", default=[20.0, 40.0, 60.0, 80.0, 100.0])
    parser.add_argument("--n-envs", type=int, default=16)
    parser.add_argument("--settle-s", type=float, default=4.0, help="seconds before the first push (stand-up)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mu-floor", type=float, default=1e-6, help="floor on |mu| in the CV, as the callback's")
    parser.add_argument("--out", type=Path, default=Path("fig7_uncertainty.png"))
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    args = parser.parse_args(argv)
    try:
        trained = load_trained(args.model, allow_pickle=args.allow_pickle)
    except PickleRefusedError as error:
        raise SystemExit(str(error)) from error
    if not isinstance(trained.model, DPPO):
        raise SystemExit(f"{args.model} holds a {type(trained.model).__name__} model; the CV needs a DPPO critic")
    protocol = PerturbationConfig()
    period, duration = protocol.scheduled_push_period_s, protocol.scheduled_push_duration_s
    # Schedule: pushes start one period in; quiet ones (0 N) fill the settling time.
    n_quiet = max(0, round(args.settle_s / period) - 1)
    forces = (0.0,) * n_quiet + tuple(args.forces)
    env_kwargs = evaluation_env_kwargs(  # the evaluation's env: every episode starts on four legs
        trained.env_kwargs,
        command=(0.0, 0.0, 0.0),
        perturbations=dict(scheduled_push_forces=forces, scheduled_push_period_s=period, scheduled_push_duration_s=duration),
    )
    control_dt = TaskSettings.from_kwargs(**env_kwargs).control_dt  # the run's
    n_steps = round((len(forces) + 1) * period / control_dt)
    env = make_go2_vec_env(args.n_envs, seed=args.seed, max_episode_steps=n_steps, **env_kwargs)
    obs = env.reset()
    policy = trained.model.policy
    cv, deviation, push = (np.full((n_steps, args.n_envs), np.nan) for _ in range(3))
    alive = np.ones(args.n_envs, dtype=bool)
    for t in trange(n_steps, desc="pushing"):
        with th.no_grad():
            quantiles = policy.predict_quantiles(policy.obs_to_tensor(trained.normalize(obs))[0])
        cv[t, alive] = coefficient_of_variation(quantiles, args.mu_floor).numpy()[alive]
        obs, _, dones, infos = env.step(trained.act(obs))
        deviation[t, alive] = np.array([np.linalg.norm(info["tracking_error"]) for info in infos])[alive]
        push[t, alive] = np.array([np.linalg.norm(info["push_force"]) for info in infos])[alive]
        alive &= ~dones  # a fallen env leaves the average
    env.close()
    time = np.arange(n_steps) * control_dt
    curves = {
        name: np.nanmean(values, axis=1)
        for name, values in (("cv", cv), ("velocity_deviation", deviation), ("push_force", push))
    }
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    labels = (("cv", "critic CV  σ/|μ|"), ("velocity_deviation", "|v_xy - v^c| [m/s]"), ("push_force", "push [N]"))
    for ax, (name, label) in zip(axes, labels, strict=True):
        ax.plot(time, curves[name])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"Uncertainty under pushes, command 0 m/s ({alive.sum()}/{args.n_envs} envs upright at the end)")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    np.savetxt(
        args.out.with_suffix(".csv"),
        np.column_stack([time, *curves.values()]),
        delimiter=",",
        header="time," + ",".join(curves),
        comments="",
    )
    print(f"wrote {args.out} and {args.out.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
