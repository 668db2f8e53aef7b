"""Keep a run's scalar logs: every TensorBoard scalar of one seed as its mean per bin of env steps, in one CSV.

    python scripts/export_scalars.py runs/ppo_s3/tb/Go2Biped-v0/PPO_0 --out checkpoints/ppo_s3/scalars.csv
    python scripts/export_scalars.py checkpoints/ppo_s3/scalars.csv+runs/ppo_s3/tb/Go2Biped-v0/PPO_1 \\
        --out checkpoints/ppo_s3/scalars.csv

The source is a TensorBoard run folder, an earlier CSV of this script, or several joined as ``A+B[+...]`` in training
order (as ``scripts/plot_learning_curves.py`` reads them): a seed resumed in a new session continues its kept CSV
with the new session's folder, and the CSV may be rewritten in place. One 23 M-step run's event files of about 50 MB
keep as about 0.3 MB at the default 50k steps a bin, small enough to commit beside a checkpoint; every script that
reads TensorBoard folders for curves reads the CSV too (:mod:`sb3_dppo.common.scalar_logs`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sb3_dppo.common.scalar_logs import read_scalars, write_scalars_csv


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("source", help="a TensorBoard run folder, a CSV of this script, or A+B[+...] of them")
    parser.add_argument("--out", type=Path, required=True, help="the CSV to write")
    parser.add_argument("--bin-steps", type=int, default=50_000, help="env steps per bin (each scalar's mean over it)")
    options = parser.parse_args(argv)
    if options.bin_steps < 1:
        parser.error(f"--bin-steps must be a positive number of env steps, got {options.bin_steps}")
    try:
        curves = read_scalars(options.source)
    except FileNotFoundError as error:
        parser.error(str(error))
    if not curves:
        parser.error(f"{options.source!r} holds no scalars")
    options.out.parent.mkdir(parents=True, exist_ok=True)
    rows = write_scalars_csv(options.out, curves, options.bin_steps)
    last = max(int(steps[-1]) for steps, _ in curves.values())
    print(f"wrote {options.out}: {len(curves)} scalars, {rows} bins of {options.bin_steps} steps, to step {last}")


if __name__ == "__main__":
    main()
