"""Write the pickle-free files of a trained model you trust: the safetensors weights and the JSON of its settings
and observation statistics, beside its zip and pickle.

Usage::

    python scripts/convert_model.py RUN_OR_ZIP [RUN_OR_ZIP ...] [--algo ppo|dppo]

``RUN_OR_ZIP`` is a zoo run folder (its final model and every checkpoint are converted) or one model ``.zip``.
Converting unpickles the files, which runs any code their author put in them: convert only models you trust,
such as your own runs. Afterwards every script loads the model from the pickle-free files, without
``--allow-pickle`` (see README, "Loading models safely").
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sb3_dppo.run_folder import ALGORITHMS, convert_run


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("models", type=Path, nargs="+", metavar="RUN_OR_ZIP", help="zoo run folder or model .zip")
    parser.add_argument("--algo", choices=sorted(ALGORITHMS), default=None, help="default: the run's, or the zip's")
    args = parser.parse_args(argv)
    for path in args.models:
        try:
            written = convert_run(path, algo=args.algo)
        except FileNotFoundError as error:
            raise SystemExit(str(error)) from error
        print(f"{path}: wrote {len(written)} files")
        for file in written:
            print(f"  {file}")


if __name__ == "__main__":
    main()
