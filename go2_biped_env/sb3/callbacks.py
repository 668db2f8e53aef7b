"""SB3 callbacks for Go2Biped-v0 training, with any SB3 algorithm: what the infos say, a command curriculum,
a balance-assist curriculum, and the stage-1 milestone checked as the run goes.

The zoo YAMLs name them ``go2_biped_env.sb3.Go2TrainingCallback`` and ``go2_biped_env.sb3.CommandCurriculum``.
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from go2_biped_env.commands import check_velocity_scale
from go2_biped_env.config import check_balance_assist
from go2_biped_env.core import TERMINATION_CAUSES
from go2_biped_env.evaluation import CONTROL_DT, evaluation_env_kwargs, hold_count
from go2_biped_env.randomization import check_randomization_scale
from go2_biped_env.vec_env import Go2BipedVecEnv, make_go2_vec_env


class Go2TrainingCallback(BaseCallback):
    """Logs, at each rollout end, what Go2Biped's infos say about the last rollout.

    - ``go2/reward/<term>``: mean weighted value of each reward term per step;
    - ``go2/termination_rate``: episodes ended by a crash per episode ended, and
      ``go2/termination/<cause>``: the share of each cause among all ended episodes;
    - ``go2/tracking_error_x`` and ``_y``: RMS velocity error in the heading frame;
    - ``go2/upright_fraction``: fraction of steps with the robot upright;
    - ``go2/episode_length/upright_start`` and ``/four_legged_start``: mean length [steps] of the episodes that
      ended, by how they started (``rollout/ep_len_mean`` mixes the two; it needs a ``VecMonitor``, as the zoo's).
    """

    def _on_rollout_start(self) -> None:
        self._terms: dict[str, list[float]] = defaultdict(list)
        self._causes: dict[str, int] = defaultdict(int)
        self._episodes = 0
        self._errors: list[np.ndarray] = []
        self._upright: list[bool] = []
        self._lengths: dict[str, list[int]] = defaultdict(list)

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
            if "reward_terms" not in info:
                continue
            for name, value in info["reward_terms"].items():
                self._terms[name].append(value)
            self._errors.append(info["tracking_error"])
            self._upright.append(info["is_upright"])
            if done:
                self._episodes += 1
                if info["termination"] is not None:
                    self._causes[info["termination"]] += 1
                if "episode" in info:
                    start = "upright_start" if info["upright_start"] else "four_legged_start"
                    self._lengths[start].append(info["episode"]["l"])
        return True

    def _on_rollout_end(self) -> None:
        if not self._errors:
            return
        for name, values in self._terms.items():
            self.logger.record(f"go2/reward/{name}", float(np.mean(values)))
        errors = np.asarray(self._errors)
        self.logger.record("go2/tracking_error_x", float(np.sqrt(np.mean(errors[:, 0] ** 2))))
        self.logger.record("go2/tracking_error_y", float(np.sqrt(np.mean(errors[:, 1] ** 2))))
        self.logger.record("go2/upright_fraction", float(np.mean(self._upright)))
        for start, lengths in self._lengths.items():
            self.logger.record(f"go2/episode_length/{start}", float(np.mean(lengths)))
        if self._episodes:
            self.logger.record("go2/termination_rate", sum(self._causes.values()) / self._episodes)
            for cause in TERMINATION_CAUSES:
                self.logger.record(f"go2/termination/{cause}", self._causes[cause] / self._episodes)


class LinearRamp(BaseCallback):
    """Sets a training hook of the envs to a value that moves linearly from ``start`` at t = ``ramp_start`` (0 by
    default) to ``end`` at t = ``ramp_fraction`` T and stays there: a ramp of a branched run (``-i``, whose step
    count goes on from its source's) or of a later stage starts at that run's or stage's first step.

    T is ``total_timesteps``, or else the run's total steps as SB3 counts them (which grow at each resume
    with ``-n``: pass the first run's T to keep the ramp where it was, as for the alpha schedule). At the
    training start and at each rollout start it calls the envs' ``env_method_name`` with the value and logs it
    as ``log_key``.
    """

    env_method_name: str
    log_key: str

    def __init__(
        self,
        start: float,
        end: float,
        ramp_fraction: float,
        total_timesteps: int | None = None,
        verbose: int = 0,
        ramp_start: int = 0,
    ) -> None:
        super().__init__(verbose)
        if not 0.0 < ramp_fraction <= 1.0:
            raise ValueError(f"ramp_fraction={ramp_fraction!r} must be in (0, 1]")
        if total_timesteps is not None and total_timesteps < 1:
            raise ValueError(f"total_timesteps={total_timesteps!r} must be >= 1")
        if ramp_start < 0 or (total_timesteps is not None and ramp_start >= ramp_fraction * total_timesteps):
            raise ValueError(
                f"ramp_start={ramp_start!r} must be >= 0 and before the ramp's end, ramp_fraction * total_timesteps"
                f" = {ramp_fraction!r} * {total_timesteps!r}"
            )
        self.start, self.end = start, end
        self.ramp_fraction, self.total_timesteps, self.ramp_start = ramp_fraction, total_timesteps, ramp_start

    def value(self, num_timesteps: int, total_timesteps: int) -> float:
        """The value at step ``num_timesteps`` of ``total_timesteps``."""
        ramp_end = self.ramp_fraction * total_timesteps
        if self.ramp_start >= ramp_end:
            raise ValueError(f"ramp_start={self.ramp_start!r} is not before the ramp's end, step {ramp_end:g}")
        progress = min(1.0, max(0.0, (num_timesteps - self.ramp_start) / (ramp_end - self.ramp_start)))
        return self.start + (self.end - self.start) * progress

    def _apply(self) -> float:
        value = self.value(self.model.num_timesteps, self.total_timesteps or self.model._total_timesteps)
        self.training_env.env_method(self.env_method_name, value)
        return value

    def _on_training_start(self) -> None:
        self._apply()

    def _on_rollout_start(self) -> None:
        self.logger.record(self.log_key, self._apply())

    def _on_step(self) -> bool:
        return True


class CommandCurriculum(LinearRamp):
    """Widens the command velocity ranges during training: ``start_scale`` of them at t = ``ramp_start`` (0), all of
    them from t = ``ramp_fraction`` T on, linearly in between (:class:`LinearRamp`).

    The envs' ``set_command_velocity_scale`` scales (vx, vy, wyaw) of the commands sampled after it (the first
    ones, drawn before training starts, are full range); it is logged as ``go2/command_velocity_scale``.
    ``scripts/evaluate.py`` fixes its commands; the zoo's EvalCallback samples the full ranges.
    """

    env_method_name, log_key = "set_command_velocity_scale", "go2/command_velocity_scale"

    def __init__(
        self,
        start_scale: float = 0.25,
        ramp_fraction: float = 0.5,
        total_timesteps: int | None = None,
        verbose: int = 0,
        ramp_start: int = 0,
    ) -> None:
        super().__init__(check_velocity_scale(start_scale), 1.0, ramp_fraction, total_timesteps, verbose, ramp_start)


class RandomizationCurriculum(LinearRamp):
    """Widens the domain randomization during training: every range narrowed about the nominal model to
    ``start_scale`` of its width at t = ``ramp_start`` (0), the env settings' full ranges from t = ``ramp_fraction`` T
    on, linearly in between (:class:`LinearRamp`; :func:`~go2_biped_env.randomization.scaled_ranges`).

    The envs' ``set_randomization_scale`` sets the ranges of the episodes (and gravity draws) after it; it is logged
    as ``go2/randomization_scale``. Evaluation and deployment take the settings' ranges as they are.
    """

    env_method_name, log_key = "set_randomization_scale", "go2/randomization_scale"

    def __init__(
        self,
        start_scale: float = 0.0,
        ramp_fraction: float = 0.5,
        total_timesteps: int | None = None,
        verbose: int = 0,
        ramp_start: int = 0,
    ) -> None:
        super().__init__(check_randomization_scale(start_scale), 1.0, ramp_fraction, total_timesteps, verbose, ramp_start)


class BalanceAssistCurriculum(BaseCallback):
    """Weakens the balance assist (``PerturbationConfig.balance_assist``) as fast as the policy learns to balance
    without it: an automatic curriculum that tracks a crash rate, as the adaptive learning rate tracks a KL.

    The assist acts only in the episodes that start upright (``upright_start_fraction``). After each rollout the
    crashes of those episodes per second of their steps are compared with one crash per ``target_episode_s``:
    fewer, and the stiffness is divided by ``factor``; more, and it is multiplied by it, up to ``start_stiffness``
    [N/m]. Below ``min_stiffness`` the envs get none, so that the policy trains on the task itself once it balances
    under a negligible spring (about 300 N/m holds the open-loop stance for 1-3 s, see ``PerturbationConfig``).

    The envs' ``set_balance_assist`` takes the stiffness at the training start and at each rollout end. Logged:
    ``go2/balance_assist`` (what the envs get) and ``go2/upright_start_crash_interval_s`` (the rollout's seconds
    of upright-start steps per crash, which the rule compares with ``target_episode_s``). The tracked stiffness is
    saved with the model (``model.balance_assist_stiffness``), so a resumed run continues where it was, capped at
    ``start_stiffness``; ``resume=False`` starts again from ``start_stiffness`` (e.g. a branch onto a harder task).
    As a stage's callback in a staged curriculum (``sb3_dppo.EnvStages``), it resumes within its own stage only
    (``model.env_stage``, saved beside the stiffness as ``model.balance_assist_stage``) and starts afresh in a new one.
    """

    def __init__(
        self,
        start_stiffness: float = 1000.0,
        target_episode_s: float = 5.0,
        factor: float = 1.02,
        min_stiffness: float = 10.0,
        resume: bool = True,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if not check_balance_assist(start_stiffness) > 0:
            raise ValueError(f"start_stiffness={start_stiffness!r} must be > 0 [N/m]")
        if not target_episode_s > 0:
            raise ValueError(f"target_episode_s={target_episode_s!r} must be > 0 [s]")
        if not factor > 1:
            raise ValueError(f"factor={factor!r} must be > 1")
        if not 0 <= min_stiffness < start_stiffness:
            raise ValueError(f"min_stiffness={min_stiffness!r} must be in [0, start_stiffness={start_stiffness!r})")
        self.start_stiffness, self.target_episode_s = float(start_stiffness), float(target_episode_s)
        self.factor, self.min_stiffness, self.resume = float(factor), float(min_stiffness), resume
        #: The stiffness the rule tracks [N/m]; the envs get it unless it is below ``min_stiffness``.
        self.stiffness = self.start_stiffness

    @property
    def applied_stiffness(self) -> float:
        """What the envs get [N/m]."""
        return self.stiffness if self.stiffness >= self.min_stiffness else 0.0

    def _on_training_start(self) -> None:
        saved = getattr(self.model, "balance_assist_stiffness", None)
        stage = getattr(self.model, "env_stage", None)  # a staged curriculum's (sb3_dppo.EnvStages), or None
        if self.resume and saved is not None and getattr(self.model, "balance_assist_stage", None) == stage:
            self.stiffness = min(self.start_stiffness, float(saved))
        self.model.balance_assist_stiffness, self.model.balance_assist_stage = self.stiffness, stage
        self._control_dt = float(self.training_env.get_attr("control_dt", indices=[0])[0])
        self.training_env.env_method("set_balance_assist", self.applied_stiffness)

    def _on_rollout_start(self) -> None:
        self._steps = self._crashes = 0

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
            if info.get("upright_start"):
                self._steps += 1
                self._crashes += int(bool(done) and info["termination"] is not None)
        return True

    def _on_rollout_end(self) -> None:
        if self._steps:
            interval_s = self._steps * self._control_dt / max(self._crashes, 1)
            self.logger.record("go2/upright_start_crash_interval_s", interval_s)
            balances = self._crashes * self.target_episode_s < self._steps * self._control_dt
            self.stiffness = min(self.start_stiffness, self.stiffness * (1 / self.factor if balances else self.factor))
            self.model.balance_assist_stiffness = self.stiffness
            self.training_env.env_method("set_balance_assist", self.applied_stiffness)
        self.logger.record("go2/balance_assist", self.applied_stiffness)


class HoldMilestone(BaseCallback):
    """Issue 31's stage-1 milestone, checked during training: every ``check_every`` steps (at a rollout end), how many
    of ``n_episodes`` episodes that start upright at zero command live ``seconds`` under the deterministic policy, in
    the training env's current settings (its stage's) without pushes or balance assist, through the model's frozen
    observation statistics. A risk-conditioned model (one with an ``alpha_range``, such as sb3_dppo's DPPO) is checked
    over the range it trains on: the episodes' alphas spread evenly from its low end to its high end.

    Logs ``go2/milestone/held`` (the count), ``go2/milestone/wall_s`` (the run's training wall time: seconds since
    this process started training, plus the ``training_wall_s`` that a resumed model saved, 0 for a model saved without
    one; the model keeps it up to date at every rollout end) and, once ``target`` hold, ``go2/milestone/reached_steps``
    and ``go2/milestone/reached_wall_s``; the first reach is saved with the model (``milestone_reached``). With
    ``stop_when_reached``, training ends there: a study of compute settings measures the wall time to it and spends no
    more steps.

    With ``give_up_steps``, a run whose checks have never held ``give_up_below`` episodes by that step gives up: it
    saves ``gave_up`` (the reason, steps, wall time and best count) with the model and ends training, and a resumed
    run that gave up ends at once (``sb3_dppo``'s run folders read ``gave_up`` as a run that is over). Stage 1 is a
    lottery per seed (RESULTS.md, sessions 15-16): no seed stuck at 4 M balanced later, so its steps go to another
    seed, and the seed is reported as given up. A run that already lives its upright episodes without the balance
    assist (the training envs' stiffness is 0 at the check) is not stuck but late, and gets until
    ``give_up_steps_unassisted`` (RESULTS.md, session 22: a seed whose assist reached 0 at 3.75 M gave up at 4 M).

    :param check_every: Steps between checks
    :param n_episodes: Episodes of a check (each check costs ``n_episodes * seconds / 0.02`` env steps of inference)
    :param seconds: The length an episode must live [s]
    :param target: The count that reaches the milestone (28 of 32 in issue 31)
    :param stop_when_reached: End training once reached
    :param seed: Seed of the check's envs (the same every check)
    :param give_up_steps: The step count by which some check must have held ``give_up_below`` episodes, or the run
        gives up; None: it never does
    :param give_up_below: The count that a run must have reached once by ``give_up_steps``
    :param give_up_steps_unassisted: The same deadline for a run whose training envs get no balance assist at the
        check (a later one, for a run that is late rather than stuck); None: ``give_up_steps``
    """

    def __init__(
        self,
        check_every: int = 500_000,
        n_episodes: int = 32,
        seconds: float = 20.0,
        target: int = 28,
        stop_when_reached: bool = False,
        seed: int = 11,
        give_up_steps: int | None = None,
        give_up_below: int = 1,
        give_up_steps_unassisted: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if check_every < 1 or n_episodes < 1 or seconds <= 0 or not 0 <= target <= n_episodes:
            raise ValueError(
                f"check_every={check_every!r}, n_episodes={n_episodes!r}, seconds={seconds!r} and target={target!r} "
                "must be positive, with 0 <= target <= n_episodes"
            )
        if give_up_steps is not None and not give_up_steps >= check_every:
            raise ValueError(f"give_up_steps={give_up_steps!r} must be None or >= check_every={check_every!r}")
        if not 1 <= give_up_below <= n_episodes:
            raise ValueError(f"give_up_below={give_up_below!r} must be in [1, n_episodes={n_episodes!r}]")
        if give_up_steps_unassisted is not None and (give_up_steps is None or give_up_steps_unassisted < give_up_steps):
            raise ValueError(
                f"give_up_steps_unassisted={give_up_steps_unassisted!r} must be None or >= give_up_steps={give_up_steps!r}"
            )
        self.check_every, self.n_episodes, self.seconds, self.target = check_every, n_episodes, seconds, target
        self.stop_when_reached, self.seed = stop_when_reached, seed
        self.give_up_steps, self.give_up_below = give_up_steps, give_up_below
        self.give_up_steps_unassisted = give_up_steps if give_up_steps_unassisted is None else give_up_steps_unassisted
        self._stop = False

    def _on_training_start(self) -> None:
        self._started = time.monotonic()
        self._wall_before = float(getattr(self.model, "training_wall_s", 0.0))  # the earlier processes' share of the run
        self._next_check = (self.num_timesteps // self.check_every + 1) * self.check_every
        gave_up = getattr(self.model, "gave_up", None)
        if gave_up is not None:
            print(f"this run gave up at {gave_up['steps']} steps ({gave_up['reason']}): it ends here")
            self._stop = True

    def _on_step(self) -> bool:
        return not self._stop

    def _update_wall_s(self) -> float:
        """The run's training wall time so far, kept on the model (saved with it)."""
        self.model.training_wall_s = self._wall_before + time.monotonic() - self._started
        return self.model.training_wall_s

    def _on_rollout_end(self) -> None:
        self._update_wall_s()
        if self.num_timesteps < self._next_check:
            return
        self._next_check = (self.num_timesteps // self.check_every + 1) * self.check_every
        held = self.check()
        wall_s = self._update_wall_s()  # the check's own time included
        self.logger.record("go2/milestone/held", held)
        self.logger.record("go2/milestone/wall_s", wall_s)
        reached = getattr(self.model, "milestone_reached", None)
        if reached is None and held >= self.target:
            reached = {"steps": int(self.num_timesteps), "wall_s": wall_s, "held": held}
            self.model.milestone_reached = reached  # saved with the model
            if self.verbose:
                print(f"milestone: {held} of {self.n_episodes} held {self.seconds:g} s at {self.num_timesteps} steps")
        if reached is not None:
            self.logger.record("go2/milestone/reached_steps", reached["steps"])
            self.logger.record("go2/milestone/reached_wall_s", reached["wall_s"])
            self._stop = self.stop_when_reached
        best = max(held, getattr(self.model, "milestone_best_held", 0))
        self.model.milestone_best_held = best  # saved with the model, so that a resumed run remembers it
        assisted = bool(np.any(self.training_env.unwrapped.task.balance_assist > 0))
        deadline = self.give_up_steps if assisted else self.give_up_steps_unassisted
        if deadline is not None and self.num_timesteps >= deadline and best < self.give_up_below:
            reason = (
                f"stage-1 milestone: no check held {self.give_up_below} of {self.n_episodes} episodes for "
                f"{self.seconds:g} s by {deadline} steps (best {best}; balance assist {'on' if assisted else 'off'})"
            )
            self.model.gave_up = {"reason": reason, "steps": int(self.num_timesteps), "wall_s": wall_s, "best_held": best}
            self.logger.record("go2/milestone/gave_up_steps", self.num_timesteps)
            print(f"gave up at {self.num_timesteps} steps: {reason}")
            self._stop = True

    def check(self) -> int:
        """The number of the check's episodes that live ``seconds`` now."""
        go2_env = self.training_env.unwrapped
        if not isinstance(go2_env, Go2BipedVecEnv):
            raise TypeError(
                f"HoldMilestone needs the batched Go2BipedVecEnv under the training env, not {type(go2_env).__name__}"
            )
        statistics = self.model.get_vec_normalize_env()
        kwargs = evaluation_env_kwargs(go2_env.env_kwargs, upright_start_fraction=1.0, command=(0.0, 0.0, 0.0))
        n_steps = round(self.seconds / CONTROL_DT)

        alpha_range = getattr(self.model, "alpha_range", None)
        alphas = None if alpha_range is None else np.linspace(*alpha_range, self.n_episodes, dtype=np.float32)

        def policy(obs: Any) -> np.ndarray:
            if alphas is not None:  # a risk-conditioned model reads its alpha with the observations
                normalized = self.model.observe_with_alpha(obs, alphas, statistics)
            else:
                normalized = obs if statistics is None else statistics.normalize_obs(obs)
            return self.model.predict(normalized, deterministic=True)[0]

        return hold_count(policy, make_go2_vec_env, self.n_episodes, n_steps, self.seed, **kwargs)
