"""The methods x seeds grid of the paper's Figs. 3 and 4 as Ray tasks (or one after another), then Tables II-IV and
the learning curves of what finished.

    python scripts/grid.py --seeds 1 2 3 -- --save-freq 500000
    python scripts/grid.py --methods dppo_adaptive ppo --seeds 1 2 --cpus-per-run 2 --address auto -- -n 5000000
    python scripts/grid.py --methods dppo_adaptive --variant lr3e-4="-params learning_rate:3e-4" --no-ray

Every ``--methods`` name is a YAML of ``--conf-dir`` (by default all but the risk-conditioned ones, which set
``alpha_range`` and are evaluated at an alpha of one's choice: ``evaluate.py --alpha A``), trained with ``ppo`` when its name
starts with ``ppo``, else with ``dppo`` (``NAME:ALGO`` says otherwise). Arguments after ``--`` go to every run's
``scripts/train.py``; each ``--variant NAME=ARGS`` adds a grid axis of its own overrides, as ``<method>+<NAME>``.
Dict arguments (``-params``, ``--env-kwargs``, ``--eval-env-kwargs``) are merged key by key, the variant's last,
and ``--env-kwargs`` into the YAML's ``env_kwargs``. Each run trains in ``--log-folder/<group>/seed_<seed>/`` with
its own log (``train.log``) and TensorBoard run (``tb/``), and ``--num-threads`` at ``--cpus-per-run``
(see :mod:`sb3_dppo.grid`).

Invoked again, the grid skips finished runs, resumes cut-short ones from their newest checkpoint (give the runs
``--save-freq``; SIGTERM, as Ray sends on preemption, saves too) and retries failed ones. A failed run is
reported with its log and does not stop the others; the exit code is 1 when any run did not finish.

By default the runs are Ray tasks: on a local Ray with the machine's cores (``--num-cpus`` to set them), or on
the cluster at ``--address``; ``--no-ray`` (or Ray not installed: ``pip install -e '.[cluster]'``) runs them one
after another. At the end, ``scripts/evaluate.py`` makes Tables II-IV (mean +- std over seeds) and Fig. 5 of the
finished runs but the risk-conditioned ones, and ``scripts/plot_learning_curves.py`` the learning curves of all
(mean +- standard error over seeds),
in ``--log-folder/results/``; ``--eval-n-envs`` and ``--eval-n-steps`` size the evaluation, ``--no-evaluate``
leaves both out. The evaluation reuses what an earlier one kept there (``evaluate.py --reuse``), so a grid run
again evaluates only the models that are new or changed.
"""

from __future__ import annotations

import argparse
import importlib.util
import shlex
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import yaml

from go2_biped_env.evaluation import PAPER_PROTOCOL
from sb3_dppo.grid import FORWARDED_ENV, Grid, GridRun, Method, report, run_environment, run_sequentially, run_with_ray

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"
#: Also passed on to the runs: where the official Go2 model is, and MuJoCo's rendering backend.
GO2_ENV = (*FORWARDED_ENV, "MENAGERIE_ROOT", "MUJOCO_GL")


def risk_conditioned(conf_file: Path) -> bool:
    """Whether the YAML trains a risk-conditioned DPPO (``alpha_range``), whose evaluation takes an alpha."""
    configs = yaml.safe_load(conf_file.read_text()).values()
    return any(isinstance(config, dict) and "alpha_range" in config for config in configs)


def parse_methods(specs: list[str] | None, conf_dir: Path) -> list[Method]:
    """``NAME[:ALGO]`` specs as methods of the YAMLs in ``conf_dir`` (when none is given, all but the risk-conditioned
    ones)."""
    available = sorted(path.stem for path in conf_dir.glob("*.yml"))
    default = [name for name in available if not risk_conditioned(conf_dir / f"{name}.yml")]
    methods = []
    for spec in specs or default:
        name, _, algo = spec.partition(":")
        if name not in available:
            raise SystemExit(f"--methods {spec!r}: no {name}.yml in {conf_dir} (there are {available})")
        algo = algo or ("ppo" if name.startswith("ppo") else "dppo")
        methods.append(Method(name, (conf_dir / f"{name}.yml").absolute(), algo))
    return methods


def parse_variants(specs: list[str]) -> dict[str, list[str]]:
    """``NAME=ARGS`` specs as variants: a name and its rl_zoo3 arguments, split as a shell would."""
    variants = {}
    for spec in specs:
        name, equals, args = spec.partition("=")
        if not equals or not args.strip():
            raise SystemExit(f"--variant {spec!r}: expected NAME=ARGS, e.g. lr3e-4='-params learning_rate:3e-4'")
        variants[name] = shlex.split(args)
    return variants


def label(group: str) -> str:
    """A group's name in the tables and plots: the algorithm in capitals as the paper writes it (``DPPO_adaptive``,
    ``PPO``), so that the paper's rows show beside ours."""
    method, plus, variant = group.partition("+")
    algo, underscore, rest = method.partition("_")
    return algo.upper() + underscore + rest + plus + variant


