"""The paper's evaluation (section V-B): Tables II, III and IV, and Fig. 5, for trained models, judged alike.

    python scripts/evaluate.py --model DPPO_adaptive=logs/dppo/Go2Biped-v0_1
    python scripts/evaluate.py --model DPPO_adaptive=logs/dppo/Go2Biped-v0_1,logs/dppo/Go2Biped-v0_2 \\
        --model PPO=logs/ppo/Go2Biped-v0_1 --n-envs 4000 --out results/

Each ``--model METHOD=PATH[,PATH...]`` names a method and its runs (zoo run folders or model
zips, as every script takes a trained model); several runs of a method (seeds) are aggregated as mean +- std
(ddof 1) with a t interval over runs; one run gets the interval of its episodes (Wilson's for success, a bootstrap
for RMSE). For every target velocity vx in {0, +-0.2, +-0.5, +-0.8} (in distribution) and +-1.0 (out of
distribution), with vy = wyaw = 0, ``--n-envs`` episodes (default 1000) run ``--n-steps`` steps each, every one
starting on four legs; then the same at 1 m/s with 10 N down on each forearm. Success requires standing up
within 2 s and living to the time limit on the hind legs; metrics are defined in :mod:`go2_biped_env.evaluation`.
Where DPPO_adaptive and other methods are evaluated, the paper's claim is measured below Table IV: DPPO_adaptive's
success under the forearm force minus each other method's, with a bootstrap interval over runs and then their
episodes (:func:`go2_biped_env.evaluation.success_difference`).

Every model is judged in the same env, the protocol ``paper_v3``
(:data:`go2_biped_env.evaluation.PAPER_PROTOCOL`): task version 3's terminations, observation noise and
initial joint noise, no pushes, and the randomization on (the task's ranges, the zoo YAMLs'; the headline) and off
(``--randomization``). A run keeps only its policy's interface from its recorded settings. A model trained on
another task version is refused unless ``--allow-other-task``; a bare ``.zip`` needs ``--env-kwargs``. Each run's
envs draw their own seeds (from ``--seed`` and the run's path).

Beyond the paper's tables, in the same settings (:mod:`go2_biped_env.evaluation`): turning (the yaw-rate error under
+-0.5 rad/s, half an episode each way), walking straight at 0.3 m/s with no yaw command (the heading's change and the
yaw-rate RMSE), survival at 0.5 m/s with the task's training pushes and, where ``MENAGERIE_ROOT`` names the
official Go2 model, on that model. Writes ``results.csv``, ``results.json`` (the pushes and official-model walks as
their conditions), ``headings.json``, ``tables.md`` and ``fig5_tracking.png`` to ``--out``, and each model's
results, as it finishes, to ``--out/per_model/<digest>.json``. With ``--reuse``, a model whose record is there (the
same weights, statistics and env settings, evaluated with the same options, seed and protocol) is read back
instead of evaluated again: a comparison of many seeds can be evaluated a few models at a time, or go on after an
interruption, and its tables are those of one call. A risk-conditioned
model (DPPO with ``alpha_range``) is evaluated at ``--alpha A`` (recorded in every row), and refused without it;
``--alpha cv`` gives each state the alpha of eq. (8) at the end of training from the CV of the model's own predicted
return there (:class:`sb3_dppo.common.callbacks.OnlineRiskRule`, its critic reading the neutral alpha 0), and prints
the alphas it set and the CVs it read. Several, ``--alpha -0.2 0 0.2 0.5 cv``, evaluate each model at each (rows
``METHOD (alpha=A)``) and draw the trade-off, ``alpha_tradeoff.png``: robustness (Table IV, the training pushes)
and tracking (Table II) against alpha, with each robustness figure's trend against alpha (a Cochran-Armitage test, the
runs as strata). ``--robustness-episodes N`` runs N episodes (not ``--n-envs``) under the forearm
force and under the training pushes, the trade-off's robustness figures, for tighter intervals there at little cost.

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
import hashlib
import json
import math
import sys
import zlib
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats
from tqdm import tqdm

from go2_biped_env.evaluation import (
    FOREARM_TEST_FORCE,
    FOREARM_TEST_VX,
    IN_DISTRIBUTION_VX,
    OFFICIAL_ROBOT,
    OUT_OF_DISTRIBUTION_VX,
    PAPER_PROTOCOL,
    PUSH_TEST_VX,
    STAND_UP_DEADLINE_S,
    STRAIGHT_VX,
    TRAINING_PUSHES,
    TURN_YAW_RATE,
    HeadingResult,
    TrackingResult,
    judged_env_kwargs,
    mean_std,
    paper_tables,
    run_heading,
    run_protocol,
    success_difference,
    success_rate_drop,
    trend_test,
)
from go2_biped_env.robot import official_model_available
from go2_biped_env.scenarios import run_scenario_episodes, scenario_env_kwargs
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo.common.callbacks import OnlineRiskRule
from sb3_dppo.common.checkpoints import atomic_write
from sb3_dppo.common.risk_conditioning import alpha_argument
from sb3_dppo.run_folder import ALLOW_PICKLE_HELP, PickleRefusedError, TrainedModel, load_trained

NO_FORCE, FOREARM = "none", "forearm_10N"
#: The conditions beyond the paper's tables at PUSH_TEST_VX: the training pushes, and the official Go2 model.
TRAINING_PUSH, OFFICIAL = "training_pushes", "official_go2"
#: The conditions that ``--robustness-episodes`` runs longer: the forearm force and the training pushes.
ROBUSTNESS = (FOREARM, TRAINING_PUSH)
#: The heading checks: turning both ways (half an episode each) and walking straight.
HEADING_CHECKS = {
    "turn_left": (0.0, 0.0, TURN_YAW_RATE),
    "turn_right": (0.0, 0.0, -TURN_YAW_RATE),
    "straight": (STRAIGHT_VX, 0.0, 0.0),
}
SCENARIOS = {"cart": "Go2BipedCart-v0", "probe": "Go2BipedProbe-v0", "payload": "Go2BipedPayload-v0"}
#: The randomization conditions, the headline first.
RANDOMIZATIONS = {"on": True, "off": False}
Run = list[tuple[str, str, TrackingResult]]  # (randomization, force condition, result) of one model
Checks = list[tuple[str, str, HeadingResult]]  # (randomization, heading check, result) of one model


def heading_steps(check: str, n_steps: int) -> int:
    """Episode length of a heading check: half an episode per turning direction, a whole one walking straight."""
    return n_steps if check == "straight" else max(1, n_steps // 2)


def steps_per_model(n_steps: int, n_randomizations: int, official: bool) -> int:
    """The env steps (per env) that one model's evaluation takes, for the progress bar."""
    tracking = len(IN_DISTRIBUTION_VX) + len(OUT_OF_DISTRIBUTION_VX) + 2 + int(official)  # forearm, pushes
    return n_randomizations * (tracking * n_steps + sum(heading_steps(c, n_steps) for c in HEADING_CHECKS))


