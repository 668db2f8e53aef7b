"""Train, watch or record any method of the paper through rl_zoo3, with DPPO registered.

    python scripts/train.py --algo dppo --env Go2Biped-v0 --conf-file zoo_hyperparams/dppo_adaptive.yml
    python scripts/train.py enjoy --algo dppo --env Go2Biped-v0 -f logs --exp-id 1
    python scripts/train.py record_video --algo dppo --env Go2Biped-v0 -f logs -n 500

    python scripts/train.py --resume logs/dppo/Go2Biped-v0_1
    python scripts/train.py --algo dppo --env Go2Biped-v0 --conf-file zoo_hyperparams/dppo_adaptive.yml \
        -optimize --storage logs/optuna/dppo_adaptive.log --study-name dppo_adaptive --n-trials 10

The first word picks rl_zoo3's entry point (``train`` by default, ``enjoy`` or ``record_video``);
every other argument is rl_zoo3's own (``--help`` lists them), except two of ours for training:

- ``--resume RUN_FOLDER`` continues a zoo run in its own folder from its newest complete checkpoint
  (or final save), to the total steps it was started with: the step count, alpha, the curriculum
  and the TensorBoard run go on. The other arguments come from the run's ``args.yml``; any given
  after it override them (``--num-threads``, ``--save-freq``), except the steps, model, folder and
  the recorded dicts (env kwargs, hyperparameters).
- ``--keep-checkpoints K`` keeps only the newest K ``--save-freq`` checkpoints (default 5; 0 keeps all).

Go2Biped-v0 trains on the batched VecEnv, ``--progress`` shows SB3's progress bar, and Ctrl-C or
SIGTERM saves the model and exits 0 (SIGTERM at the end of its rollout and update). Checkpoints and the final save
are written atomically.

``-optimize`` tunes with Optuna (DPPO's search space: :func:`sb3_dppo.zoo.sample_dppo_params`). With ``--storage``
(a journal file ending in ``.log``, or an RDB URL) and ``--study-name``, every process started so works on one
study; each trial records its worker. ``--storage S --study-name N --trial-id K`` trains with trial K's values.
"""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from go2_biped_env.sb3.zoo import Go2ExperimentManager, install_test_envs
from sb3_dppo import run_folder, zoo

ENTRY_POINTS = {"train": "rl_zoo3.train", "enjoy": "rl_zoo3.enjoy", "record_video": "rl_zoo3.record_video"}


def main(argv: list[str]) -> None:
    entry = "train"
    if argv and argv[0] in ENTRY_POINTS:
        entry, argv = argv[0], argv[1:]
    if entry != "train":
        zoo.register_algorithms()
        install_test_envs()  # they build a run's env with the settings and task version it trained on
        sys.argv = [f"rl_zoo3 {entry}", *argv]
        runpy.run_module(ENTRY_POINTS[entry], run_name="__main__")
        return
    ours = argparse.ArgumentParser(
        prog="scripts/train.py",
        add_help=False,
        allow_abbrev=False,
        description="Our options, before rl_zoo3's own (below):",
    )
    ours.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_FOLDER",
        help="continue a zoo run in its own folder from its newest complete checkpoint, to the steps it was started with",
    )
    ours.add_argument(
        "--keep-checkpoints", type=int, default=5, help="keep the newest K --save-freq checkpoints (default 5; 0 keeps all)"
    )
    if "-h" in argv or "--help" in argv:
        print(ours.format_help())
    options, argv = ours.parse_known_args(argv)
    if options.keep_checkpoints < 0:
        raise SystemExit(f"--keep-checkpoints {options.keep_checkpoints} must be >= 0 (0 keeps all)")
    if options.resume is not None:
        fixed = sorted(
            {
                "-n",
                "--n-timesteps",
                "-i",
                "--trained-agent",
                "-f",
                "--log-folder",
                "--env-kwargs",
                "--eval-env-kwargs",
                "-params",
                "--hyperparams",
            }
            & set(argv)
        )
        if fixed:  # (rl_zoo3 would replace a recorded dict whole, not merge into it)
            raise SystemExit(f"--resume sets {fixed} itself, from the run's folder")
        resumed = run_folder.resume_arguments(options.resume)
        if resumed is None:
            gave_up = run_folder.run_gave_up(options.resume)
            over = f"gave up at {gave_up['steps']} steps ({gave_up['reason']})" if gave_up else "has reached its total steps"
            print(f"{options.resume} {over}; nothing to resume")
            return
        argv = resumed + argv  # later arguments override the recorded ones (e.g. --num-threads on a new machine)
        print(f"Resuming {options.resume}: rl_zoo3 train {' '.join(argv)}")
    zoo.train(argv, Go2ExperimentManager, keep_checkpoints=options.keep_checkpoints or None, resume_dir=options.resume)


if __name__ == "__main__":
    main(sys.argv[1:])
