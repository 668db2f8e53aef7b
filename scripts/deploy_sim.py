"""Run an exported ONNX policy in a deployment-shaped 50 Hz MuJoCo loop, from sensor readings only.

Usage::

    python scripts/deploy_sim.py exported/policy.onnx [--steps 500] [--command 0.3 0 0] [--alpha A]
                                 [--robot primitive|menagerie|PATH] [--task-version N] [--realtime]

The loop (:class:`go2_biped_env.deploy.Deployment`) reads the encoders and the IMU, assembles the actor
observation as Go2Biped-v0 does, runs the policy on onnxruntime and sends joint targets to the PD
actuators, 4 physics steps of 5 ms per control step. The action scales and joint dynamics are those of
the task version the policy was trained on (``--task-version``, the latest by default; models/dppo_adaptive
is version 3, models/dppo_adaptive_v1 version 1); the robot starts from that version's four-legged stand, at rest.

The report gives the policy latency (median, p99), the velocity tracking RMSE in the heading frame (from
the simulator's ground truth, which the policy never sees) and the first step at which the robot fell, if
it did. ``--robot menagerie`` uses the official model (set MENAGERIE_ROOT). Without ``--realtime`` the
loop runs as fast as it can. A risk-conditioned policy (exported with an ``alpha`` input) runs at ``--alpha A``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from go2_biped_env.commands import fixed_command
from go2_biped_env.core import TASK_REVISIONS, TASK_VERSION
from go2_biped_env.deploy import Deployment, DeployReport


def main(argv: list[str] | None = None) -> DeployReport:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("policy", help="exported ONNX policy (scripts/export_policy.py)")
    parser.add_argument("--steps", type=int, default=500, help="control steps at 50 Hz (default: 500, 10 s)")
    parser.add_argument(
        "--command",
        type=float,
        nargs="+",
        default=[0.3, 0.0, 0.0],
        metavar="C",
        help="vx [m/s] vy [m/s] wyaw [rad/s] (+ z^c [m] f^c [Hz]); default: 0.3 0 0",
    )
    parser.add_argument(
        "--robot", default="primitive", help="'primitive' (ours), 'menagerie' (official; set MENAGERIE_ROOT) or an MJCF path"
    )
    parser.add_argument(
        "--task-version",
        type=int,
        default=TASK_VERSION,
        choices=sorted(TASK_REVISIONS),
        help=f"the Go2Biped-v0 version the policy trained on (default: {TASK_VERSION})",
    )
    parser.add_argument("--realtime", action="store_true", help="pace the loop at 50 Hz wall-clock")
    parser.add_argument("--alpha", type=float, default=None, help="the risk input of a risk-conditioned policy")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps {args.steps} must be >= 1")
    try:
        command = fixed_command(args.command)
    except ValueError as err:
        parser.error(str(err))
    if not Path(args.policy).is_file():
        parser.error(f"the policy file {args.policy!r} does not exist (export one with scripts/export_policy.py)")
    try:
        deployment = Deployment(args.policy, args.robot, command, args.task_version, alpha=args.alpha)
    except ValueError as err:
        parser.error(str(err))
    report = deployment.run(args.steps, realtime=args.realtime)
    print(report.summary())
    return report


if __name__ == "__main__":
    main()
