"""The paper's evaluation protocol (section V-B), for any policy: success rate and tracking RMSE, judged alike.

For each target velocity, ``n_envs`` envs run one episode of ``n_steps`` steps with the fixed command (vx, 0, 0),
every episode starting on four legs. The paper counts an episode a success when it "does not terminate early due
to the robot crashing". Its task is bipedal locomotion, so here (issue 37) **an episode succeeds only if it stands up
within** :data:`STAND_UP_DEADLINE_S` **and then lives to the time limit on its hind legs** (no early termination,
no front foot on the floor from its first upright step on). A policy that never stands, which terminates nothing
on four legs, scores 0, not 1. The paper's literal definition stays as ``survival_rate``.

x_RMSE and y_RMSE are taken over all envs and all *live* steps (the paper's "all evaluation environments and
episode steps"): every step from the first action up to and including the step that ends the episode, so a crash
still counts the error it made while falling and no step after it counts; the four-legged phase and the stand-up
count too. ``x_rmse_upright`` and ``y_rmse_upright`` start at each episode's first upright step instead (episodes
that never stand add nothing). Errors are those of the base velocity in the heading frame against the command.
Beside them: the fraction of live steps upright, the median stand-up time, and 95 % intervals: Wilson's for a
success rate, a bootstrap over episodes for an RMSE.

**One judge for every method** (:data:`PAPER_PROTOCOL`, :func:`judged_env_kwargs`): every model of a comparison is
scored in the same settings, whatever curriculum, randomization, observation noise or termination rules its run
trained with; a model keeps only what its policy's interface needs (observation layout, robot model, actuators).
The randomization is a condition of the protocol, reported on (the task's ranges, the zoo YAMLs') and off.

**Beyond the paper's tables** (issue 31), what a user of a walking policy asks next, under the judge's settings:
turning (the yaw-rate error under a +-0.5 rad/s command, :data:`TURN_YAW_RATE`), holding a heading (walking
straight at :data:`STRAIGHT_VX` with no yaw command: the heading's change and the yaw-rate RMSE), surviving the
training pushes (:data:`TRAINING_PUSHES`, at :data:`PUSH_TEST_VX`) and, where ``MENAGERIE_ROOT`` names the official
Go2 model, the same walk on it (:data:`OFFICIAL_ROBOT`): :func:`run_heading` and :func:`heading_metrics`.

Also the presets that other tools share: the settings of a trained run's env (:func:`trained_env_kwargs`), its own
evaluation env for videos and plots (:func:`evaluation_env_kwargs`), and the paper's Tables II-IV
(:func:`paper_tables`, from ``paper_tables.json`` beside this file).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from importlib.resources import files
from typing import Any

import numpy as np
from scipy import stats

#: Paper section V-B: in-distribution and out-of-distribution target velocities [m/s].
IN_DISTRIBUTION_VX = (-0.8, -0.5, -0.2, 0.0, 0.2, 0.5, 0.8)
OUT_OF_DISTRIBUTION_VX = (-1.0, 1.0)
#: Table IV: 10 N downward on each forearm (front calf), at vx = 1 m/s. The force is world-frame, at each front
#: calf's centre of mass, constant from the episode's first upright step on (:data:`FOREARM_TEST_PERTURBATIONS`):
#: the paper loads the forearms of a robot walking on its hind legs; from the first step, the four-legged phase and
#: the stand-up would carry it too.
FOREARM_TEST_FORCE = (0.0, 0.0, -10.0)
FOREARM_TEST_PERTURBATIONS: dict[str, Any] = {"forearm_force": FOREARM_TEST_FORCE, "forearm_force_after_standing": True}
FOREARM_TEST_VX = 1.0
#: Success requires a stand-up within this time of the episode's start [s]; the paper's robot stands in about 1 s
#: and the shipped policy's median stand-up is 0.3 s.
STAND_UP_DEADLINE_S = 2.0
#: The control period of Go2Biped [s] (50 Hz), for times from step counts.
CONTROL_DT = 0.02
#: The confidence level of every interval the evaluation reports.
CONFIDENCE = 0.95

#: The task version of a run that recorded none: runs from before versions existed trained on version 1.
UNRECORDED_TASK_VERSION = 1
#: Settings of the batched env's physics, not of the task (``Go2BipedVecEnv``'s ``backend``, ``device`` and
#: ``n_threads``): a run trained on the GPU backend evaluates, films and deploys on the C backend like any other.
PHYSICS_BACKEND_KEYS = ("backend", "device", "n_threads")
#: No pushes on the base. It replaces the recorded perturbations whole: no forearm force, no balance assist either.
NO_PUSHES: dict[str, Any] = {"perturbations": {"push_force_max": 0.0}}
#: Every episode starts on four legs, whatever start curriculum the training used.
FOUR_LEGGED_START: dict[str, Any] = {"upright_start_fraction": 0.0}
#: The evaluation env: the training env's settings (randomization included) without pushes, started on four legs.
EVALUATION_OVERRIDES: dict[str, Any] = {**NO_PUSHES, **FOUR_LEGGED_START}

#: Turning: the yaw-rate command of the turning check [rad/s], given in both directions.
TURN_YAW_RATE = 0.5
#: Holding a heading: the forward command of the straight walk [m/s], with no yaw command.
STRAIGHT_VX = 0.3
#: The training pushes: the task's own (up to 75 N for 0.2 s every 15 s, ``PerturbationConfig``'s defaults), which
#: the zoo YAMLs train with; the survival under them is checked at this forward command [m/s].
TRAINING_PUSHES: dict[str, Any] = {"perturbations": {}}
PUSH_TEST_VX = 0.5
#: The official Go2 model (MuJoCo Menagerie), for the sim-to-sim row, where ``MENAGERIE_ROOT`` names it.
OFFICIAL_ROBOT: dict[str, Any] = {"robot_model": "menagerie"}

#: The settings the judge decides for every model: the run's own values of these are dropped. The rest of what a run
#: recorded (observation layout, robot model, actuators, action scales) is its policy's interface and stays.
JUDGED_SETTINGS = (
    "randomization",
    "perturbations",
    "noise",
    "init_joint_noise",
    "upright_start_fraction",
    "upright_start_pose",
    "settled_start",
    "command",
    "commands",
    "reward",
    "reward_scales",
    "upright_threshold",
    "min_base_height",
    "flip_threshold",
    "thigh_contact_terminates",
    "front_leg_contact_terminates",
    "stand_deadline_s",
    "stand_min_height_fraction",
)


@dataclass(frozen=True)
class EvaluationProtocol:
    """A named evaluation preset: the task every model is scored on, as we read the paper's section V-B.

    :param name: Its name, recorded in every results file
    :param task_version: The task (``go2_biped_env.core.TASK_REVISIONS``) whose defaults set every judged setting:
        termination rules, observation noise, the initial joint noise and, with the randomization on, its ranges
    :param episodes_per_velocity: The default number of episodes per target velocity and condition
    """

    name: str
    task_version: int
    episodes_per_velocity: int

    def env_kwargs(self, randomized: bool) -> dict[str, Any]:
        """The judged settings: four-legged starts, no pushes, the task's randomization on or off."""
        kwargs: dict[str, Any] = {"task_version": self.task_version, **EVALUATION_OVERRIDES}
        if not randomized:
            kwargs["randomization"] = {"enabled": False}
        return kwargs