def run_seed(base_seed: int, path: str) -> int:
    """The seed of a run's evaluation envs: its own, so that runs' evaluation noise is independent."""
    return base_seed + zlib.crc32(str(path).encode()) % 1_000_000


def evaluate_run(
    trained: TrainedModel,
    n_envs: int,
    n_steps: int,
    seed: int,
    bar: tqdm,
    randomizations: list[str],
    allow_other_task: bool = False,
    env_kwargs: dict | None = None,
    official: bool = False,
    robustness_envs: int | None = None,
) -> tuple[Run, Checks]:
    """All protocol conditions for one model, [(randomization, condition, result)], and the heading checks; with
    ``official``, the walk at PUSH_TEST_VX on the official Go2 model too. ``robustness_envs`` episodes (default
    ``n_envs``) run under the forearm force and under the training pushes."""
    recorded = trained.env_kwargs or env_kwargs
    results: Run = []
    checks: Checks = []
    for randomization in randomizations:
        judged = judged_env_kwargs(recorded, RANDOMIZATIONS[randomization], allow_other_task=allow_other_task)

        def run(vx: float, judged: dict = judged, episodes: int = n_envs, **overrides: object) -> TrackingResult:
            kwargs = {**judged, **overrides}
            return run_protocol(
                trained.act, make_go2_vec_env, vx, n_envs=episodes, n_steps=n_steps, seed=seed, progress=bar.update, **kwargs
            )

        robust = robustness_envs or n_envs

        forearm = {"perturbations": {**judged["perturbations"], "forearm_force": FOREARM_TEST_FORCE}}
        results += [(randomization, NO_FORCE, run(vx)) for vx in sorted(IN_DISTRIBUTION_VX + OUT_OF_DISTRIBUTION_VX)]
        results.append((randomization, FOREARM, run(FOREARM_TEST_VX, episodes=robust, **forearm)))
        results.append((randomization, TRAINING_PUSH, run(PUSH_TEST_VX, episodes=robust, **TRAINING_PUSHES)))
        if official:
            results.append((randomization, OFFICIAL, run(PUSH_TEST_VX, **OFFICIAL_ROBOT)))
        for check, command in HEADING_CHECKS.items():
            steps = heading_steps(check, n_steps)
            result = run_heading(trained.act, make_go2_vec_env, command, n_envs, steps, seed, bar.update, **judged)
            checks.append((randomization, check, result))
    return results, checks


#: The folder of ``--out`` that keeps each evaluated model's results, for ``--reuse``.
RECORDS = "per_model"


def record_path(out: Path, trained: TrainedModel, settings: dict) -> Path:
    """Where one model's results under ``settings`` (the evaluation's options, its seed and protocol) are kept: a
    file named by the digest of the model (:meth:`TrainedModel.fingerprint`) and of the settings."""
    digest = hashlib.sha256(trained.fingerprint().encode())
    digest.update(json.dumps(settings, sort_keys=True, default=repr).encode())
    return out / RECORDS / f"{digest.hexdigest()}.json"


