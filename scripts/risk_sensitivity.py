"""How much a trained DPPO model's risk parameter changes its advantages, on its own rollouts of Go2Biped-v0.

Usage::

    python scripts/risk_sensitivity.py MODEL [--alpha -0.2 0.2] [--reference 0] [--n-envs 64] [--steps 200]
                                       [--starts upright|training] [--seed 5]

``MODEL`` is a DPPO run folder or model file, as every script takes it. The policy acts (stochastically, as in
training) in the env settings its run recorded, with the balance assist and pushes off; ``--starts upright`` (the
default) starts every episode upright at zero command with the randomization off, as the recipe's stage 1 does, and
``--starts training`` keeps the recorded starts, command and randomization. Each step records the reward, the episode
ends and the critic's quantiles; then the GAE advantages at each ``--alpha`` are compared with those at
``--reference`` (:func:`sb3_dppo.common.sensitivity.advantage_sensitivity`: the value shift, the spread of the
difference against that of the advantages, their correlation, and the share of normalized advantages whose sign
flips). A risk-conditioned model acts at ``--reference``. ``--steps`` must stay below the episode length: the
comparison bootstraps no truncation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th

from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.common.sensitivity import advantage_sensitivity
from sb3_dppo.run_folder import ALLOW_PICKLE_HELP, PickleRefusedError, load_trained

UPRIGHT_STAGE = {"upright_start_fraction": 1.0, "command": (0.0, 0.0, 0.0), "randomization": {"enabled": False}}


def main(argv: list[str] | None = None) -> list:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("model", type=Path, help="DPPO run folder or model file")
    parser.add_argument("--alpha", type=float, nargs="+", default=[-0.2, 0.2], help="risk parameters to compare")
    parser.add_argument("--reference", type=float, default=0.0, help="the risk parameter compared with (default 0)")
    parser.add_argument("--n-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--starts", choices=("upright", "training"), default="upright")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    args = parser.parse_args(argv)
    if args.n_envs < 1 or args.steps < 1:
        parser.error(f"--n-envs {args.n_envs} and --steps {args.steps} must be >= 1")
    try:
        trained = load_trained(args.model, algo="dppo", allow_pickle=args.allow_pickle)
    except PickleRefusedError as error:
        raise SystemExit(str(error)) from error
    if trained.alpha_range is not None:
        trained.alpha = args.reference
    policy = trained.model.policy
    settings = {**trained.env_kwargs, **(UPRIGHT_STAGE if args.starts == "upright" else {})}
    settings["perturbations"] = {**settings.get("perturbations", {}), "push_force_max": 0.0, "balance_assist": 0.0}
    env = make_go2_vec_env(args.n_envs, seed=args.seed, **settings)
    if args.steps >= env.max_episode_steps:
        parser.error(f"--steps {args.steps} must be below the episode length, {env.max_episode_steps}")
    obs = env.reset()
    quantiles, rewards, episode_starts = [], [], [np.ones(args.n_envs, dtype=np.float32)]
    for step in range(args.steps + 1):
        tensor, _ = policy.obs_to_tensor(trained.normalize(obs))
        with th.no_grad():
            quantiles.append(policy.predict_quantiles(tensor).numpy())
            actions = policy.get_distribution(tensor).get_actions().numpy()
        if step == args.steps:
            break
        obs, reward, done, _ = env.step(np.clip(actions, -1.0, 1.0))
        rewards.append(reward)
        episode_starts.append(done.astype(np.float32))
    starts = np.array(episode_starts)
    results = []
    print(
        f"{args.model}: {args.steps} steps x {args.n_envs} envs ({args.starts} starts), {int(starts[1:].sum())} episode ends"
    )
    for alpha in args.alpha:
        result = advantage_sensitivity(
            np.array(quantiles), np.array(rewards), starts[:-1], starts[-1], trained.model.risk_measure, alpha,
            args.reference, trained.model.gamma, trained.model.gae_lambda,
        )  # fmt: skip
        results.append(result)
        print(
            f"alpha {alpha:+.2f} against {args.reference:+.2f}: values shift {result.value_shift_mean:+.4f} "
            f"(std over states {result.value_shift_std:.4f}); advantage std {result.advantage_std:.4f}, of the "
            f"difference {result.difference_std:.4f}; correlation {result.correlation:.4f}; signs flipped "
            f"{result.sign_flips:.1%}; difference against the quantile spread: correlation {result.spread_correlation:+.2f}"
        )
    return results


if __name__ == "__main__":
    main()
