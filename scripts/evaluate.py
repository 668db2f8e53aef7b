"""The paper's evaluation (section V-B): Tables II, III and IV, and Fig. 5, for trained models.

    python scripts/evaluate.py --model DPPO_adaptive=logs/dppo/Go2Biped-v0_1
    python scripts/evaluate.py --model DPPO_adaptive=logs/dppo/Go2Biped-v0_1,logs/dppo/Go2Biped-v0_2 \\
        --model PPO=logs/ppo/Go2Biped-v0_1 --n-envs 4000 --out results/

Each ``--model METHOD=PATH[,PATH...]`` names a method and its runs (zoo run folders or model
zips, as every script takes a trained model); several runs of a method (seeds) are aggregated as mean +- std.
For every target velocity vx in {0, +-0.2, +-0.5, +-0.8} (in distribution) and +-1.0 (out of distribution), with
vy = wyaw = 0, ``--n-envs`` envs run one episode of ``--n-steps`` steps; then the same at 1 m/s
with 10 N down on each forearm. Metrics are defined in :mod:`go2_biped_env.evaluation`.
The env is the training env (its saved ``env_kwargs``, randomization included) without pushes
and with every episode starting on four legs (:func:`go2_biped_env.evaluation.evaluation_env_kwargs`).
Writes ``results.csv``, ``results.json``, ``tables.md`` and ``fig5_tracking.png`` to ``--out``.

    python scripts/evaluate.py --scenario cart --model DPPO_adaptive=logs/dppo/Go2Biped-v0_1

``--scenario cart|probe|payload`` instead runs ``--n-episodes`` episodes of that loco-manipulation
scenario (Go2BipedCart-v0, Go2BipedProbe-v0, Go2BipedPayload-v0; paper section V-D) and reports
its metrics (success, tracking, and the scenario's own, e.g. cart displacement or contact force)
in ``scenario_<name>.md`` and ``.json``. The env is the run's task with the scenario's defaults (upright starts,
0.3 m/s, no randomization, no pushes; :func:`go2_biped_env.scenarios.scenario_env_kwargs`).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from go2_biped_env.evaluation import (
    FOREARM_TEST_FORCE,
    FOREARM_TEST_VX,
    IN_DISTRIBUTION_VX,
    OUT_OF_DISTRIBUTION_VX,
    TrackingResult,
    evaluation_env_kwargs,
    mean_std,
    paper_tables,
    run_protocol,
    success_rate_drop,
)
from go2_biped_env.scenarios import run_scenario_episodes, scenario_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.zoo import load_trained

NO_FORCE, FOREARM = "none", "forearm_10N"
SCENARIOS = {"cart": "Go2BipedCart-v0", "probe": "Go2BipedProbe-v0", "payload": "Go2BipedPayload-v0"}


def evaluate_run(path: str, n_envs: int, n_steps: int, seed: int, bar: tqdm) -> list[tuple[str, TrackingResult]]:
    """All protocol conditions for one model: [(force condition, result)]."""
    trained = load_trained(path)
    env_kwargs = evaluation_env_kwargs(trained.env_kwargs)

    def run(vx: float, forearm_force: tuple[float, float, float] | None = None) -> TrackingResult:
        kwargs = dict(env_kwargs)
        if forearm_force is not None:
            kwargs["perturbations"] = {**kwargs["perturbations"], "forearm_force": forearm_force}
        return run_protocol(
            trained.act, make_go2_vec_env, vx, n_envs=n_envs, n_steps=n_steps, seed=seed, progress=bar.update, **kwargs
        )

    results = [(NO_FORCE, run(vx)) for vx in sorted(IN_DISTRIBUTION_VX + OUT_OF_DISTRIBUTION_VX)]
    results.append((FOREARM, run(FOREARM_TEST_VX, FOREARM_TEST_FORCE)))
    return results


#: The paper's Tables II-IV, printed beside ours.
PAPER_TABLES = paper_tables()


def fmt(mean_and_std: tuple[float, float] | float | None) -> str:
    """``mean ± std``; a bare float is a percentage; None (undefined) is a dash."""
    if mean_and_std is None:
        return "–"
    if isinstance(mean_and_std, float):
        return f"{mean_and_std:.2f}%"
    return f"{mean_and_std[0]:.3f} ± {mean_and_std[1]:.3f}"


def paper_rows(table: str, methods: list[str]) -> list[str]:
    """The paper's rows of ``table`` for the methods evaluated here (all of them when none is a paper method)."""
    shown = [m for m in PAPER_TABLES if m in methods] or list(PAPER_TABLES)
    return [f"| {m} (paper) | " + " | ".join(fmt(cell) for cell in PAPER_TABLES[m][table]) + " |" for m in shown]


