"""Drive the simulated Go2 live: an exported policy in MuJoCo's viewer, its velocity command on the keyboard.

Usage::

    python scripts/teleop.py exported/policy.onnx [--robot primitive|menagerie|PATH] [--alpha A]

The control loop is ``scripts/deploy_sim.py``'s, :class:`go2_biped_env.deploy.Deployment` (sensor-only
observation, ONNX policy, PD at 50 Hz), paced in real time, with MuJoCo's passive viewer
(``mujoco.viewer.launch_passive``) and its key callback changing the command. MuJoCo's viewer binds almost every
letter key (rendering toggles), so the command uses the arrow and navigation keys; the key map is printed at
start and by ``--help``. A risk-conditioned policy starts at ``--alpha``, and Insert / Delete raise and lower it.
Commands stay within Go2Biped-v0's training ranges. It needs a display: without one (no DISPLAY
on Linux, or a viewer that fails to open) it exits with a message and status 1; use
``scripts/deploy_sim.py`` for a headless run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from go2_biped_env.commands import command_bounds
from go2_biped_env.config import CommandConfig
from go2_biped_env.deploy import Deployment

# GLFW key codes, as the viewer's key callback receives them.
KEY_UP, KEY_DOWN, KEY_LEFT, KEY_RIGHT = 265, 264, 263, 262
KEY_PAGE_UP, KEY_PAGE_DOWN, KEY_HOME, KEY_END = 266, 267, 268, 269
KEY_INSERT, KEY_DELETE = 260, 261
VELOCITY_STEP = 0.1
#: The change of a risk-conditioned policy's alpha per key press.
ALPHA_STEP = 0.1
#: key -> (command component: 0 vx, 1 vy, 2 wyaw; change)
VELOCITY_KEYS = {
    KEY_UP: (0, VELOCITY_STEP),
    KEY_DOWN: (0, -VELOCITY_STEP),
    KEY_PAGE_UP: (1, VELOCITY_STEP),
    KEY_PAGE_DOWN: (1, -VELOCITY_STEP),
    KEY_LEFT: (2, VELOCITY_STEP),
    KEY_RIGHT: (2, -VELOCITY_STEP),
}
KEY_HELP = """keys:
  Up / Down          vx   +/- 0.1 m/s   (forward / backward)
  Page Up / Down     vy   +/- 0.1 m/s   (left / right)
  Left / Right       wyaw +/- 0.1 rad/s (turn left / right)
  Home               stop (zero velocity command)
  End                reset the robot to the four-legged stand
  Insert / Delete    alpha +/- 0.1 (a risk-conditioned policy: more averse / more seeking)"""


def display_available() -> bool:
    """False where a window surely cannot open: Linux without an X or Wayland display."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class KeyboardCommand:
    """The viewer's key callback: edits the deployment's velocity command, asks the loop for resets."""

    def __init__(self, deployment: Deployment) -> None:
        self.deployment = deployment
        self.bounds = command_bounds(CommandConfig())[:3]
        self.reset_requested = False

    def __call__(self, key: int) -> None:
        command = self.deployment.command.copy()
        if key in (KEY_INSERT, KEY_DELETE) and self.deployment.alpha is not None:
            self.deployment.alpha += ALPHA_STEP if key == KEY_INSERT else -ALPHA_STEP
            print(f"alpha: {self.deployment.alpha:+.2f}", flush=True)
            return
        if key in VELOCITY_KEYS:
            index, change = VELOCITY_KEYS[key]
            command[index] = np.clip(command[index] + change, *self.bounds[index])
        elif key == KEY_HOME:
            command[:3] = 0.0
        elif key == KEY_END:
            self.reset_requested = True
            return
        else:
            return
        self.deployment.command = command  # one reference swap: the loop never sees half an update
        print(f"command: vx {command[0]:+.1f} m/s, vy {command[1]:+.1f} m/s, wyaw {command[2]:+.1f} rad/s", flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, epilog=KEY_HELP, allow_abbrev=False
    )
    parser.add_argument("policy", help="exported ONNX policy (scripts/export_policy.py)")
    parser.add_argument(
        "--robot", default="primitive", help="'primitive' (ours), 'menagerie' (official; set MENAGERIE_ROOT) or an MJCF path"
    )
    parser.add_argument("--alpha", type=float, default=None, help="the starting risk input of a risk-conditioned policy")
    args = parser.parse_args(argv)
    if not display_available():
        sys.exit("teleop.py needs a display, and DISPLAY is not set; for a headless run use scripts/deploy_sim.py")
    import mujoco.viewer

    try:
        deployment = Deployment(args.policy, args.robot, alpha=args.alpha)
    except ValueError as err:
        parser.error(str(err))
    keyboard = KeyboardCommand(deployment)
    try:
        viewer = mujoco.viewer.launch_passive(deployment.model, deployment.data, key_callback=keyboard)
    except Exception as err:  # GLFW, OpenGL or platform errors: all mean no window
        sys.exit(f"teleop.py needs a display, and the MuJoCo viewer failed to open: {err}")
    print(KEY_HELP, flush=True)
    control_dt = deployment.settings.control_dt
    with viewer:
        next_tick = time.perf_counter()
        while viewer.is_running():
            with viewer.lock():
                if keyboard.reset_requested:
                    deployment.reset()
                    keyboard.reset_requested = False
                deployment.step()
            viewer.sync()
            next_tick += control_dt
            time.sleep(max(0.0, next_tick - time.perf_counter()))


if __name__ == "__main__":
    main()