def write_record(path: Path, model: str, settings: dict, run: Run, checks: Checks) -> None:
    """One model's results, as :func:`read_record` reads them back; written whole or not at all."""
    record = {
        "model": model,
        "settings": settings,
        "tracking": [{"randomization": r, "condition": c, **result.as_dict()} for r, c, result in run],
        "headings": [{"randomization": r, "check": c, **result.as_dict()} for r, c, result in checks],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(lambda temporary: Path(temporary).write_text(json.dumps(record, indent=1)), path)


def read_record(path: Path) -> tuple[Run, Checks]:
    """The results that :func:`write_record` kept."""
    record = json.loads(path.read_text())
    run = [(row.pop("randomization"), row.pop("condition"), TrackingResult(**row)) for row in record["tracking"]]
    checks = [
        (row.pop("randomization"), row.pop("check"), HeadingResult(**{**row, "command": tuple(row["command"])}))
        for row in record["headings"]
    ]
    return run, checks


#: The paper's Tables II-IV, printed beside ours.
PAPER_TABLES = paper_tables()
#: Our Tables II-IV are the paper's Tables II-IV of its PDF, which its LaTeX source numbers III-V.
PAPER_LABELS = {"II": "tab: average", "III": "tab: robustness_ood_vel", "IV": "tab: robustness_force"}


def rule_summary(trained: TrainedModel) -> str:
    """The alphas that ``--alpha cv`` set over every state it saw, and the CVs it read."""
    alphas, cvs = np.asarray(trained.rule_alphas), np.asarray(trained.rule_cvs)
    return (
        f"--alpha cv set alpha median {np.median(alphas):.3f} (5-95 %: {np.percentile(alphas, 5):.3f} to "
        f"{np.percentile(alphas, 95):.3f}) from CV median {np.median(cvs):.3f} over {len(alphas)} states"
    )


def fmt(mean_and_std: tuple[float, float | None] | float | None) -> str:
    """``mean ± std`` (no spread for one run); a bare float is a percentage; None (undefined) is a dash."""
    if mean_and_std is None:
        return "–"
    if isinstance(mean_and_std, float):
        return f"{mean_and_std:.2f}%"
    mean, std = mean_and_std
    return f"{mean:.3f}" if std is None else f"{mean:.3f} ± {std:.3f}"


def defined_mean(values: list[float]) -> float:
    """The mean of the finite values; NaN where there are none (a metric taken from standing, of a run that never
    stood)."""
    finite = [value for value in values if math.isfinite(value)]
    return float(np.mean(finite)) if finite else math.nan


def defined_runs(per_run: list[float]) -> tuple[list[float], str]:
    """The runs' finite values, and the note ``" (k of n runs)"`` where some run has none, so that a metric taken from
    standing averages the runs that stood, and says how many they are."""
    finite = [value for value in per_run if math.isfinite(value)]
    return finite, "" if len(finite) == len(per_run) else f" ({len(finite)} of {len(per_run)} runs)"


def cell(runs_results: list[list[TrackingResult]], key: str) -> str:
    """One table cell over runs, each a list of per-velocity results averaged (over the velocities where the metric is
    defined): the mean, ± std over runs (ddof 1), and a 95 % interval: over runs (t) with several, else from the
    run's episodes. Runs without the metric at any velocity are left out, and counted (:func:`defined_runs`)."""
    per_run = [defined_mean([getattr(r, key) for r in results]) for results in runs_results]
    finite, note = defined_runs(per_run)
    if not finite:
        return "–" + note
    mean = float(np.mean(finite))
    if len(finite) > 1:
        std = float(np.std(finite, ddof=1))
        half = float(stats.t.ppf(0.975, len(finite) - 1)) * std / math.sqrt(len(finite))
        return f"{mean:.3f} ± {std:.3f} [{mean - half:.3f}, {mean + half:.3f}]{note}"
    if len(per_run) > 1:
        return f"{mean:.3f}{note}"
    results = runs_results[0]
    bounds = {"success_rate": "success", "x_rmse": "x_rmse"}.get(key)
    if bounds is None:
        return f"{mean:.3f}"
    if len(results) == 1:
        low, high = getattr(results[0], f"{bounds}_low"), getattr(results[0], f"{bounds}_high")
    else:  # independent velocities: the half-widths of their intervals add in quadrature in the average
        halves = [(getattr(r, f"{bounds}_high") - getattr(r, f"{bounds}_low")) / 2 for r in results]
        half = math.sqrt(sum(h * h for h in halves)) / len(halves)
        low, high = mean - half, mean + half
        if key == "success_rate":
            low, high = max(0.0, low), min(1.0, high)
    return f"{mean:.3f} [{low:.3f}, {high:.3f}]"


def paper_rows(table: str, methods: list[str]) -> list[str]:
    """The paper's rows of ``table`` for the methods evaluated here (all of them when none is a paper method)."""
    shown = [m for m in PAPER_TABLES if m in methods] or list(PAPER_TABLES)
    return [f"| {m} (paper) | " + " | ".join(fmt(c) for c in PAPER_TABLES[m][table]) + " |" for m in shown]


def tables(per_method: dict[str, list[Run]], n_episodes: int, randomization: str) -> str:
    """Markdown tables laid out like the paper's Tables II, III and IV, for one randomization condition, with the
    paper's rows below ours and what each row averages said above it."""

    def select(runs: list[Run], force: str, vxs: tuple[float, ...]) -> list[list[TrackingResult]]:
        return [[r for rnd, f, r in run if rnd == randomization and f == force and r.target_vx in vxs] for run in runs]

    n_runs = ", ".join(f"{method} {len(runs)}" for method, runs in per_method.items())
    headline = "the headline" if randomization == "on" else "beside the headline"
    lines = [
        f"Protocol {PAPER_PROTOCOL.name}, randomization {randomization} ({headline}); {n_episodes} episodes per "
        f"velocity and run, each starting on four legs; runs per row: {n_runs}.",
        f"Success: stood up within {STAND_UP_DEADLINE_S:.0f} s, then lived to the time limit on the hind legs. RMSE over "
        "whole episodes (the paper's); brackets: 95 % intervals (over runs with several, else over episodes). A metric "
        "taken from standing averages the runs that stood: (k of n runs) where some never did.",
        "",
        f"Table II (the paper's \\label{{{PAPER_LABELS['II']}}}): mean over the in-distribution velocities "
        f"{', '.join(f'{v:g}' for v in IN_DISTRIBUTION_VX)} m/s",
        "",
        "| Method | Success Rate ↑ | x_RMSE ↓ | y_RMSE ↓ | survival (paper's literal success) | x_RMSE from standing | "
        "upright fraction |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, runs in per_method.items():
        chosen = select(runs, NO_FORCE, IN_DISTRIBUTION_VX)
        keys = ("success_rate", "x_rmse", "y_rmse", "survival_rate", "x_rmse_upright", "upright_fraction")
        lines.append(f"| {method} | " + " | ".join(cell(chosen, k) for k in keys) + " |")
    lines += paper_rows("II", list(per_method))
    lines += [
        "",
        f"Table III (the paper's \\label{{{PAPER_LABELS['III']}}}): out-of-distribution target velocities",
        "",
        "| Method | 1 m/s Success ↑ | x_RMSE ↓ | y_RMSE ↓ | -1 m/s Success ↑ | x_RMSE ↓ | y_RMSE ↓ |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, runs in per_method.items():
        cells = []
        for vx in (1.0, -1.0):
            chosen = select(runs, NO_FORCE, (vx,))
            cells += [cell(chosen, k) for k in ("success_rate", "x_rmse", "y_rmse")]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += paper_rows("III", list(per_method))
    lines += [
        "",
        f"Table IV (the paper's \\label{{{PAPER_LABELS['IV']}}}): {abs(FOREARM_TEST_FORCE[2]):.0f} N down on each "
        f"forearm at {FOREARM_TEST_VX} m/s, from the first upright step; the drop is against Table III's "
        f"{FOREARM_TEST_VX} m/s" + robustness_episodes_note(per_method, randomization, n_episodes),
        "",
        "| Method | Success Rate ↑ | Success Rate Drop ↓ | x_RMSE ↓ | y_RMSE ↓ |",
        "|---|---|---|---|---|",
    ]
    for method, runs in per_method.items():
        forced, free = select(runs, FOREARM, (FOREARM_TEST_VX,)), select(runs, NO_FORCE, (FOREARM_TEST_VX,))
        drop = success_rate_drop(
            float(np.mean([r[0].success_rate for r in forced])), float(np.mean([r[0].success_rate for r in free]))
        )
        cells = [cell(forced, "success_rate"), fmt(drop), cell(forced, "x_rmse"), cell(forced, "y_rmse")]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += paper_rows("IV", list(per_method))
    forced_outcomes = {
        method: [(round(r[0].success_rate * r[0].n_envs), r[0].n_envs) for r in select(runs, FOREARM, (FOREARM_TEST_VX,))]
        for method, runs in per_method.items()
    }
    lines += claim_rows(forced_outcomes)
    return "\n".join(lines) + "\n"


def robustness_episodes_note(per_method: dict[str, list[Run]], randomization: str, n_episodes: int) -> str:
    """``"; N episodes per run under the forearm force and the training pushes"`` where those conditions ran another
    number of episodes than the velocities (``--robustness-episodes``), else nothing."""
    counts = {
        r.n_envs
        for runs in per_method.values()
        for run in runs
        for rnd, f, r in run
        if rnd == randomization and f in ROBUSTNESS
    }
    if counts <= {n_episodes}:
        return ""
    return f"; {', '.join(map(str, sorted(counts)))} episodes per run under the forearm force and the training pushes"


#: The method whose Table IV success the paper claims is higher than every other's.
CLAIM_METHOD = "DPPO_adaptive"


def claim_rows(forced_outcomes: dict[str, list[tuple[int, int]]]) -> list[str]:
    """The paper's claim, measured: :data:`CLAIM_METHOD`'s success under the forearm force minus each other method's,
    with a bootstrap interval over runs and their episodes, beside the paper's difference; nothing unless both are
    evaluated."""
    if CLAIM_METHOD not in forced_outcomes or len(forced_outcomes) < 2:
        return []
    ours = forced_outcomes[CLAIM_METHOD]
    lines = [
        "",
        f"The paper's claim (Table IV): {CLAIM_METHOD} keeps more success under the forearm force than the other "
        "methods. Its success minus each one's (means over runs), with a 95 % interval from a bootstrap over runs and "
        "then their episodes (over episodes only where a method has one run):",
        "",
        f"| {CLAIM_METHOD} minus | ours [95 % interval] | runs | the paper's | here |",
        "|---|---|---|---|---|",
    ]
    for method, theirs in forced_outcomes.items():
        if method == CLAIM_METHOD:
            continue
        difference, low, high = success_difference(ours, theirs)
        paper = (
            f"{PAPER_TABLES[CLAIM_METHOD]['IV'][0][0] - PAPER_TABLES[method]['IV'][0][0]:+.3f}"
            if method in PAPER_TABLES
            else "–"
        )
        verdict = "higher" if low > 0 else "lower" if high < 0 else "no difference shown"
        lines.append(
            f"| {method} | {difference:+.3f} [{low:+.3f}, {high:+.3f}] | {len(ours)} vs {len(theirs)} | {paper} | {verdict} |"
        )
    return lines


def beyond_table(
    per_method: dict[str, list[Run]], checks_per_method: dict[str, list[Checks]], randomization: str, official: bool
) -> str:
    """What a user asks beyond the paper's tables (issue 31): turning, holding a heading, the training pushes and,
    where it loads, the official Go2 model; each cell a mean over runs (± std with several)."""

    def over_runs(values: list[float]) -> str:
        finite, note = defined_runs(values)
        if not finite:
            return "–" + note
        return fmt((float(np.mean(finite)), float(np.std(finite, ddof=1)) if len(finite) > 1 else None)) + note

    def check(runs: list[Checks], name: str, key: str) -> list[float]:
        return [defined_mean([getattr(r, key) for rnd, c, r in run if rnd == randomization and c in name]) for run in runs]

    def survival(runs: list[Run], condition: str) -> list[float]:
        return [
            next(
                r.survival_rate for rnd, c, r in run if rnd == randomization and c == condition and r.target_vx == PUSH_TEST_VX
            )
            for run in runs
        ]

    header = [
        f"turning: yaw-rate error at ±{TURN_YAW_RATE:g} rad/s ↓",
        f"straight at {STRAIGHT_VX:g} m/s: heading change [°] ↓",
        "its yaw-rate RMSE [rad/s] ↓",
        f"survival at {PUSH_TEST_VX:g} m/s ↑",
        "with the training pushes ↑",
    ] + (["on the official Go2 ↑"] if official else [])
    lines = [
        "",
        f"Beyond the paper's tables (randomization {randomization}): yaw tracking from the first upright step, of the "
        "runs that stood (turning: half an episode each way; the heading change is the median over episodes), and "
        "survival over whole episodes "
        f"at {PUSH_TEST_VX:g} m/s: without pushes, with the task's training pushes"
        + (
            ", and without pushes on the official Go2 model (MENAGERIE_ROOT)"
            if official
            else "; the official Go2 row needs MENAGERIE_ROOT"
        ),
        "",
        "| Method | " + " | ".join(header) + " |",
        "|---|" + "---|" * len(header),
    ]
    for method, runs in per_method.items():
        checks = checks_per_method[method]
        cells = [
            over_runs(check(checks, ("turn_left", "turn_right"), "yaw_rate_error")),
            over_runs(check(checks, ("straight",), "heading_change_deg")),
            over_runs(check(checks, ("straight",), "yaw_rate_rmse")),
            over_runs(survival(runs, NO_FORCE)),
            over_runs(survival(runs, TRAINING_PUSH)),
        ] + ([over_runs(survival(runs, OFFICIAL))] if official else [])
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_fig5(per_method: dict[str, list[Run]], path: Path, randomization: str) -> None:
    """Success rate and x error against the target velocity, one line (mean +- std over runs) per method."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for method, runs in per_method.items():
        by_vx: dict[float, list[TrackingResult]] = defaultdict(list)
        for run in runs:
            for rnd, force, result in run:
                if rnd == randomization and force == NO_FORCE:
                    by_vx[result.target_vx].append(result)
        vxs = sorted(by_vx)
        for ax, key in zip(axes, ("success_rate", "x_rmse"), strict=True):
            summary = [mean_std(by_vx[vx])[key] for vx in vxs]
            mean = np.array([m for m, _ in summary])
            std = np.array([0.0 if s is None else s for _, s in summary])
            ax.plot(vxs, mean, marker="o", label=method)
            ax.fill_between(vxs, mean - std, mean + std, alpha=0.2)
    axes[0].set(
        xlabel="target velocity [m/s]", ylabel="success rate", title=f"(a) Success rate, randomization {randomization}"
    )
    axes[1].set(xlabel="target velocity [m/s]", ylabel="x_RMSE [m/s]", title="(b) X tracking error")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.axvspan(-1.05, -0.9, color="grey", alpha=0.1)
        ax.axvspan(0.9, 1.05, color="grey", alpha=0.1)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def by_method(per_method: dict[str, list[Run]], alphas: dict[str, float | str | None]) -> dict[str, list[tuple]]:
    """The rows of :func:`at_alphas` (``METHOD (alpha=A)``) grouped back by method: [(alpha, runs)] per method."""
    groups: dict[str, list[tuple[float | str, list[Run]]]] = defaultdict(list)
    for name, runs in per_method.items():
        groups[name.rsplit(" (alpha=", 1)[0]].append((alphas[name], runs))
    return groups


def alpha_trends(groups: dict[str, list[tuple]], randomization: str) -> list[str]:
    """Per method, the linear trend against alpha of each robustness figure (:func:`trend_test`, the runs as strata;
    ``cv`` left out): Table IV's success and survival under the training pushes."""
    figures = (
        ("Table IV success", FOREARM, FOREARM_TEST_VX, "success_rate"),
        ("push survival", TRAINING_PUSH, PUSH_TEST_VX, "survival_rate"),
    )
    lines = []
    for method, points in groups.items():
        numeric = [(float(alpha), runs) for alpha, runs in points if alpha not in ("cv", None)]
        if len(numeric) < 2:
            continue
        cells = []
        for label, force, vx, key in figures:
            strata = [
                {
                    alpha: (round(getattr(r, key) * r.n_envs), r.n_envs)
                    for alpha, runs in numeric
                    for rnd, f, r in runs[index]
                    if rnd == randomization and f == force and r.target_vx == vx
                }
                for index in range(len(numeric[0][1]))
            ]
            z, p = trend_test(strata)
            cells.append(f"{label} z {z:+.2f} (p {p:.3g})")
        lines.append(
            f"Trend against alpha, {method} (Cochran-Armitage, its runs as strata; z < 0: falls as alpha rises): "
            + "; ".join(cells)
        )
    return ["", *lines] if lines else []


def alpha_table(
    per_method: dict[str, list[Run]], alphas: dict[str, float | str | None], randomization: str, n_episodes: int
) -> str:
    """Each row's robustness beside its tracking and its gait: Table IV's success, survival under the training
    pushes, Table II's success and x_RMSE, and from standing at PUSH_TEST_VX without pushes the base height and the
    forward speed; a risk-conditioned model evaluated at several alphas has a row for each, and the robustness
    figures' trend against alpha (:func:`alpha_trends`) follows."""

    def select(runs: list[Run], force: str, vxs: tuple[float, ...]) -> list[list[TrackingResult]]:
        return [[r for rnd, f, r in run if rnd == randomization and f == force and r.target_vx in vxs] for run in runs]

    header = [
        "Table IV success ↑",
        f"survival with the training pushes at {PUSH_TEST_VX:g} m/s ↑",
        "Table II success ↑",
        "Table II x_RMSE ↓",
        f"base height at {PUSH_TEST_VX:g} m/s [m]",
        f"forward speed at {PUSH_TEST_VX:g} m/s [m/s]",
    ]
    lines = [
        "",
        f"The risk trade-off (randomization {randomization}): robustness, tracking and gait; height and speed from "
        "standing, without pushes" + robustness_episodes_note(per_method, randomization, n_episodes),
        "",
        "| Method | " + " | ".join(header) + " |",
        "|---|" + "---|" * len(header),
    ]
    for method, runs in per_method.items():
        cells = [
            cell(select(runs, FOREARM, (FOREARM_TEST_VX,)), "success_rate"),
            cell(select(runs, TRAINING_PUSH, (PUSH_TEST_VX,)), "survival_rate"),
            cell(select(runs, NO_FORCE, IN_DISTRIBUTION_VX), "success_rate"),
            cell(select(runs, NO_FORCE, IN_DISTRIBUTION_VX), "x_rmse"),
            cell(select(runs, NO_FORCE, (PUSH_TEST_VX,)), "base_height"),
            cell(select(runs, NO_FORCE, (PUSH_TEST_VX,)), "forward_speed"),
        ]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += alpha_trends(by_method(per_method, alphas), randomization)
    return "\n".join(lines) + "\n"


def plot_alpha_tradeoff(
    per_method: dict[str, list[Run]], alphas: dict[str, float | str | None], path: Path, randomizations: list[str]
) -> None:
    """The trade-off against alpha of each risk-conditioned method evaluated at several, a row of panels per
    randomization condition: (a) robustness, Table IV's success under the forearm force and survival under the
    training pushes; (b) its cost, Table II's success and x_RMSE. Means over runs; ``cv`` (the rule's alpha at each
    state) is drawn apart, right of the numbers."""

    def mean_of(runs: list[Run], randomization: str, force: str, key: str, vxs: tuple[float, ...] | None) -> float:
        per_run = [
            defined_mean(
                [
                    getattr(r, key)
                    for rnd, f, r in run
                    if rnd == randomization and f == force and (vxs is None or r.target_vx in vxs)
                ]
            )
            for run in runs
        ]
        return defined_mean(per_run)

    groups = by_method(per_method, alphas)
    fig, grid = plt.subplots(len(randomizations), 2, figsize=(10, 4 * len(randomizations)), squeeze=False)
    for randomization, axes in zip(randomizations, grid, strict=True):
        twin = axes[1].twinx()
        for index, (method, points) in enumerate(groups.items()):  # a colour per method, a line style per measure
            numeric = sorted((a, runs) for a, runs in points if a != "cv")
            rule = [runs for a, runs in points if a == "cv"]
            xs = [a for a, _ in numeric]
            cv_x = (max(xs) + 0.15) if xs else 0.0
            curves = (
                (axes[0], "Table IV success", FOREARM, "success_rate", None, "o-"),
                (axes[0], "push survival", TRAINING_PUSH, "survival_rate", None, "s--"),
                (axes[1], "Table II success", NO_FORCE, "success_rate", IN_DISTRIBUTION_VX, "o-"),
                (twin, "Table II x_RMSE", NO_FORCE, "x_rmse", IN_DISTRIBUTION_VX, "^:"),
            )
            for ax, label, force, key, vxs, style in curves:
                values = [mean_of(runs, randomization, force, key, vxs) for _, runs in numeric]
                ax.plot(xs, values, style, color=f"C{index}", label=f"{method}: {label}")
                if rule:
                    value = mean_of(rule[0], randomization, force, key, vxs)
                    ax.plot([cv_x], [value], style[0], color=f"C{index}", mfc="none", ms=9)
        axes[0].set(xlabel="alpha (hollow: --alpha cv)", ylabel="rate", title=f"(a) Robustness, randomization {randomization}")
        axes[1].set(
            xlabel="alpha (hollow: --alpha cv)", ylabel="success rate", title=f"(b) Tracking, randomization {randomization}"
        )
        twin.set_ylabel("x_RMSE [m/s]")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.set_ylim(-0.02, 1.02)
        axes[0].legend(fontsize=7)
        handles = axes[1].get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
        axes[1].legend(handles, [h.get_label() for h in handles], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def evaluate_scenario(
    name: str,
    methods: dict[str, list[str]],
    n_episodes: int,
    n_steps: int,
    seed: int,
    out: Path,
    load: Callable[[str], TrainedModel] = load_trained,
) -> None:
    """Scenario metrics of every run, mean +- std per method, as a markdown table and JSON."""
    per_method = {}
    for method, paths in methods.items():
        runs = []
        for path in paths:
            trained = load(path)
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
        cells = [
            fmt((float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs], ddof=1)) if len(runs) > 1 else None))
            for k in keys
        ]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    report = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"scenario_{name}.md").write_text(report)
    (out / f"scenario_{name}.json").write_text(json.dumps(per_method, indent=1, default=float))
    print(report)
    print(f"wrote {out}/scenario_{name}.md and .json")