#: The paper's protocol as we read it: task version 3 (a front foot down after standing ends the episode), its own
#: randomization ranges (the zoo YAMLs') on and off, no pushes, four-legged starts, 1000 episodes per velocity
#: (the paper: 4000; at 64 a success rate's standard error is 0.02-0.06, more than the gaps between its methods).
PAPER_PROTOCOL = EvaluationProtocol(name="paper_v3", task_version=3, episodes_per_velocity=1000)


def judged_env_kwargs(
    recorded: Mapping[str, Any] | None,
    randomized: bool,
    protocol: EvaluationProtocol = PAPER_PROTOCOL,
    allow_other_task: bool = False,
) -> dict[str, Any]:
    """The env a model is judged in: the ``protocol``'s settings, with the run's interface settings
    (everything it recorded but :data:`JUDGED_SETTINGS`).

    :param recorded: The run's recorded ``env_kwargs``; None or empty (a bare ``.zip``) is refused: the judge
        cannot tell the model's observation layout
    :param randomized: The randomization condition, the task's ranges (True) or off
    :param allow_other_task: Evaluate a model trained on another task version in its own version (its results are
        then not comparable, and :func:`judged_task_mismatch` says so); by default it is refused
    """
    if not recorded:
        raise ValueError(
            "the model records no env settings (a bare .zip?): the judge cannot tell its observation layout; "
            'give them (scripts/evaluate.py --env-kwargs \'{"task_version": 3, "privileged_obs": true}\')'
        )
    interface = {k: v for k, v in trained_env_kwargs(recorded).items() if k not in JUDGED_SETTINGS}
    version = interface.pop("task_version")
    kwargs = {**interface, **protocol.env_kwargs(randomized)}
    if version != protocol.task_version:
        if not allow_other_task:
            raise ValueError(
                f"the model trained on task version {version}, the protocol {protocol.name!r} judges version "
                f"{protocol.task_version}: its scores would not be comparable (allow it with --allow-other-task)"
            )
        kwargs["task_version"] = version
    return kwargs


