"""Keep a zoo run between sessions: its newest complete save, its records and its curves, in a small folder to commit.

    python scripts/keep_run.py runs/ppo_s3/ppo/Go2Biped-v0_1 checkpoints/ppo_s3/ppo/Go2Biped-v0_1

A long run that spans sessions on a machine whose disk does not last (issue 31's comparison) is kept at the end of
each session and resumed from the copy at the start of the next::

    cp -r checkpoints/ppo_s3 runs/ && python scripts/train.py --resume runs/ppo_s3/ppo/Go2Biped-v0_1 --num-threads 1

The copy holds ``<env_id>.zip`` (the newest complete save, 5 MB), the statistics (``vecnormalize.pkl`` and
``.json``), ``args.yml``, ``config.yml``, ``run.json``, ``command.txt`` and ``scalars.csv``: every TensorBoard scalar
of the run so far as its mean per 50k steps, about 0.3 MB for 23 M steps, which ``scripts/plot_learning_curves.py``
reads like a TensorBoard folder (:func:`sb3_dppo.run_folder.keep_run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sb3_dppo.run_folder import keep_run


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("run", type=Path, help="the zoo run folder, e.g. runs/ppo_s3/ppo/Go2Biped-v0_1")
    parser.add_argument("dest", type=Path, help="the copy's folder (the same layout)")
    options = parser.parse_args(argv)
    if options.dest.resolve() == options.run.resolve():
        parser.error(f"the copy's folder {str(options.dest)!r} is the run's own")
    try:
        saved = keep_run(options.run, options.dest)
    except FileNotFoundError as error:
        parser.error(str(error))
    print(f"kept {options.run} at {saved.steps} steps in {options.dest}")


if __name__ == "__main__":
    main()
