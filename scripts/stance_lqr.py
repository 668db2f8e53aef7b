"""How long a full-state LQR holds the hind-leg stance, against holding its PD targets without feedback, and how
much action noise it tolerates (go2_biped_env.balance_lqr; RESULTS.md, session 9).

    python scripts/stance_lqr.py --episodes 16 --action-noise 0 0.02 0.05 0.1 0.165

Every episode starts from the loaded stance with N(0, --joint-noise) rad on each joint. Action noise is Gaussian
in action units (the training policies' std is 0.09-0.165), added to every control step's targets. With
``--randomize`` each episode's robot is drawn from the training randomization (walk-these-ways' ranges), optionally
with narrower ``--gravity-offset`` and ``--added-base-mass`` ranges; the LQR stays the nominal robot's.

    python scripts/stance_lqr.py --randomize --gravity-offset 0 --added-base-mass -0.5 0.5 --action-noise 0
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from go2_biped_env import randomization
from go2_biped_env.balance_lqr import hold_time, stance_lqr
from go2_biped_env.core import TaskSettings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--joint-noise", type=float, default=0.02, help="std of the initial joint error [rad]")
    parser.add_argument("--action-noise", type=float, nargs="+", default=[0.0, 0.02, 0.05, 0.1, 0.165])
    parser.add_argument("--control-weight", type=float, default=1000.0)
    parser.add_argument("--robot-model", default="primitive", help="'primitive' or 'menagerie'")
    parser.add_argument("--randomize", action="store_true", help="draw each episode's robot from the training ranges")
    parser.add_argument("--gravity-offset", type=float, help="with --randomize: the offset per axis in [-X, X] m/s^2")
    parser.add_argument("--added-base-mass", type=float, nargs=2, help="with --randomize: its range [kg]")
    args = parser.parse_args(argv)
    settings = TaskSettings.from_kwargs(robot_model=args.robot_model)
    model = settings.compile_robot()
    controller = stance_lqr(model, settings, control_weight=args.control_weight)
    print(f"unstable modes per control step without feedback: |eigenvalue| {controller.unstable_eigenvalues}")
    models = [model] * args.episodes
    if args.randomize:
        ranges = settings.randomization
        if args.gravity_offset is not None:
            ranges = dataclasses.replace(ranges, gravity_offset=(-args.gravity_offset, args.gravity_offset))
        if args.added_base_mass is not None:
            ranges = dataclasses.replace(ranges, added_base_mass=tuple(args.added_base_mass))
        models = [randomization.randomized_copy(model, ranges, np.random.default_rng(seed)) for seed in range(args.episodes)]
        print(f"each episode's robot drawn from {ranges}")

    def report(label: str, feedback: bool, action_noise: float) -> None:
        times = np.array(
            [
                hold_time(robot, settings, controller, feedback, args.seconds, args.joint_noise, action_noise, seed)
                for seed, robot in enumerate(models)
            ]
        )
        held = times >= args.seconds
        fell = f", the others fell after {np.median(times[~held]):.2f} s (median)" if not held.all() else ""
        print(f"{label}, action noise {action_noise}: held {args.seconds:g} s in {held.sum()}/{len(times)}{fell}")

    for noise in args.action_noise:
        report("LQR", True, noise)
    report("PD targets held without feedback", False, 0.0)


if __name__ == "__main__":
    main()
