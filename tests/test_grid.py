"""scripts/grid.py and sb3_dppo.grid: the grid's layout and overrides, and tiny grids on Ray and without it."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_dppo import DPPO
from sb3_dppo.grid import Grid, Method, merge_overrides

ROOT = Path(__file__).resolve().parent.parent
CONFS = ROOT / "zoo_hyperparams"
HAS_RAY = importlib.util.find_spec("ray") is not None
#: What ``ray.init`` logs when it starts a local instance.
RAY_STARTED = "Started a local Ray instance"
# 12 rollouts of 4 envs x 24 steps with small nets: a few seconds of training per run.
TINY = ["-n", "1152", "--eval-freq", "-1", "-params", "n_envs:4", "batch_size:48", "policy_kwargs:dict(net_arch=[32])"]
# The evaluation at its smallest: 1 env per condition, 10 steps.
TINY_EVALUATION = ["--eval-n-envs", "1", "--eval-n-steps", "10"]


def test_each_run_has_its_folder_and_the_overrides_merge_key_by_key(tmp_path: Path) -> None:
    method = Method("dppo_adaptive", CONFS / "dppo_adaptive.yml", "dppo")
    grid = Grid(
        [method],
        [1, 2],
        "Go2Biped-v0",
        tmp_path,
        overrides=["-n", "1000", "-params", "n_envs:4", "batch_size:48", "--env-kwargs", "max_episode_steps:50"],
        variants={"lr": ["-params", "learning_rate:3e-4", "n_envs:2"]},
    )
    runs = grid.runs()
    assert [(run.group, run.seed) for run in runs] == [("dppo_adaptive+lr", 1), ("dppo_adaptive+lr", 2)]
    run = runs[1]
    assert run.folder == tmp_path / "dppo_adaptive+lr" / "seed_2"
    assert run.run_dir == run.folder / "dppo" / "Go2Biped-v0_1" and run.log == run.folder / "train.log"
    args = run.train_arguments()
    assert args[:12] == [
        "--algo",
        "dppo",
        "--env",
        "Go2Biped-v0",
        "--conf-file",
        str(CONFS / "dppo_adaptive.yml"),
        "--seed",
        "2",
        "-f",
        str(run.folder),
        "--tensorboard-log",
        str(run.folder / "tb"),
    ]
    params = args[args.index("--hyperparams") + 1 : args.index("--env-kwargs")]
    assert params == ["n_envs:2", "batch_size:48", "learning_rate:3e-4"]  # the variant's n_envs wins
    # the env kwargs go into the YAML's, which rl_zoo3 would have dropped
    env_kwargs = args[args.index("--env-kwargs") + 1 :]
    assert env_kwargs == [
        "task_version:3",
        "privileged_obs:True",
        "upright_start_fraction:0.5",
        "upright_start_pose:'loaded_stance'",
        "init_joint_noise:0.02",
        "max_episode_steps:50",
    ]
    assert args[12:14] == ["-n", "1000"]


def test_bad_grids_are_refused_with_the_bad_value(tmp_path: Path, script_module) -> None:
    method = Method("ppo", CONFS / "ppo.yml", "ppo")
    with pytest.raises(ValueError, match=r"\['--seed'\]"):
        merge_overrides(method, "Go2Biped-v0", ["--seed", "3"])
    with pytest.raises(ValueError, match="-params needs key:value items, got --progress"):
        merge_overrides(method, "Go2Biped-v0", ["-params", "--progress"])
    with pytest.raises(ValueError, match="'learning_rate'"):
        merge_overrides(method, "Go2Biped-v0", ["-params", "learning_rate"])
    with pytest.raises(ValueError, match=r"distinct seeds, got \[1, 1\]"):
        Grid([method], [1, 1], "Go2Biped-v0", tmp_path)
    with pytest.raises(ValueError, match="'a/b'"):
        Grid([method], [1], "Go2Biped-v0", tmp_path, variants={"a/b": []})
    script = script_module("grid")
    with pytest.raises(SystemExit, match=r"no dppo_fast\.yml in"):
        script.parse_methods(["dppo_fast"], CONFS)
    with pytest.raises(SystemExit, match="expected NAME=ARGS"):
        script.parse_variants(["lr"])
    assert [(m.name, m.algo) for m in script.parse_methods(["ppo", "dppo_neutral", "dppo_averse:ppo"], CONFS)] == [
        ("ppo", "ppo"),
        ("dppo_neutral", "dppo"),
        ("dppo_averse", "ppo"),
    ]
    # by default every YAML but the risk-conditioned one, which evaluate.py evaluates at a chosen alpha only
    defaults = [m.name for m in script.parse_methods(None, CONFS)]
    assert "dppo_risk_conditioned" not in defaults and {"ppo", "dppo_adaptive", "dppo_neutral", "dppo_averse"} <= set(defaults)
    assert [m.name for m in script.parse_methods(["dppo_risk_conditioned"], CONFS)] == ["dppo_risk_conditioned"]
    # names as the paper's tables write them, so that its rows show beside ours
    assert [script.label(g) for g in ("dppo_adaptive", "ppo+lr", "dppo_adaptive_wo_support+lr_x")] == [
        "DPPO_adaptive",
        "PPO+lr",
        "DPPO_adaptive_wo_support+lr_x",
    ]


def test_a_risk_conditioned_run_is_plotted_but_left_out_of_the_tables(
    tmp_path: Path, monkeypatch, capsys, script_module
) -> None:
    script = script_module("grid")
    methods = script.parse_methods(["dppo_risk_conditioned", "ppo"], CONFS)
    runs = Grid(methods, [1], "Go2Biped-v0", tmp_path).runs()
    commands = []
    monkeypatch.setattr(
        script.subprocess, "run", lambda command, check: commands.append(command) or subprocess.CompletedProcess(command, 0)
    )
    assert script.evaluate_and_plot(runs, tmp_path / "results", 2, 10)
    evaluate, plot = commands
    models = [evaluate[i + 1] for i, word in enumerate(evaluate) if word == "--model"]
    assert evaluate[1].endswith("evaluate.py") and models == [f"PPO={runs[1].run_dir}"]  # the tables: PPO's run alone
    assert "--reuse" in evaluate  # a grid run again evaluates only the models its last evaluation has not
    assert plot[1].endswith("plot_learning_curves.py")
    assert "dppo_risk_conditioned seed 1 is risk-conditioned: evaluate it at an alpha" in capsys.readouterr().out


def grid(root: Path, *args: str, backend: str) -> subprocess.CompletedProcess:
    backend_args = ["--num-cpus", "2"] if backend == "ray" else ["--no-ray"]
    command = [sys.executable, str(ROOT / "scripts" / "grid.py"), "--methods", "dppo_neutral", "ppo", "--seeds", "1"]
    command += ["--log-folder", str(root), *backend_args, *args]
    return subprocess.run(command, cwd=root, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_a_grid_finishes_resumes_and_reports_a_failed_run(tmp_path: Path) -> None:
    """One after another: a failed run, a cut-short one resumed in place, a failed one started again, then nothing to
    do. :func:`sb3_dppo.grid.execute` decides all of it, on Ray too (see the Ray test)."""
    dppo, ppo = (tmp_path / "dppo_neutral" / "seed_1", tmp_path / "ppo" / "seed_1")
    # PPO takes no alpha: its run fails, DPPO's finishes, and only DPPO's is evaluated
    first = grid(tmp_path, *TINY_EVALUATION, "--", *TINY, "alpha:0.1", backend="sequential")
    assert first.returncode == 1, first.stdout[-3000:] + first.stderr[-3000:]
    assert "one after another" in first.stdout and "1 of 2 runs finished" in first.stdout
    assert f"ppo seed 1 failed, exit code 1; log: {ppo / 'train.log'}" in first.stdout
    assert "unexpected keyword argument 'alpha'" in first.stdout  # the tail of its log
    tables = (tmp_path / "results" / "tables.md").read_text()
    assert "| DPPO_neutral |" in tables and "| PPO |" not in tables
    assert (tmp_path / "results" / "learning_curves.png").stat().st_size > 10_000

    # DPPO's run was cut short (its total grew by a rollout); PPO's, without the bad override, starts again
    record_path = dppo / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0" / "run.json"
    record = json.loads(record_path.read_text())
    record_path.write_text(json.dumps({**record, "total_timesteps": record["total_timesteps"] + 96}))
    second = grid(tmp_path, *TINY_EVALUATION, "--", *TINY, backend="sequential")
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert "2 of 2 runs finished" in second.stdout
    last_start = (dppo / "train.log").read_text().split("\n# ")[-1]
    assert last_start.split("\n")[0].endswith(
        f"(cut short) {sys.executable} {ROOT / 'scripts' / 'train.py'} --resume {dppo}/dppo/Go2Biped-v0_1"
    )
    assert DPPO.load(dppo / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0.zip").num_timesteps == record["total_timesteps"] + 96
    assert [p.name for p in (dppo / "dppo").iterdir()] == ["Go2Biped-v0_1"]  # resumed in place
    assert [p.name for p in (dppo / "tb" / "Go2Biped-v0").iterdir()] == ["DPPO_1"]  # the same TensorBoard run
    assert "(stale)" in (ppo / "train.log").read_text()
    assert [p.name for p in (ppo / "tb" / "Go2Biped-v0").iterdir()] == ["PPO_1"]  # the failed start's is gone
    tables = (tmp_path / "results" / "tables.md").read_text()
    assert "| DPPO_neutral |" in tables and "| PPO |" in tables

    # nothing left to do: both are skipped, their logs untouched
    logs = [(folder / "train.log").read_text() for folder in (dppo, ppo)]
    third = grid(tmp_path, "--no-evaluate", "--", *TINY, backend="sequential")
    assert third.returncode == 0, third.stdout[-3000:] + third.stderr[-3000:]
    assert third.stdout.count(": skipped") == 2 and "2 of 2 runs finished" in third.stdout
    assert [(folder / "train.log").read_text() for folder in (dppo, ppo)] == logs


@pytest.mark.skipif(not HAS_RAY, reason="Ray is not installed (pip install -e '.[cluster]'); the sequential grid is tested")
@pytest.mark.slow
def test_a_grid_on_ray_runs_each_run_as_a_task_and_skips_finished_ones_without_ray(tmp_path: Path) -> None:
    """The runs go out as Ray tasks and come back with their results, a failed one with its log; once every run has
    finished, the grid skips them all without starting Ray. Resuming and starting again are :func:`execute`'s, the same
    in a Ray task as one after another, so the sequential test covers them."""
    dppo, ppo = (tmp_path / "dppo_neutral" / "seed_1", tmp_path / "ppo" / "seed_1")
    first = grid(tmp_path, "--no-evaluate", "--", *TINY, "alpha:0.1", backend="ray")
    assert first.returncode == 1, first.stdout[-3000:] + first.stderr[-3000:]
    assert "on Ray" in first.stdout and RAY_STARTED in first.stdout + first.stderr
    assert "1 of 2 runs finished" in first.stdout
    assert f"ppo seed 1 failed, exit code 1; log: {ppo / 'train.log'}" in first.stdout
    assert "unexpected keyword argument 'alpha'" in first.stdout  # the tail of its log, from the task
    assert DPPO.load(dppo / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0.zip").num_timesteps == 1152
    assert not (tmp_path / "results").exists()

    # PPO's run as if it had finished: a copy of DPPO's finished folder under PPO's name
    shutil.rmtree(ppo / "ppo", ignore_errors=True)
    shutil.copytree(dppo / "dppo", ppo / "ppo")
    logs = [(folder / "train.log").read_text() for folder in (dppo, ppo)]
    second = grid(tmp_path, "--no-evaluate", "--", *TINY, backend="ray")
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert second.stdout.count(": skipped") == 2 and "2 of 2 runs finished" in second.stdout
    assert RAY_STARTED not in second.stdout + second.stderr
    assert [(folder / "train.log").read_text() for folder in (dppo, ppo)] == logs
