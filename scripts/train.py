"""Train, watch or record any method of the paper through rl_zoo3, with DPPO registered.

    python scripts/train.py --algo dppo --env Go2Biped-v0 --conf-file zoo_hyperparams/dppo_adaptive.yml
    python scripts/train.py enjoy --algo dppo --env Go2Biped-v0 -f logs --exp-id 1
    python scripts/train.py record_video --algo dppo --env Go2Biped-v0 -f logs -n 500

The first word picks rl_zoo3's entry point (``train`` by default, ``enjoy`` or ``record_video``);
every other argument is rl_zoo3's own (``--help`` lists them). Go2Biped-v0 trains on the batched
VecEnv, ``--progress`` shows SB3's progress bar, and Ctrl-C saves the model as the zoo does.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # go2_zoo, for the YAML's callback paths

import go2_zoo  # noqa: E402  (importing it registers the Go2Biped envs too)

ENTRY_POINTS = {"train": "rl_zoo3.train", "enjoy": "rl_zoo3.enjoy", "record_video": "rl_zoo3.record_video"}


def main(argv: list[str]) -> None:
    entry = "train"
    if argv and argv[0] in ENTRY_POINTS:
        entry, argv = argv[0], argv[1:]
    go2_zoo.install()
    sys.argv = [f"rl_zoo3 {entry}", *argv]
    if entry == "train":
        import rl_zoo3.train

        rl_zoo3.train.train()
    else:
        runpy.run_module(ENTRY_POINTS[entry], run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