def tables(per_method: dict[str, list[list[tuple[str, TrackingResult]]]]) -> str:
    """Markdown tables laid out like the paper's Tables II, III and IV, with the paper's rows below ours."""

    def select(runs, force: str, vxs: tuple[float, ...]) -> list[TrackingResult]:
        """One result per run: the mean over the target velocities ``vxs``."""
        rows = []
        for run in runs:
            chosen = [r for f, r in run if f == force and r.target_vx in vxs]
            rows.append(
                TrackingResult(
                    float("nan"),
                    *(float(np.mean([getattr(r, k) for r in chosen])) for k in ("success_rate", "x_rmse", "y_rmse")),
                    chosen[0].n_envs,
                    chosen[0].n_steps,
                )
            )
        return rows

    lines = [
        "Table II: mean over the in-distribution target velocities",
        "",
        "| Method | Success Rate ↑ | x_RMSE ↓ | y_RMSE ↓ |",
        "|---|---|---|---|",
    ]
    for method, runs in per_method.items():
        agg = mean_std(select(runs, NO_FORCE, IN_DISTRIBUTION_VX))
        lines.append(f"| {method} | {fmt(agg['success_rate'])} | {fmt(agg['x_rmse'])} | {fmt(agg['y_rmse'])} |")
    lines += paper_rows("II", list(per_method))
    lines += [
        "",
        "Table III: out-of-distribution target velocities",
        "",
        "| Method | 1 m/s Success ↑ | x_RMSE ↓ | y_RMSE ↓ | -1 m/s Success ↑ | x_RMSE ↓ | y_RMSE ↓ |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, runs in per_method.items():
        cells = []
        for vx in (1.0, -1.0):
            agg = mean_std(select(runs, NO_FORCE, (vx,)))
            cells += [fmt(agg["success_rate"]), fmt(agg["x_rmse"]), fmt(agg["y_rmse"])]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += paper_rows("III", list(per_method))
    lines += [
        "",
        f"Table IV: {abs(FOREARM_TEST_FORCE[2]):.0f} N down on each forearm at {FOREARM_TEST_VX} m/s",
        "",
        "| Method | Success Rate ↑ | Success Rate Drop ↓ | x_RMSE ↓ | y_RMSE ↓ |",
        "|---|---|---|---|---|",
    ]
    for method, runs in per_method.items():
        forced = mean_std(select(runs, FOREARM, (FOREARM_TEST_VX,)))
        free = mean_std(select(runs, NO_FORCE, (FOREARM_TEST_VX,)))
        drop = success_rate_drop(forced["success_rate"][0], free["success_rate"][0])
        lines.append(
            f"| {method} | {fmt(forced['success_rate'])} | {fmt(drop)} | {fmt(forced['x_rmse'])} | {fmt(forced['y_rmse'])} |"
        )
    lines += paper_rows("IV", list(per_method))
    return "\n".join(lines) + "\n"


def plot_fig5(per_method: dict[str, list[list[tuple[str, TrackingResult]]]], path: Path) -> None:
    """Success rate and x error against the target velocity, one line (mean +- std over runs) per method."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for method, runs in per_method.items():
        by_vx: dict[float, list[TrackingResult]] = defaultdict(list)
        for run in runs:
            for force, result in run:
                if force == NO_FORCE:
                    by_vx[result.target_vx].append(result)
        vxs = sorted(by_vx)
        for ax, key in zip(axes, ("success_rate", "x_rmse"), strict=True):
            stats = [mean_std(by_vx[vx])[key] for vx in vxs]
            mean, std = np.array([s[0] for s in stats]), np.array([s[1] for s in stats])
            ax.plot(vxs, mean, marker="o", label=method)
            ax.fill_between(vxs, mean - std, mean + std, alpha=0.2)
    axes[0].set(xlabel="target velocity [m/s]", ylabel="success rate", title="(a) Success rate")
    axes[1].set(xlabel="target velocity [m/s]", ylabel="x_RMSE [m/s]", title="(b) X tracking error")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.axvspan(-1.05, -0.9, color="grey", alpha=0.1)
        ax.axvspan(0.9, 1.05, color="grey", alpha=0.1)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def evaluate_scenario(name: str, methods: dict[str, list[str]], n_episodes: int, n_steps: int, seed: int, out: Path) -> None:
    """Scenario metrics of every run, mean +- std per method, as a markdown table and JSON."""
    per_method = {}
    for method, paths in methods.items():
        runs = []
        for path in paths:
            trained = load_trained(path)
            runs.append(
                run_scenario_episodes(
                    SCENARIOS[name],
                    trained.act,
                    n_episodes,
                    seed=seed,
                    max_episode_steps=n_steps,
                    **scenario_env_kwargs(trained.env_kwargs),
                )
            )
        per_method[method] = runs
    keys = [k for k in per_method[next(iter(per_method))][0] if k != "episodes"]
    lines = [
        f"Scenario {name} ({SCENARIOS[name]}), {n_episodes} episodes of up to {n_steps} steps per model",
        "",
        "| Method | " + " | ".join(keys) + " |",
        "|---" * (len(keys) + 1) + "|",
    ]
    for method, runs in per_method.items():
        cells = [fmt((float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs])))) for k in keys]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    report = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"scenario_{name}.md").write_text(report)
    (out / f"scenario_{name}.json").write_text(json.dumps(per_method, indent=1, default=float))
    print(report)
    print(f"wrote {out}/scenario_{name}.md and .json")


def parse_models(specs: list[str]) -> dict[str, list[str]]:
    """``--model METHOD=PATH[,PATH...]`` arguments as {method: paths}; a method given twice gets the paths of both."""
    methods: dict[str, list[str]] = {}
    for spec in specs:
        method, _, paths = spec.partition("=")
        runs = [p for p in paths.split(",") if p]
        if not method or not runs:
            raise SystemExit(f"--model {spec!r}: expected METHOD=PATH[,PATH...]")
        methods.setdefault(method, []).extend(runs)
    return methods


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", action="append", required=True, metavar="METHOD=PATH[,PATH...]")
    parser.add_argument("--n-envs", type=int, default=64, help="envs per target velocity (the paper: 4000)")
    parser.add_argument("--n-steps", type=int, default=1000, help="episode length (the paper: 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), help="evaluate a loco-manipulation scenario instead")
    parser.add_argument("--n-episodes", type=int, default=10, help="episodes per model, with --scenario")
    args = parser.parse_args(argv)
    if not 1 <= args.n_envs <= 4000:
        raise SystemExit(f"--n-envs {args.n_envs} must be in [1, 4000]")
    methods = parse_models(args.model)
    if args.scenario:
        evaluate_scenario(args.scenario, methods, args.n_episodes, args.n_steps, args.seed, args.out)
        return
    n_conditions = len(IN_DISTRIBUTION_VX) + len(OUT_OF_DISTRIBUTION_VX) + 1
    total = sum(len(paths) for paths in methods.values()) * n_conditions * args.n_steps
    per_method: dict[str, list[list[tuple[str, TrackingResult]]]] = {}
    # On a terminal, a live bar; in a log (stderr not a terminal), no bar and one line per evaluated model.
    with tqdm(total=total, desc="evaluating", unit="step", disable=None) as bar:
        for method, paths in methods.items():
            per_method[method] = []
            for path in paths:
                per_method[method].append(evaluate_run(path, args.n_envs, args.n_steps, args.seed, bar))
                if bar.disable:
                    print(f"evaluated {method} = {path}", file=sys.stderr, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [
        {"method": method, "model": path, "force": force, **result.as_dict()}
        for method, runs in per_method.items()
        for path, run in zip(methods[method], runs, strict=True)
        for force, result in run
    ]
    with open(args.out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (args.out / "results.json").write_text(json.dumps(rows, indent=1))
    report = tables(per_method)
    (args.out / "tables.md").write_text(report)
    plot_fig5(per_method, args.out / "fig5_tracking.png")
    print(report)
    print(f"wrote {args.out}/results.csv, results.json, tables.md, fig5_tracking.png")


if __name__ == "__main__":
    main()