Policy = Callable[[Any], np.ndarray]
Cell = tuple[float, float] | float


def trained_env_kwargs(recorded: Mapping[str, Any] | None) -> dict[str, Any]:
    """The env settings a run trained on, from the ``env_kwargs`` it recorded (its ``config.yml``): a run without a
    ``task_version`` trained on :data:`UNRECORDED_TASK_VERSION` (see :data:`go2_biped_env.core.TASK_REVISIONS`).
    The physics backend's settings (:data:`PHYSICS_BACKEND_KEYS`) are left out: they are not the task's."""
    settings = {"task_version": UNRECORDED_TASK_VERSION, **(recorded or {})}
    return {key: value for key, value in settings.items() if key not in PHYSICS_BACKEND_KEYS}


def evaluation_env_kwargs(recorded: Mapping[str, Any] | None, **overrides: Any) -> dict[str, Any]:
    """The evaluation env of a run: :func:`trained_env_kwargs` with :data:`EVALUATION_OVERRIDES`, then ``overrides``
    (e.g. ``command=``, or a ``perturbations`` dict, which replaces the preset's whole)."""
    return {**trained_env_kwargs(recorded), **EVALUATION_OVERRIDES, **overrides}


def paper_tables() -> dict[str, dict[str, tuple[Cell, ...]]]:
    """The paper's Tables II-IV by method and table (``"II"``, ``"III"``, ``"IV"``): a cell is (mean, std) over the
    paper's seeds, or a bare float for Table IV's relative success-rate drop in %."""
    data = json.loads(files("go2_biped_env").joinpath("paper_tables.json").read_text())
    return {
        method: {
            table: tuple(tuple(cell) if isinstance(cell, list) else float(cell) for cell in row)
            for table, row in tables.items()
        }
        for method, tables in data["methods"].items()
    }


@dataclass(frozen=True)
class TrackingResult:
    """Metrics of one target velocity (one condition), with 95 % intervals (``*_low``, ``*_high``)."""

    target_vx: float
    success_rate: float
    x_rmse: float
    y_rmse: float
    n_envs: int
    n_steps: int
    survival_rate: float = math.nan
    x_rmse_upright: float = math.nan
    y_rmse_upright: float = math.nan
    upright_fraction: float = math.nan
    stand_up_time_s: float = math.nan
    success_low: float = math.nan
    success_high: float = math.nan
    x_rmse_low: float = math.nan
    x_rmse_high: float = math.nan
    base_height: float = math.nan
    forward_speed: float = math.nan

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


