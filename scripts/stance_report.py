"""How a trained policy stands: time to stand up, survival, coming back down onto four legs, time upright, forearms
on the floor, pitch, height, saturated rear thighs, and the speed it reaches and its tracking error.

    python scripts/stance_report.py --model models/dppo_adaptive --vx 0.5

The paper's metrics (scripts/evaluate.py) cannot tell a hind-leg stance from a "kickstand" that
leans on a forearm just past the upright threshold; this report can. ``--n-envs`` envs start on
four legs (or upright with ``--upright-start``), without pushes, under the command (vx, 0, 0) for
``--seconds``. The first 2 s (the stand-up) are left out of the stance figures. "On the hind legs throughout"
counts the episodes that survived without a front foot on the floor once they had stood up: task version 3 ends
an episode there, version 2 did not, and its policies learned to bound (rear up, drop onto the front feet).
With ``--upright-start`` the same starts are also run holding the balanced stance's PD targets without feedback
(:func:`go2_biped_env.core.stance_hold_action`): the time a balancing policy must beat.
"""

from __future__ import annotations

import argparse

import numpy as np

from go2_biped_env.core import TaskSettings, stance_hold_action
from go2_biped_env.evaluation import evaluation_env_kwargs
from go2_biped_env.vec_env import Go2BipedVecEnv, make_go2_vec_env
from sb3_dppo.run_folder import ALLOW_PICKLE_HELP, PickleRefusedError, load_trained