def evaluate_and_plot(runs: list[GridRun], out: Path, n_envs: int, n_steps: int) -> bool:
    """Tables II-IV and Fig. 5 (``evaluate.py``) and learning curves (``plot_learning_curves.py``) of ``runs``, by
    group, into ``out``; returns whether both succeeded."""
    models: dict[str, list[str]] = defaultdict(list)
    curves: dict[str, list[str]] = defaultdict(list)
    for run in runs:
        if risk_conditioned(run.method.conf_file):
            print(f"[grid] {run.group} seed {run.seed} is risk-conditioned: evaluate it at an alpha, evaluate.py --alpha A")
        else:
            models[label(run.group)].append(str(run.run_dir))
        tensorboard = run.tensorboard_run()
        if tensorboard is not None:
            curves[label(run.group)].append(str(tensorboard))
    evaluate = [str(SCRIPTS / "evaluate.py"), "--n-envs", str(n_envs), "--n-steps", str(n_steps), "--out", str(out)]
    evaluate.append("--reuse")  # a grid run again evaluates only its new or changed models
    evaluate += [item for name, paths in models.items() for item in ("--model", f"{name}={','.join(paths)}")]
    plot = [str(SCRIPTS / "plot_learning_curves.py"), "--out", str(out / "learning_curves.png")]
    plot += [item for name, paths in curves.items() for item in ("--runs", f"{name}={','.join(paths)}")]
    ok = True
    for command in (evaluate, plot) if models else (plot,):
        print(f"[grid] {Path(command[0]).name} of {len(runs)} runs", flush=True)
        ok = subprocess.run([sys.executable, *command], check=False).returncode == 0 and ok
    return ok


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    zoo_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--methods", nargs="+", metavar="NAME[:ALGO]", help="YAMLs of --conf-dir (default: all)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=ARGS", help="overrides, as a grid axis")
    parser.add_argument("--env", default="Go2Biped-v0")
    parser.add_argument("--conf-dir", type=Path, default=ROOT / "zoo_hyperparams")
    parser.add_argument("--log-folder", type=Path, default=Path("logs/grid"))
    parser.add_argument("--cpus-per-run", type=int, default=1, help="CPUs of each run (its torch and physics threads)")
    parser.add_argument("--address", help="join the Ray cluster at this address (e.g. auto, ray://HEAD:10001)")
    parser.add_argument("--num-cpus", type=int, help="CPUs of a local Ray (default: the machine's)")
    parser.add_argument("--no-ray", action="store_true", help="run the grid one run after another, without Ray")
    parser.add_argument("--no-evaluate", action="store_true", help="no tables and plots at the end")
    parser.add_argument("--eval-n-envs", type=int, default=PAPER_PROTOCOL.episodes_per_velocity, help="evaluate.py's --n-envs")
    parser.add_argument("--eval-n-steps", type=int, default=1000, help="evaluate.py's --n-steps")
    args = parser.parse_args(argv)
    if args.cpus_per_run < 1:
        raise SystemExit(f"--cpus-per-run {args.cpus_per_run} must be >= 1")
    if args.no_ray and (args.address or args.num_cpus):
        raise SystemExit("--address and --num-cpus are Ray's; leave them out with --no-ray")
    if "--num-threads" not in zoo_args:
        zoo_args += ["--num-threads", str(args.cpus_per_run)]
    try:
        methods, variants = parse_methods(args.methods, args.conf_dir), parse_variants(args.variant)
        grid = Grid(methods, args.seeds, args.env, args.log_folder, zoo_args, variants)
        runs = grid.runs()
    except ValueError as error:
        raise SystemExit(str(error)) from error
    train_command = [sys.executable, str(SCRIPTS / "train.py")]
    env = run_environment(args.cpus_per_run, GO2_ENV)
    use_ray = not args.no_ray and importlib.util.find_spec("ray") is not None
    if args.address and not use_ray:
        raise SystemExit(f"--address {args.address}: Ray is not installed (pip install -e '.[cluster]')")
    if not args.no_ray and not use_ray:
        print("[grid] Ray is not installed (pip install -e '.[cluster]'): the runs go one after another", flush=True)
    print(f"[grid] {len(runs)} runs under {grid.root.absolute()}, {'on Ray' if use_ray else 'one after another'}")
    if use_ray:
        results = run_with_ray(runs, train_command, args.cpus_per_run, args.address, args.num_cpus, env)
    else:
        results = run_sequentially(runs, train_command, env)
    print(report(results), flush=True)
    finished = [result.run for result in results if result.done]
    evaluated = True
    if finished and not args.no_evaluate:
        evaluated = evaluate_and_plot(finished, grid.root.absolute() / "results", args.eval_n_envs, args.eval_n_steps)
    return 0 if len(finished) == len(results) and evaluated else 1


if __name__ == "__main__":
    sys.exit(main())
