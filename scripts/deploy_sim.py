"""Run an exported ONNX policy in a deployment-shaped 50 Hz MuJoCo loop, from sensor readings only.

Usage::

    python scripts/deploy_sim.py exported/policy.onnx [--steps 500] [--command 0.3 0 0] [--alpha A|cv]
                                 [--critic exported/critic.onnx] [--alpha-0 0] [--alpha-T -0.2]
                                 [--robot primitive|menagerie|PATH] [--task-version N] [--realtime]

The loop (:class:`go2_biped_env.deploy.Deployment`) reads the encoders and the IMU, assembles the actor
observation as Go2Biped-v0 does, runs the policy on onnxruntime and sends joint targets to the PD
actuators, 4 physics steps of 5 ms per control step. The action scales and joint dynamics are those of
the task version the policy was trained on (``--task-version``, the latest by default; models/dppo_adaptive
is version 3, models/dppo_adaptive_v1 version 1); the robot starts from that version's four-legged stand, at rest.

The report gives the policy latency (median, p99), the velocity tracking RMSE in the heading frame (from
the simulator's ground truth, which the policy never sees) and the first step at which the robot fell, if
it did. ``--robot menagerie`` uses the official model (set MENAGERIE_ROOT). Without ``--realtime`` the
loop runs as fast as it can; the report gives the wall time of a control step either way.

A risk-conditioned policy (exported with an ``alpha`` input) runs at ``--alpha A``, or with ``--alpha cv`` at the
alpha that the paper's eq. (8) gives at the end of training, ``(alpha_0 - alpha_T) exp(-1 / CV) + alpha_T``, from the
CV of its own critic's predicted return at every step (:class:`sb3_dppo.common.callbacks.OnlineRiskRule`; the
critic from ``export_policy.py --critic``, ``critic.onnx`` beside the policy by default). The critic reads the
privileged observation from the simulator's ground truth. The report adds the alpha and CV it saw.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from go2_biped_env.commands import fixed_command
from go2_biped_env.core import TASK_REVISIONS, TASK_VERSION
from go2_biped_env.deploy import Deployment, DeployReport
from sb3_dppo.common.risk_conditioning import alpha_argument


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
    parser.add_argument(
        "--alpha", type=alpha_argument, default=None, help="the risk input of a risk-conditioned policy: a number, or cv"
    )
    parser.add_argument("--critic", default=None, help="with --alpha cv: the exported critic (default: critic.onnx beside it)")
    parser.add_argument("--alpha-0", type=float, default=0.0, help="with --alpha cv: eq. (8)'s alpha_0 (default: 0)")
    parser.add_argument("--alpha-T", type=float, default=-0.2, help="with --alpha cv: eq. (8)'s alpha_T (default: -0.2)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps {args.steps} must be >= 1")
    try:
        command = fixed_command(args.command)
    except ValueError as err:
        parser.error(str(err))
    if not Path(args.policy).is_file():
        parser.error(f"the policy file {args.policy!r} does not exist (export one with scripts/export_policy.py)")
    rule = critic = None
    alpha = args.alpha
    if alpha == "cv":
        from sb3_dppo.common.callbacks import OnlineRiskRule  # torch and SB3: only for the rule

        rule = OnlineRiskRule(alpha_0=args.alpha_0, alpha_T=args.alpha_T)
        critic = args.critic or str(Path(args.policy).with_name("critic.onnx"))
        alpha = rule.alpha_0  # what the critic reads at the first step
    elif args.critic is not None:
        parser.error("--critic is read by --alpha cv only")
    try:
        deployment = Deployment(args.policy, args.robot, command, args.task_version, alpha, critic, rule)
    except (ValueError, FileNotFoundError) as err:
        parser.error(str(err))
    report = deployment.run(args.steps, realtime=args.realtime)
    print(report.summary())
    return report


if __name__ == "__main__":
    main()