def gave_up_note(methods: dict[str, list[str]], gave_up: dict[str, dict]) -> str:
    """The tables' note on the evaluated runs that gave up (``gave_up``: e.g. a seed that missed stage 1's
    milestone): each was evaluated as it stands and is in its method's means, so that no seed is left out."""
    lines = [
        f"- {method} = {path}: gave up at {gave_up[path]['steps']:,} steps ({gave_up[path]['reason']})"
        for method, paths in methods.items()
        for path in paths
        if path in gave_up
    ]
    if not lines:
        return ""
    return "\n\nRuns that gave up, evaluated as they stand and counted in their method's means:\n" + "\n".join(lines)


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


def at_alpha(trained: TrainedModel, alpha: float | str | None) -> TrainedModel:
    """``trained`` set to act at ``alpha``: a number, ``cv`` (:class:`OnlineRiskRule`), or None for a model without
    a risk input."""
    if alpha is None:
        return trained
    if trained.alpha_range is None:
        raise ValueError(f"--alpha {alpha}: the model has no risk input (it trained without alpha_range)")
    if alpha == "cv":
        trained.alpha_rule = OnlineRiskRule()
    else:
        trained.alpha = float(alpha)
    return trained


def at_alphas(
    methods: dict[str, list[str]], alphas: list[float | str] | None
) -> tuple[dict[str, list[str]], dict[str, float | str | None]]:
    """The methods to evaluate, and each one's alpha: as given with one ``--alpha`` (or none), else each method at each
    alpha, named ``METHOD (alpha=A)``."""
    if not alphas or len(alphas) == 1:
        alpha = alphas[0] if alphas else None
        return methods, dict.fromkeys(methods, alpha)
    if len(set(alphas)) != len(alphas):
        raise SystemExit(f"--alpha {' '.join(map(str, alphas))}: each alpha once")
    named = {f"{method} (alpha={alpha})": (paths, alpha) for method, paths in methods.items() for alpha in alphas}
    return {name: paths for name, (paths, _) in named.items()}, {name: alpha for name, (_, alpha) in named.items()}


