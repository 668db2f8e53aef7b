"""Export the deterministic actor of a trained PPO or DPPO model to ONNX and TorchScript.

Usage::

    python scripts/export_policy.py MODEL --out-dir exported/ [--algo auto|ppo|dppo] [--name policy]
                                    [--vecnormalize vecnormalize.pkl] [--critic]

``MODEL`` is a trained model as every script takes it: a zoo run folder (``logs/dppo/Go2Biped-v0_1``,
``models/dppo_adaptive``) or a model ``.zip`` (its run's VecNormalize statistics are folded in; a zip
outside a run folder has none unless ``--vecnormalize`` names them). Writes ``exported/policy.onnx``
(input ``obs``, output ``action``, dynamic batch) and ``exported/policy.pt`` (TorchScript;
``torch.jit.load``); both map a batch of raw observations to the action of
``model.predict(normalized_obs, deterministic=True)`` (see :mod:`sb3_dppo.export`). For the asymmetric
policies, the input is the actor's ``observation["policy"]`` alone. ``--algo auto`` takes the run's
algorithm, or for a zip on its own, tells DPPO from PPO by the data saved in it. A risk-conditioned DPPO
(``alpha_range``) gets a second input, ``alpha`` (batch, 1), its risk parameter at run time.

``--critic`` also writes DPPO's quantile critic, ``critic.onnx`` and ``critic.pt``: raw observations (one input per
key of a Dict observation, and ``alpha`` for a risk-conditioned model) to the sorted predicted quantiles of the
return, for ``deploy_sim.py --alpha cv``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sb3_dppo.export import DeterministicActor, QuantileCritic, export
from sb3_dppo.run_folder import ALGORITHMS, ALLOW_PICKLE_HELP, PickleRefusedError, load_trained


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("model", type=Path, help="zoo run folder or model zip (PPO or DPPO)")
    parser.add_argument("--out-dir", type=Path, default=Path("exported"), help="output folder (default: exported/)")
    parser.add_argument(
        "--vecnormalize", type=Path, default=None, help="VecNormalize statistics (.json, or .pkl) to fold in, not the run's"
    )
    parser.add_argument("--algo", choices=("auto", *ALGORITHMS), default="auto", help="algorithm of the model (default: auto)")
    parser.add_argument("--name", default="policy", help="file stem of the exported files (default: policy)")
    parser.add_argument("--critic", action="store_true", help="also export DPPO's quantile critic (critic.onnx, critic.pt)")
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    args = parser.parse_args(argv)
    algo = None if args.algo == "auto" else args.algo
    try:
        trained = load_trained(args.model, algo=algo, vecnormalize=args.vecnormalize, allow_pickle=args.allow_pickle)
    except PickleRefusedError as error:
        raise SystemExit(str(error)) from error
    risk_input = trained.alpha_range is not None
    actor = DeterministicActor(trained.model.policy, trained.obs_normalization, risk_input=risk_input)
    try:
        critic = QuantileCritic(trained.model.policy, trained.obs_normalization, risk_input) if args.critic else None
    except ValueError as error:
        parser.error(f"--critic: {error}")
    for path in export(actor, args.out_dir, args.name):
        print(f"wrote {path}")
    if critic is not None:
        for path in export(critic, args.out_dir, "critic"):
            print(f"wrote {path}")
        print(f"critic inputs {critic.input_names}; output 'quantiles' ({trained.model.policy.n_quantiles},), sorted")
    source = f"observation[{actor.obs_key!r}]" if actor.obs_key else "observation"
    normalization = "VecNormalize folded in" if trained.obs_normalization is not None else "no normalization"
    alpha = f", input 'alpha' (1,): the risk parameter (trained over {trained.alpha_range})" if actor.risk_input else ""
    print(
        f"input 'obs': the raw {source} ({actor.obs_dim},), {normalization}{alpha}; output 'action' "
        f"{tuple(trained.model.policy.action_space.shape)}"
    )


if __name__ == "__main__":
    main()
