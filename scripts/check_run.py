"""A run's quick check under the judge: the check that RESULTS.md's status table quotes for every seed.

    python scripts/check_run.py runs/ppo_s3/ppo/Go2Biped-v0_1
    python scripts/check_run.py models/ppo models/dppo_neutral --n-envs 32 --json checks.json

For each model, the judge's env (:func:`go2_biped_env.evaluation.judged_env_kwargs`, the protocol ``paper_v3``:
four-legged starts, task version 3's terminations, no pushes) at vx 0 and 0.5 m/s, with the randomization off and on
(the task's ranges): ``--n-envs`` episodes of ``--n-steps`` steps per cell, every model from the same ``--seed``, so
that two checkpoints of one run meet the same episodes. It prints success with its Wilson 95 % interval, x_RMSE,
the upright fraction and the median stand-up time per cell. A risk-conditioned model (DPPO with ``alpha_range``) is
checked at ``--alpha A``, and refused without it.

It is a check of where a run stands, about a sixth of ``scripts/evaluate.py``'s env steps at the same episode count; the
comparison's numbers come from ``scripts/evaluate.py`` over every seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from go2_biped_env.evaluation import TrackingResult, judged_env_kwargs, run_protocol
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.run_folder import ALLOW_PICKLE_HELP, load_trained

#: The check's target velocities [m/s] and randomization conditions.
CHECK_VX = (0.0, 0.5)
RANDOMIZATIONS = {"off": False, "on": True}


def check_model(
    path: str, n_envs: int, n_steps: int, seed: int, allow_pickle: bool = False, alpha: float | None = None
) -> dict[str, dict]:
    """The check's cells of one model: ``{"off vx=0": result, ...}``, each a :class:`TrackingResult` as a dict; a
    risk-conditioned model acts at ``alpha``."""
    trained = load_trained(path, allow_pickle=allow_pickle)
    if (alpha is None) != (trained.alpha_range is None):
        raise ValueError(
            f"{path}: --alpha {alpha} given for a model without a risk input"
            if alpha is not None
            else f"{path} is risk-conditioned (alpha_range={trained.alpha_range!r}): check it at an --alpha"
        )
    trained.alpha = alpha
    cells: dict[str, dict] = {}
    for name, randomized in RANDOMIZATIONS.items():
        judged = judged_env_kwargs(trained.env_kwargs, randomized)
        for vx in CHECK_VX:
            result: TrackingResult = run_protocol(
                trained.act, make_go2_vec_env, vx, n_envs=n_envs, n_steps=n_steps, seed=seed, **judged
            )
            cells[f"{name} vx={vx:g}"] = result.as_dict()
    return cells


def format_rows(path: str, cells: dict[str, dict]) -> list[str]:
    """Markdown rows of one model's check."""
    return [
        f"| {path} | {cell} | {r['success_rate']:.3f} [{r['success_low']:.2f}, {r['success_high']:.2f}] "
        f"| {r['x_rmse']:.3f} | {r['upright_fraction']:.2f} | {r['stand_up_time_s']:.2f} |"
        for cell, r in cells.items()
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("models", nargs="+", help="zoo run folders or model zips")
    parser.add_argument("--n-envs", type=int, default=32, help="episodes per cell")
    parser.add_argument("--n-steps", type=int, default=1000, help="episode length (20 s)")
    parser.add_argument("--seed", type=int, default=7, help="the envs' seed, the same for every model")
    parser.add_argument("--json", type=Path, help="also write the cells of every model to this file")
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    parser.add_argument("--alpha", type=float, help="the risk input of risk-conditioned models (DPPO with alpha_range)")
    options = parser.parse_args(argv)
    if options.n_envs < 1 or options.n_steps < 1:
        parser.error(f"--n-envs and --n-steps must be positive, got {options.n_envs} and {options.n_steps}")

    print("| model | randomization, vx [m/s] | success [95 %] | x_RMSE | upright fraction | stand-up [s] |")
    print("|---|---|---|---|---|---|")
    checks = {}
    for path in options.models:
        try:
            checks[path] = check_model(
                path, options.n_envs, options.n_steps, options.seed, options.allow_pickle, options.alpha
            )
        except ValueError as error:
            raise SystemExit(str(error)) from error
        print("\n".join(format_rows(path, checks[path])), flush=True)
    if options.json is not None:
        options.json.write_text(json.dumps(checks, indent=2) + "\n")


if __name__ == "__main__":
    main()