SETTLE_S = 2.0
REAR_THIGHS = [7, 10]  # RL and RR thigh in the action
GRAVITY_X = 24  # projected gravity along body x in the actor observation
CRITIC_BASE_HEIGHT = 18  # in the privileged observation


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--model", required=True, help="zoo run folder or model zip")
    parser.add_argument("--vx", type=float, default=0.5)
    parser.add_argument("--n-envs", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--upright-start", action="store_true", help="start upright instead of on four legs")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    args = parser.parse_args(argv)
    if args.seconds <= SETTLE_S:
        raise SystemExit(f"--seconds {args.seconds} must exceed the {SETTLE_S} s stand-up")
    try:
        trained = load_trained(args.model, allow_pickle=args.allow_pickle)
    except PickleRefusedError as error:
        raise SystemExit(str(error)) from error
    env_kwargs = evaluation_env_kwargs(
        trained.env_kwargs, upright_start_fraction=1.0 if args.upright_start else 0.0, command=(args.vx, 0.0, 0.0)
    )  # the report's command replaces any the run trained with
    control_dt = TaskSettings.from_kwargs(**env_kwargs).control_dt
    n_steps, settle = round(args.seconds / control_dt), round(SETTLE_S / control_dt)
    env = make_go2_vec_env(args.n_envs, seed=args.seed, max_episode_steps=n_steps + 1, **env_kwargs)
    obs = env.reset()
    alive = np.ones(args.n_envs, dtype=bool)
    live = np.zeros((n_steps, args.n_envs), dtype=bool)  # before the env's first crash
    upright = np.zeros((n_steps, args.n_envs), dtype=bool)
    forearms = np.zeros((n_steps, args.n_envs))
    speed = np.zeros((n_steps, args.n_envs))
    tracking_error = np.zeros((n_steps, args.n_envs, 2))
    pitch = np.zeros((n_steps, args.n_envs))
    height_error = np.full((n_steps, args.n_envs), np.nan)
    saturated = np.zeros((n_steps, args.n_envs), dtype=bool)
    crash_step = np.full(args.n_envs, n_steps)
    stood = np.zeros(args.n_envs, dtype=bool)
    came_down = np.zeros(args.n_envs, dtype=bool)  # a front foot on the floor after standing up, while alive
    for t in range(n_steps):
        action = trained.act(obs)
        saturated[t] = np.all(action[:, REAR_THIGHS] >= 0.99, axis=1)
        obs, _, dones, infos = env.step(action)
        policy = obs["policy"] if isinstance(obs, dict) else obs
        pitch[t] = np.degrees(np.arcsin(np.clip(-policy[:, GRAVITY_X], -1.0, 1.0)))  # gravity . body x = -sin(p)
        if isinstance(obs, dict):
            height_error[t] = obs["critic"][:, CRITIC_BASE_HEIGHT] - np.array([info["command"][3] for info in infos])
        was_alive = alive.copy()
        alive &= ~dones
        crash_step[was_alive & dones] = t + 1
        live[t] = alive
        upright[t] = [info["is_upright"] for info in infos]
        forearms[t] = [info["front_feet_contacts"] for info in infos]
        came_down |= stood & (forearms[t] > 0) & was_alive
        stood |= upright[t] & was_alive
        tracking_error[t] = [info["tracking_error"] for info in infos]
        speed[t] = args.vx + tracking_error[t, :, 0]
    hold_crash_step = _hold_crash_steps(env, n_steps, args.seed) if args.upright_start else None
    env.close()
    stood_up = (upright & live).any(axis=0)
    stand_up_s = control_dt * (np.argmax(upright & live, axis=0)[stood_up] + 1)
    tracking_error = tracking_error[settle:]
    live, upright, forearms, speed = live[settle:], upright[settle:], forearms[settle:], speed[settle:]
    pitch, height_error, saturated = pitch[settle:], height_error[settle:], saturated[settle:]
    print(f"survived {alive.mean():.2f} of {args.n_envs} episodes of {args.seconds:g} s at vx = {args.vx:g} m/s")
    print(
        f"on the hind legs throughout (survived, no front foot down after standing up) {(alive & ~came_down).mean():.2f}; "
        f"came back down onto a front foot in {came_down.mean():.2f}"
    )
    if not alive.all():
        print(f"crashed episodes ended after {control_dt * np.median(crash_step[~alive]):.2f} s (median)")
    if hold_crash_step is not None:
        held = hold_crash_step == n_steps
        crashed = f", crashed after {control_dt * np.median(hold_crash_step[~held]):.2f} s (median)" if not held.all() else ""
        print(f"holding the balanced stance without feedback, from the same starts: survived {held.mean():.2f}{crashed}")
    if stood_up.any():
        print(f"stood up in {stood_up.mean():.2f} of the episodes, after {np.median(stand_up_s):.2f} s (median)")
    if not live.any():
        print(f"every episode crashed within the first {SETTLE_S:g} s")
        return
    front_feet = f"{forearms[live & upright].mean():.2f}" if (live & upright).any() else "- (never upright)"
    print(
        f"after the first {SETTLE_S:g} s: upright in {upright[live].mean():.2f} of the live steps, "
        f"front feet on the floor {front_feet} per upright step, mean vx {speed[live].mean():.3f} m/s"
    )
    x_rmse, y_rmse = np.sqrt(np.mean(np.square(tracking_error[live]), axis=0))
    print(f"tracking error after the first {SETTLE_S:g} s (live steps): x RMSE {x_rmse:.3f}, y RMSE {y_rmse:.3f} m/s")
    stance = live & upright
    if stance.any():
        height = (
            f", base height - z^c {np.nanmean(height_error[stance]):+.3f} m"
            if not np.isnan(height_error[stance]).all()
            else ""
        )
        print(
            f"upright steps: mean pitch {pitch[stance].mean():.0f} deg{height}, both rear-thigh actions at +1 "
            f"in {saturated[stance].mean():.2f}"
        )


def _hold_crash_steps(env: Go2BipedVecEnv, n_steps: int, seed: int) -> np.ndarray:
    """The step at which each env crashes when the stance's PD targets are held from the same starts."""
    env.seed(seed)
    env.reset()
    hold = np.stack([stance_hold_action(model, env.settings) for model in env.task.models])  # each env's own masses
    crash_step = np.full(env.num_envs, n_steps)
    alive = np.ones(env.num_envs, dtype=bool)
    for t in range(n_steps):
        dones = env.step(hold)[2]
        crash_step[alive & dones] = t + 1
        alive &= ~dones
    return crash_step


if __name__ == "__main__":
    main()
