"""Learning curves as in the paper's Figs. 3 and 4: mean and shaded standard error over seeds.

    python scripts/plot_learning_curves.py --runs DPPO_adaptive=logs/tb/DPPO_1,logs/tb/DPPO_2 \\
        --runs PPO=logs/tb/PPO_1 --out learning_curves.png

Each ``--runs METHOD=DIR[,DIR...]`` lists TensorBoard run folders (one per seed; a glob such as
``'logs/tb/Go2Biped-v0/DPPO_*'`` works too); a seed trained in several folders, such as a stage branched off with
``-i`` into a new one, is ``DIR+DIR[+...]``, in training order (each folder's scalars replace the earlier ones' from
its first step on). A seed's kept scalar log (the ``scalars.csv`` of ``scripts/keep_run.py`` or
``scripts/export_scalars.py``) stands wherever a folder does, ``CSV+DIR`` for a seed resumed in a new session.
Panels: total reward per episode (``rollout/ep_rew_mean``), the Linear Tracking reward (``go2/reward/linear_tracking``) and the
policy entropy (``-train/entropy_loss``), against environment steps; ``--tags`` plots other scalars instead
(for example ``go2/balance_assist``, the stage-1 curriculum), ``--max-steps`` ends the curves there, and ``--smooth
STEPS`` plots each seed's mean over the last STEPS env steps (a scalar logged per ended episode, such as
``go2/episode_length/four_legged_start``, swings from 0 to 1000 between rollouts). Seeds
are aligned on the steps of the longest one by linear interpolation, each within its own steps: a seed that ends
early (one that gave up) leaves the mean and the band there, and the legend counts the seeds that reach the end.
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_dppo.common.scalar_logs import read_scalars

#: The default panels: tag -> (panel title, sign); the entropy is logged as a loss, its negative.
PANELS = {
    "rollout/ep_rew_mean": ("Total reward", 1.0),
    "go2/reward/linear_tracking": ("Linear tracking reward", 1.0),
    "train/entropy_loss": ("Policy entropy", -1.0),
}


def trailing_mean(steps: np.ndarray, values: np.ndarray, window: float) -> np.ndarray:
    """Each value replaced by the mean of the values logged in the ``window`` steps up to and including its own."""
    sums = np.concatenate([[0.0], np.cumsum(values)])
    first = np.searchsorted(steps, steps - window, side="right")
    last = np.arange(1, len(steps) + 1)
    return (sums[last] - sums[first]) / (last - first)


def mean_and_stderr(
    curves: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Curves of several seeds on the steps of the longest: steps, mean, standard error of the mean (0 where one seed
    is left) and the number of seeds, each seed counted within its own steps only."""
    steps = max((s for s, _ in curves), key=lambda s: s[-1])
    values = np.stack([np.where((steps >= s[0]) & (steps <= s[-1]), np.interp(steps, s, v), np.nan) for s, v in curves])
    counts = np.sum(~np.isnan(values), axis=0)
    mean = np.nanmean(values, axis=0)  # the longest seed is in every column
    deviations = np.nan_to_num(values - mean)
    stderr = np.sqrt(np.sum(deviations**2, axis=0) / np.maximum(counts - 1, 1)) / np.sqrt(counts)
    return steps, mean, np.where(counts > 1, stderr, 0.0), counts


def expand(paths: str) -> list[str]:
    """The seeds of ``DIR[,DIR...]``: each glob's matches, or a ``DIR+DIR[+...]`` seed whose sources all exist."""
    found = []
    for pattern in filter(None, paths.split(",")):
        if "+" in pattern:
            missing = [part for part in pattern.split("+") if not (Path(part).is_dir() or Path(part).is_file())]
            if missing:
                raise SystemExit(f"--runs: no TensorBoard run folder or scalar log {missing[0]!r} (in {pattern!r})")
            found.append(pattern)
        else:
            found += sorted(glob.glob(pattern))
    if not found:
        raise SystemExit(f"no TensorBoard run folder or scalar log matches {paths!r}")
    return found


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--runs", action="append", required=True, metavar="METHOD=DIR[,DIR...]")
    parser.add_argument("--out", type=Path, default=Path("learning_curves.png"))
    parser.add_argument("--tags", nargs="+", default=list(PANELS), help="TensorBoard scalars, one panel each")
    parser.add_argument("--max-steps", type=float, help="plot up to this many steps (e.g. 5.3e6: stage 1 alone)")
    parser.add_argument("--smooth", type=float, help="each seed's trailing mean over this many env steps (e.g. 2.5e5)")
    args = parser.parse_args(argv)
    panels = [(tag, *PANELS.get(tag, (tag, 1.0))) for tag in args.tags]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    axes = axes[0]
    for index, spec in enumerate(args.runs):
        method, _, paths = spec.partition("=")
        if not method or not paths:
            raise SystemExit(f"--runs {spec!r}: expected METHOD=DIR[,DIR...]")
        seeds = [read_scalars(run_dir, args.tags, args.max_steps) for run_dir in expand(paths)]
        for ax, (tag, title, sign) in zip(axes, panels, strict=True):
            curves = [seed[tag] for seed in seeds if tag in seed]
            if not curves:
                continue
            if args.smooth:
                curves = [(s, trailing_mean(s, v, args.smooth)) for s, v in curves]
            steps, mean, stderr, counts = mean_and_stderr([(s, sign * v) for s, v in curves])
            ended = f", {len(curves) - counts[-1]} ending early" if counts[-1] < len(curves) else ""
            color = f"C{index % 10}"  # a method's colour in every panel, also where another method has no curve
            label = f"{method} ({len(curves)} seed{'' if len(curves) == 1 else 's'}{ended})"
            ax.plot(steps, mean, color=color, label=label)
            ax.fill_between(steps, mean - stderr, mean + stderr, color=color, alpha=0.25)
            ax.set(title=title, xlabel="environment steps")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
