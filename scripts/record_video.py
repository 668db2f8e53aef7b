"""An offscreen MP4 of a trained policy: standing up, walking forward and backward, turning.

    MUJOCO_GL=egl python scripts/record_video.py --model logs/dppo/Go2Biped-v0_1 --out videos/go2.mp4
    MUJOCO_GL=egl python scripts/record_video.py --model RUN --segment 0.5,0,0,6 --segment 0,0,0.8,4

Each ``--segment vx,vy,wyaw,seconds`` holds a command for that long; the default program is
stand still 4 s (the stand-up), forward 0.5 m/s 4 s, backward 0.5 m/s 4 s, turn 0.8 rad/s 4 s.
Every episode starts on four legs; a crash shows, then a new episode starts within the same segment (on four
legs again), and the crashes are counted at the end. The zoo's recorder works too:
``scripts/train.py record_video --algo dppo --env Go2Biped-v0 -f logs``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import imageio
from stable_baselines3.common.vec_env import DummyVecEnv

import go2_biped_env  # noqa: F401
from go2_biped_env.evaluation import evaluation_env_kwargs
from sb3_dppo.run_folder import ALLOW_PICKLE_HELP, PickleRefusedError, load_trained

DEFAULT_PROGRAM = ((0.0, 0.0, 0.0, 4.0), (0.5, 0.0, 0.0, 4.0), (-0.5, 0.0, 0.0, 4.0), (0.0, 0.0, 0.8, 4.0))


def parse_segment(text: str) -> tuple[float, float, float, float]:
    values = tuple(float(v) for v in text.split(","))
    if len(values) != 4 or values[3] <= 0:
        raise argparse.ArgumentTypeError(f"segment {text!r}: expected vx,vy,wyaw,seconds with seconds > 0")
    return values  # type: ignore[return-value]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--model", required=True, help="zoo run folder or model zip")
    parser.add_argument("--env", default="Go2Biped-v0", help="Go2Biped-v0 or a scenario: Go2BipedCart-v0, ...")
    parser.add_argument("--segment", type=parse_segment, action="append", help="vx,vy,wyaw,seconds (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("videos/go2_biped.mp4"))
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--allow-pickle", action="store_true", help=ALLOW_PICKLE_HELP)
    args = parser.parse_args(argv)
    program = args.segment or DEFAULT_PROGRAM
    try:
        trained = load_trained(args.model, allow_pickle=args.allow_pickle)
    except PickleRefusedError as error:
        raise SystemExit(str(error)) from error
    env_kwargs = evaluation_env_kwargs(trained.env_kwargs, command=program[0][:3])  # four legs, no pushes
    venv = DummyVecEnv(
        [
            lambda: gym.make(
                args.env, render_mode="rgb_array", width=args.width, height=args.height, max_episode_steps=10**9, **env_kwargs
            )
        ]
    )
    env = venv.envs[0].unwrapped
    venv.seed(args.seed)
    obs = venv.reset()
    frames, falls = [], 0
    for vx, vy, wyaw, seconds in program:
        env.set_command((vx, vy, wyaw))
        for _ in range(round(seconds / env.settings.control_dt)):
            obs, _, dones, _ = venv.step(trained.act(obs))
            if dones[0]:  # the reset restored the first segment's command
                falls += 1
                env.set_command((vx, vy, wyaw))
            frames.append(env.render())
    venv.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(args.out, frames, fps=env.metadata["render_fps"], macro_block_size=1)
    print(f"wrote {args.out}: {len(frames)} frames, {len(program)} segments, {falls} crash(es)")


if __name__ == "__main__":
    main()