#: The metrics of a TrackingResult that tables average over velocities and runs.
METRICS = ("success_rate", "x_rmse", "y_rmse", "survival_rate", "x_rmse_upright", "y_rmse_upright", "upright_fraction")


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson's score interval of a binomial proportion (it stays inside [0, 1] at 0 and n successes)."""
    if n == 0:
        return math.nan, math.nan
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_rmse_interval(
    squared_error_sums: np.ndarray, step_counts: np.ndarray, n_resamples: int = 1000, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """Percentile bootstrap interval of an RMSE pooled over episodes (resampling whole episodes), seeded."""
    counts = np.asarray(step_counts, dtype=np.float64)
    if counts.sum() == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(0)
    picks = rng.integers(0, len(counts), size=(n_resamples, len(counts)))
    rmse = np.sqrt(squared_error_sums[picks].sum(axis=1) / np.maximum(counts[picks].sum(axis=1), 1))
    low, high = np.quantile(rmse, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(low), float(high)


def success_difference(
    a: Sequence[tuple[int, int]],
    b: Sequence[tuple[int, int]],
    n_resamples: int = 10_000,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Method ``a``'s success rate minus method ``b``'s, each the mean over its runs (seeds), with a percentile interval
    from a two-level bootstrap: each resample draws a method's runs with replacement, then each drawn run's episodes
    with replacement (a binomial draw at that run's own rate). The interval so widens with the spread between seeds,
    which one run per method cannot show (its interval is then over episodes only).

    :param a: (successes, episodes) of each of method ``a``'s runs
    :param b: the same for method ``b``
    :return: (the difference of the means over runs, the interval's low and high ends)
    """
    rng = np.random.default_rng(seed)

    def resampled_means(runs: Sequence[tuple[int, int]]) -> tuple[float, np.ndarray]:
        successes, episodes = np.asarray(runs, dtype=np.int64).reshape(-1, 2).T
        if len(runs) == 0 or (episodes < 1).any() or (successes < 0).any() or (successes > episodes).any():
            raise ValueError(f"runs {list(runs)!r} must be (successes, episodes) with 0 <= successes <= episodes >= 1")
        rates = successes / episodes
        picks = rng.integers(0, len(runs), size=(n_resamples, len(runs)))
        return float(rates.mean()), (rng.binomial(episodes[picks], rates[picks]) / episodes[picks]).mean(axis=1)

    mean_a, samples_a = resampled_means(a)
    mean_b, samples_b = resampled_means(b)
    low, high = np.quantile(samples_a - samples_b, [(1 - confidence) / 2, (1 + confidence) / 2])
    return mean_a - mean_b, float(low), float(high)


def trend_test(strata: Sequence[Mapping[float, tuple[int, int]]]) -> tuple[float, float]:
    """The Cochran-Armitage test for a linear trend of a rate against a numeric level (here alpha), stratified: each
    stratum (a run) maps its levels to (successes, episodes), and the strata's statistics and variances add.

    :return: ``z`` (negative: the rate falls as the level rises) and its two-sided p-value; NaN where no stratum varies
    """
    statistic = variance = 0.0
    for counts in strata:
        levels = np.array(list(counts), dtype=np.float64)
        successes, episodes = np.asarray(list(counts.values()), dtype=np.float64).reshape(-1, 2).T
        if (episodes < 1).any() or (successes < 0).any() or (successes > episodes).any():
            raise ValueError(f"counts {dict(counts)!r} must be (successes, episodes) with 0 <= successes <= episodes >= 1")
        rate = successes.sum() / episodes.sum()
        centred = levels - (episodes * levels).sum() / episodes.sum()
        statistic += float((successes * centred).sum())
        variance += rate * (1.0 - rate) * float((episodes * centred**2).sum())
    if variance <= 0.0:
        return math.nan, math.nan
    z = statistic / math.sqrt(variance)
    return z, float(2.0 * stats.norm.sf(abs(z)))


def tracking_metrics(
    errors: np.ndarray,
    terminated: np.ndarray,
    target_vx: float,
    upright: np.ndarray | None = None,
    front_feet_down: np.ndarray | None = None,
    control_dt: float = CONTROL_DT,
    stand_up_deadline_s: float = STAND_UP_DEADLINE_S,
    base_height: np.ndarray | None = None,
) -> TrackingResult:
    """Metrics from per-step tracking errors (T, N, 2) and termination flags (T, N) of one episode per env.

    Live steps are those up to and including each env's first termination. With ``upright`` (T, N), whether the
    base was upright at each step, success requires the stand-up within ``stand_up_deadline_s`` and, with
    ``front_feet_down`` (T, N), no front foot on the floor from the first upright step on; without ``upright``
    (scenarios), success is survival. From standing on (the live steps from each episode's first upright one),
    ``forward_speed`` is the mean forward velocity (the target plus the x error) and ``base_height`` the mean of
    ``base_height`` (T, N) [m], where given.
    """
    errors, terminated = np.asarray(errors, dtype=np.float64), np.asarray(terminated, dtype=bool)
    if errors.ndim != 3 or errors.shape[2] != 2 or terminated.shape != errors.shape[:2]:
        raise ValueError(f"errors must be (T, N, 2) and terminated (T, N); got {errors.shape} and {terminated.shape}")
    n_steps, n_envs = terminated.shape
    ended_before = np.cumsum(terminated, axis=0) - terminated  # terminations strictly before step t
    live = ended_before == 0
    survived = ~terminated.any(axis=0)
    squared = np.where(live[..., None], errors, 0.0) ** 2
    sse, n_live = squared.sum(axis=0), live.sum(axis=0)  # per episode: (N, 2), (N,)
    x_rmse, y_rmse = np.sqrt(sse.sum(axis=0) / n_live.sum())
    x_low, x_high = bootstrap_rmse_interval(sse[:, 0], n_live)
    metrics: dict[str, float] = {}
    success = survived
    if upright is not None:
        upright = np.asarray(upright, dtype=bool) & live
        stood = upright.any(axis=0)
        first_upright = np.where(stood, np.argmax(upright, axis=0), n_steps)
        since_standing = np.arange(n_steps)[:, None] >= first_upright[None, :]
        on_hind_legs = np.ones(n_envs, dtype=bool)
        if front_feet_down is not None:
            on_hind_legs = ~(np.asarray(front_feet_down, dtype=bool) & since_standing & live).any(axis=0)
        stood_in_time = stood & ((first_upright + 1) * control_dt <= stand_up_deadline_s + 1e-9)
        success = survived & stood_in_time & on_hind_legs
        after = live & since_standing
        sse_upright = (np.where(after[..., None], errors, 0.0) ** 2).sum(axis=(0, 1))
        n_after = after.sum()
        x_up, y_up = np.sqrt(sse_upright / n_after) if n_after else (math.nan, math.nan)
        if n_after:
            metrics["forward_speed"] = float(target_vx + errors[..., 0][after].mean())
            if base_height is not None:
                metrics["base_height"] = float(np.asarray(base_height, dtype=np.float64)[after].mean())
        metrics |= {
            "x_rmse_upright": float(x_up),
            "y_rmse_upright": float(y_up),
            "upright_fraction": float(np.mean(upright.sum(axis=0) / n_live)),
            "stand_up_time_s": float(np.median((first_upright[stood] + 1) * control_dt)) if stood.any() else math.nan,
        }
    low, high = wilson_interval(int(success.sum()), n_envs)
    return TrackingResult(
        target_vx=float(target_vx),
        success_rate=float(success.mean()),
        x_rmse=float(x_rmse),
        y_rmse=float(y_rmse),
        n_envs=n_envs,
        n_steps=n_steps,
        survival_rate=float(survived.mean()),
        success_low=low,
        success_high=high,
        x_rmse_low=x_low,
        x_rmse_high=x_high,
        **metrics,
    )


def run_protocol(
    policy: Policy,
    make_vec_env: Callable[..., Any],
    target_vx: float,
    n_envs: int = 64,
    n_steps: int = 1000,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    **env_kwargs: Any,
) -> TrackingResult:
    """One target velocity: ``n_envs`` episodes of ``n_steps`` under the fixed command (vx, 0, 0).

    ``make_vec_env(n_envs, seed=..., max_episode_steps=..., command=..., **env_kwargs)`` builds the
    batched env (:func:`go2_biped_env.vec_env.make_go2_vec_env`); ``policy`` maps a batch of
    observations to a batch of actions. Envs that end early are reset by the VecEnv and ignored.
    """
    env = make_vec_env(n_envs, seed=seed, max_episode_steps=n_steps, command=(target_vx, 0.0, 0.0), **env_kwargs)
    try:
        obs = env.reset()
        errors = np.zeros((n_steps, n_envs, 2))
        terminated = np.zeros((n_steps, n_envs), dtype=bool)
        upright = np.zeros((n_steps, n_envs), dtype=bool)
        front_feet_down = np.zeros((n_steps, n_envs), dtype=bool)
        base_height = np.zeros((n_steps, n_envs))
        for t in range(n_steps):
            obs, _, dones, infos = env.step(policy(obs))
            errors[t] = [info["tracking_error"] for info in infos]
            terminated[t] = dones & ~np.array([info.get("TimeLimit.truncated", False) for info in infos])
            upright[t] = [info["is_upright"] for info in infos]
            front_feet_down[t] = [info["front_feet_contacts"] > 0 for info in infos]
            base_height[t] = [info["base_height"] for info in infos]
            if progress is not None:
                progress(1)
    finally:
        env.close()
    return tracking_metrics(errors, terminated, target_vx, upright, front_feet_down, base_height=base_height)


@dataclass(frozen=True)
class HeadingResult:
    """Yaw tracking of one command, over the live steps from each episode's first upright step on.

    ``yaw_rate_error`` is the mean over episodes of |their mean yaw rate - the command| (how far the heading rate
    is off, e.g. turning); ``heading_change_deg`` the median over episodes of the heading's change from the first
    upright step to the last live one, unwrapped (how far a straight walk turns); ``yaw_rate_rmse`` pools every
    upright live step. Episodes that never stand add nothing.
    """

    command: tuple[float, float, float]
    n_envs: int
    n_steps: int
    survival_rate: float
    yaw_rate_error: float
    yaw_rate_rmse: float
    heading_change_deg: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def heading_metrics(
    yaw_rate_errors: np.ndarray,
    headings: np.ndarray,
    terminated: np.ndarray,
    upright: np.ndarray,
    command: tuple[float, float, float],
) -> HeadingResult:
    """:class:`HeadingResult` from per-step yaw-rate errors, headings [rad] and termination and upright flags, each
    (T, N), of one episode per env."""
    yaw_rate_errors, headings = np.asarray(yaw_rate_errors, np.float64), np.asarray(headings, np.float64)
    terminated, upright = np.asarray(terminated, bool), np.asarray(upright, bool)
    if not yaw_rate_errors.shape == headings.shape == terminated.shape == upright.shape or yaw_rate_errors.ndim != 2:
        raise ValueError(f"every input must be (T, N); got {yaw_rate_errors.shape}, {headings.shape}, {terminated.shape}")
    n_steps, n_envs = terminated.shape
    live = (np.cumsum(terminated, axis=0) - terminated) == 0
    stood = (upright & live).any(axis=0)
    first_upright = np.where(stood, np.argmax(upright & live, axis=0), n_steps)
    counted = live & (np.arange(n_steps)[:, None] >= first_upright[None, :])
    n_counted = counted.sum(axis=0)
    episodes = n_counted > 0
    if not episodes.any():
        return HeadingResult(command, n_envs, n_steps, float((~terminated.any(axis=0)).mean()), *(math.nan,) * 3)
    mean_error = np.where(counted, yaw_rate_errors, 0.0).sum(axis=0)[episodes] / n_counted[episodes]
    rmse = math.sqrt(float((np.where(counted, yaw_rate_errors, 0.0) ** 2).sum()) / float(n_counted.sum()))
    unwrapped = np.unwrap(headings, axis=0)
    last_counted = n_steps - 1 - np.argmax(counted[::-1], axis=0)
    columns = np.flatnonzero(episodes)
    change = unwrapped[last_counted[columns], columns] - unwrapped[first_upright[columns], columns]
    return HeadingResult(
        command=tuple(float(c) for c in command),  # type: ignore[arg-type]
        n_envs=n_envs,
        n_steps=n_steps,
        survival_rate=float((~terminated.any(axis=0)).mean()),
        yaw_rate_error=float(np.mean(np.abs(mean_error))),
        yaw_rate_rmse=rmse,
        heading_change_deg=float(np.degrees(np.median(np.abs(change)))),
    )


def run_heading(
    policy: Policy,
    make_vec_env: Callable[..., Any],
    command: tuple[float, float, float],
    n_envs: int = 64,
    n_steps: int = 1000,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    **env_kwargs: Any,
) -> HeadingResult:
    """``n_envs`` episodes of ``n_steps`` under the fixed ``command`` (vx, vy, wyaw), scored by
    :func:`heading_metrics` (the env as :func:`run_protocol`'s)."""
    env = make_vec_env(n_envs, seed=seed, max_episode_steps=n_steps, command=command, **env_kwargs)
    try:
        yaw_rate_errors, headings = np.zeros((n_steps, n_envs)), np.zeros((n_steps, n_envs))
        terminated, upright = np.zeros((n_steps, n_envs), dtype=bool), np.zeros((n_steps, n_envs), dtype=bool)
        obs = env.reset()
        for t in range(n_steps):
            obs, _, dones, infos = env.step(policy(obs))
            yaw_rate_errors[t] = [info["yaw_rate_error"] for info in infos]
            headings[t] = [info["heading"] for info in infos]
            terminated[t] = dones & ~np.array([info.get("TimeLimit.truncated", False) for info in infos])
            upright[t] = [info["is_upright"] for info in infos]
            if progress is not None:
                progress(1)
    finally:
        env.close()
    return heading_metrics(yaw_rate_errors, headings, terminated, upright, command)


def hold_count(
    policy: Policy, make_vec_env: Callable[..., Any], n_envs: int, n_steps: int, seed: int = 0, **env_kwargs: Any
) -> int:
    """How many of ``n_envs`` episodes live ``n_steps`` steps (no crash, whatever the stance), e.g. issue 31's stage-1
    milestone: 20 s from upright starts at zero command."""
    env = make_vec_env(n_envs, seed=seed, max_episode_steps=n_steps, **env_kwargs)
    try:
        obs = env.reset()
        alive = np.ones(n_envs, dtype=bool)
        for _ in range(n_steps):
            obs, _, dones, infos = env.step(policy(obs))
            alive &= ~(dones & ~np.array([info.get("TimeLimit.truncated", False) for info in infos]))
    finally:
        env.close()
    return int(alive.sum())


def success_rate_drop(forced: float, free: float) -> float | None:
    """Table IV's relative drop in %: the success rate under the forearm force against the one at the same speed
    without it. None where there is no success without the force to drop from."""
    return 100.0 * (1.0 - forced / free) if free > 0 else None


def mean_std(results: Iterable[TrackingResult]) -> dict[str, tuple[float, float | None]]:
    """Mean and sample standard deviation (ddof 1) of each metric over seeds or model files; the std is None
    for one run, which has no spread to show."""
    rows = list(results)
    summary = {}
    for key in METRICS:
        values = np.array([getattr(r, key) for r in rows], dtype=np.float64)
        summary[key] = (float(np.mean(values)), float(np.std(values, ddof=1)) if len(values) > 1 else None)
    return summary