def write_rows(
    out: Path,
    base_seed: int,
    methods: dict[str, list[str]],
    alphas: dict[str, float | str | None],
    per_method: dict[str, list[Run]],
    checks_per_method: dict[str, list[Checks]],
) -> None:
    """``results.csv`` and ``results.json``, one row per model, condition and velocity, and ``headings.json``."""
    rows = [
        {
            "method": method,
            "model": path,
            "protocol": PAPER_PROTOCOL.name,
            "seed": run_seed(base_seed, path),
            "randomization": randomization,
            "force": force,
            **result.as_dict(),
            "alpha": alphas[method],
        }
        for method, runs in per_method.items()
        for path, run in zip(methods[method], runs, strict=True)
        for randomization, force, result in run
    ]
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "results.json").write_text(json.dumps(rows, indent=1))
    heading_rows = [
        {"method": method, "model": path, "randomization": randomization, "check": check, **result.as_dict()}
        for method, runs in checks_per_method.items()
        for path, checks in zip(methods[method], runs, strict=True)
        for randomization, check, result in checks
    ]
    (out / "headings.json").write_text(json.dumps(heading_rows, indent=1))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line's options, checked."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--model", action="append", required=True, metavar="METHOD=PATH[,PATH...]")
    parser.add_argument(
        "--n-envs",
        type=int,
        default=PAPER_PROTOCOL.episodes_per_velocity,
        help="episodes per target velocity and condition (the paper: 4000)",
    )
    parser.add_argument("--n-steps", type=int, default=1000, help="episode length (the paper: 1000)")
    parser.add_argument("--seed", type=int, default=0, help="base seed; each run's envs add their own")
    parser.add_argument("--randomization", choices=("both", "on", "off"), default="both", help="on is the headline")
    parser.add_argument("--allow-other-task", action="store_true", help="judge a model of another task version too")
    parser.add_argument("--env-kwargs", type=json.loads, default=None, help="settings (JSON) for a bare .zip")
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), help="evaluate a loco-manipulation scenario instead")
    parser.add_argument("--n-episodes", type=int, default=10, help="episodes per model, with --scenario")
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    parser.add_argument(
        "--reuse",
        action="store_true",
        help=f"take a model's results from --out/{RECORDS}/ where an earlier call evaluated the same model (weights, "
        "statistics, settings) with the same options, seed and protocol, instead of evaluating it again",
    )
    parser.add_argument(
        "--alpha",
        type=alpha_argument,
        nargs="+",
        default=None,
        help="the risk input of risk-conditioned models (DPPO with alpha_range): a number, or cv (eq. (8) online, "
        "from the CV of the model's own predicted return at each state); several evaluate each model at each, as "
        "rows 'METHOD (alpha=A)', and plot the trade-off",
    )
    parser.add_argument(
        "--robustness-episodes",
        type=int,
        default=None,
        help="episodes under the forearm force and under the training pushes (default: --n-envs): the trade-off "
        "against alpha turns on them, and they are a small part of the evaluation's time",
    )
    args = parser.parse_args(argv)
    for option, value in (("--n-envs", args.n_envs), ("--robustness-episodes", args.robustness_episodes)):
        if value is not None and not 1 <= value <= 4000:
            raise SystemExit(f"{option} {value} must be in [1, 4000]")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    methods, alphas = at_alphas(parse_models(args.model), args.alpha)

    gave_up: dict[str, dict] = {}  # by path: the runs that ended for good short of their steps (their ``gave_up``)

    def load(path: str, alpha: float | str | None = None) -> TrainedModel:
        """A model as the options say: pickles only if allowed, a risk-conditioned one at ``alpha``."""
        trained = load_trained(path, allow_pickle=args.allow_pickle)
        if getattr(trained.model, "gave_up", None):
            gave_up[path] = trained.model.gave_up
        return at_alpha(trained, alpha)

    if args.scenario:
        if len(set(alphas.values())) > 1:
            raise SystemExit("--scenario takes one --alpha")
        alpha = next(iter(alphas.values()))
        try:
            evaluate_scenario(
                args.scenario, methods, args.n_episodes, args.n_steps, args.seed, args.out, lambda path: load(path, alpha)
            )
        except (ValueError, PickleRefusedError) as error:
            raise SystemExit(str(error)) from error
        return
    randomizations = list(RANDOMIZATIONS) if args.randomization == "both" else [args.randomization]
    official = official_model_available()
    per_model_steps = steps_per_model(args.n_steps, len(randomizations), official)
    total = sum(len(paths) for paths in methods.values()) * per_model_steps
    # What a model's results depend on besides the model and its seed; a kept record is reused only if they match.
    evaluation_settings = {
        "protocol": asdict(PAPER_PROTOCOL),
        "n_envs": args.n_envs,
        "n_steps": args.n_steps,
        "randomizations": randomizations,
        "official_go2": official,
        "allow_other_task": args.allow_other_task,
        "env_kwargs": args.env_kwargs,
    }
    if args.robustness_episodes not in (None, args.n_envs):  # absent otherwise: earlier records keep their digests
        evaluation_settings["robustness_episodes"] = args.robustness_episodes
    per_method: dict[str, list[Run]] = {}
    checks_per_method: dict[str, list[Checks]] = {}
    # On a terminal, a live bar; in a log (stderr not a terminal), no bar and one line per evaluated model.
    with tqdm(total=total, desc="evaluating", unit="step", disable=None) as bar:
        for method, paths in methods.items():
            per_method[method], checks_per_method[method] = [], []
            for path in paths:
                try:
                    trained = load(path, alphas[method])
                    settings = {**evaluation_settings, "seed": run_seed(args.seed, path)}
                    record = record_path(args.out, trained, settings)
                    if args.reuse and record.is_file():
                        run, checks = read_record(record)
                        bar.update(per_model_steps)
                        print(f"{method} = {path}: reused {record}", file=sys.stderr, flush=True)
                    else:
                        run, checks = evaluate_run(
                            trained,
                            args.n_envs,
                            args.n_steps,
                            settings["seed"],
                            bar,
                            randomizations,
                            args.allow_other_task,
                            args.env_kwargs,
                            official,
                            args.robustness_episodes,
                        )
                        write_record(record, path, settings, run, checks)
                        if bar.disable:
                            print(f"evaluated {method} = {path}", file=sys.stderr, flush=True)
                        if trained.alpha_rule is not None:
                            print(f"{method} = {path}: {rule_summary(trained)}", file=sys.stderr, flush=True)
                except (ValueError, PickleRefusedError) as error:
                    raise SystemExit(f"--model {method}={path}: {error}") from error
                per_method[method].append(run)
                checks_per_method[method].append(checks)
    args.out.mkdir(parents=True, exist_ok=True)
    write_rows(args.out, args.seed, methods, alphas, per_method, checks_per_method)
    report = "\n".join(
        tables(per_method, args.n_envs, randomization) + beyond_table(per_method, checks_per_method, randomization, official)
        for randomization in randomizations
    )
    several_alphas = len(set(alphas.values())) > 1
    if several_alphas:
        report += "".join(alpha_table(per_method, alphas, randomization, args.n_envs) for randomization in randomizations)
    report += gave_up_note(methods, gave_up)
    (args.out / "tables.md").write_text(report)
    plot_fig5(per_method, args.out / "fig5_tracking.png", randomizations[0])
    written = "results.csv, results.json, headings.json, tables.md, fig5_tracking.png"
    if several_alphas:
        plot_alpha_tradeoff(per_method, alphas, args.out / "alpha_tradeoff.png", randomizations)
        written += ", alpha_tradeoff.png"
    print(report)
    print(f"wrote {args.out}/{written}")


if __name__ == "__main__":
    main()
