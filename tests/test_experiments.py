"""End to end, at tiny budgets: zoo training of DPPO and PPO, resuming it, the evaluation tables, plots and reports."""

from __future__ import annotations

import json
import pickle
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rl_zoo3.utils import get_class_by_name
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from torch import nn

from go2_biped_env.config import RANDOMIZED_RANGES
from go2_biped_env.evaluation import trained_env_kwargs
from go2_biped_env.randomization import NO_CHANGE
from go2_biped_env.robot import official_model_available
from go2_biped_env.sb3 import (
    BalanceAssistCurriculum,
    CommandCurriculum,
    Go2TrainingCallback,
    HoldMilestone,
    RandomizationCurriculum,
)
from go2_biped_env.sb3.zoo import LEGACY_CALLBACKS, upgrade_callbacks, with_recorded_env_kwargs
from sb3_dppo import EnvStages, RiskConditionedVecEnv
from sb3_dppo.common.activations import FastELU
from sb3_dppo.run_folder import keep_run, load_trained, newest_saved_model, read_yaml
from sb3_dppo.zoo import resolve_policy_classes

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"
CONFIGS = sorted((ROOT / "zoo_hyperparams").glob("*.yml"))
# Two rollouts of 4 envs x 24 steps, small nets: the pipeline, not the learning.
TINY = [
    "-n",
    "192",
    "--eval-freq",
    "96",
    "--eval-episodes",
    "1",
    "--seed",
    "0",
    "--hyperparams",
    "n_envs:4",
    "batch_size:48",
    # the YAMLs' activation and optimizer, by import path, through training, saving and every loader
    "policy_kwargs:dict(net_arch=[32], activation_fn='sb3_dppo.common.activations.FastELU', "
    "optimizer_kwargs=dict(eps=1e-5, fused=True))",
]


def run(script: str, *args: str, cwd: Path) -> str:
    result = subprocess.run(
        [sys.executable, str(SCRIPTS / script), *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout + result.stderr


def load(path: Path) -> dict:
    return yaml.safe_load(path.read_text())["Go2Biped-v0"]


def test_methods_share_every_hyperparameter_that_applies() -> None:
    configs = {path.stem: load(path) for path in CONFIGS}
    assert set(configs) == {
        "dppo_adaptive",
        "dppo_neutral",
        "dppo_averse",
        "dppo_seeking",
        "ppo",
        "dppo_adaptive_wo_support",
        "dppo_adaptive_wo_balance",
        "dppo_risk_conditioned",
        "dppo_risk_conditioned_from_adaptive",
    }
    started = configs.pop("dppo_risk_conditioned_from_adaptive")  # checked against its from-scratch twin below
    reference = configs["dppo_adaptive"]
    method_specific = {"alpha", "callback", "policy", "env_kwargs", "alpha_range", "vec_env_wrapper"}
    for name, config in configs.items():
        for key in set(config) & set(reference) - method_specific:
            assert config[key] == reference[key], f"{name}.{key} differs from dppo_adaptive"
        assert config["env_kwargs"]["privileged_obs"] is True
    assert {c["alpha"] for n, c in configs.items() if n != "ppo"} == {0.0, 0.2, -0.2}
    schedule = [c for c in reference["callback"] if isinstance(c, dict) and "sb3_dppo.EnvStages" in c]
    for name, config in configs.items():  # every method trains through the same stages and curricula
        assert [c for c in config["callback"] if isinstance(c, dict) and "sb3_dppo.EnvStages" in c] == schedule != [], name
        EnvStages(**schedule[0]["sb3_dppo.EnvStages"])  # the stages are valid: every stage's callbacks resolve
        for callback in config["callback"]:  # each names an importable class, as rl_zoo3 resolves it
            assert isinstance(get_class_by_name(next(iter(callback)) if isinstance(callback, dict) else callback), type), (
                name,
                callback,
            )
    # the recipe ends in the judge's randomization (the task's whole ranges), at full width before the run's end
    last = schedule[0]["sb3_dppo.EnvStages"]["stages"][-1]
    assert last["env"]["randomization"] == {}
    (widening,) = [c["go2_biped_env.sb3.RandomizationCurriculum"] for c in last["callbacks"] if "Randomization" in str(c)]
    curriculum = RandomizationCurriculum(**widening)
    end, horizon = int(reference["n_timesteps"]), curriculum.total_timesteps or int(reference["n_timesteps"])
    assert curriculum.value(curriculum.ramp_start, horizon) == 0.25 and curriculum.value(end - 10**6, horizon) == 1.0
    risk_conditioned = configs["dppo_risk_conditioned"]  # alpha an input: drawn by the wrapper, from DPPO's range
    ((wrapper, wrapper_kwargs),) = risk_conditioned["vec_env_wrapper"][0].items()
    assert get_class_by_name(wrapper) is RiskConditionedVecEnv
    assert wrapper_kwargs["alpha_range"] == risk_conditioned["alpha_range"] == [-0.3, 0.5]
    assert not any("RiskAdaptiveCallback" in str(callback) for callback in risk_conditioned["callback"])
    # the twin started from the shipped policy: every hyperparameter the same, and the last stage's settings throughout
    for key in set(risk_conditioned) | set(started):
        if key not in ("n_timesteps", "env_kwargs", "callback"):
            assert started[key] == risk_conditioned[key], key
    assert started["env_kwargs"] == {**risk_conditioned["env_kwargs"], **last["env"]}
    assert started["callback"][1]["sb3_dppo.StartFrom"]["model"] == "models/dppo_adaptive_v3"  # its settings: the ones above
    assert load_trained(ROOT / "models" / "dppo_adaptive_v3").env_kwargs == started["env_kwargs"]
    assert configs["dppo_adaptive_wo_support"]["env_kwargs"]["reward_scales"] == {"support_polygon": 0.0}
    assert configs["dppo_adaptive_wo_balance"]["env_kwargs"]["reward_scales"] == {"upright_balance": 0.0}
    # the nets' classes resolve as the zoo resolves them: torch's ELU in its faster form, SB3's Adam eps, fused
    policy_kwargs = resolve_policy_classes(eval(reference["policy_kwargs"], {"nn": nn}))
    assert policy_kwargs["activation_fn"] is FastELU
    assert policy_kwargs["optimizer_kwargs"] == {"eps": 1e-5, "fused": True}


def test_a_policy_class_path_that_names_nothing_is_named() -> None:
    with pytest.raises(ValueError, match=r"policy_kwargs activation_fn 'torch\.nn\.NoSuchELU' names nothing importable"):
        resolve_policy_classes({"activation_fn": "torch.nn.NoSuchELU", "net_arch": [8]})


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Logs of two tiny zoo runs: DPPO_adaptive and PPO."""
    logs = tmp_path_factory.mktemp("logs")
    for algo, method in (("dppo", "dppo_adaptive"), ("ppo", "ppo")):
        run(
            "train.py",
            "--algo",
            algo,
            "--env",
            "Go2Biped-v0",
            "--conf-file",
            str(ROOT / f"zoo_hyperparams/{method}.yml"),
            "-f",
            str(logs),
            "--tensorboard-log",
            str(logs / "tb"),
            *TINY,
            cwd=ROOT,
        )
    return logs


def _scalar_tags(run_dir: Path) -> set[str]:
    events = EventAccumulator(str(run_dir))
    events.Reload()
    return set(events.Tags()["scalars"])


@pytest.mark.slow
def test_zoo_training_writes_models_and_tensorboard(trained: Path) -> None:
    for algo in ("dppo", "ppo"):
        assert (trained / algo / "Go2Biped-v0_1" / "Go2Biped-v0.zip").is_file()
        assert (trained / algo / "Go2Biped-v0_1" / "evaluations.npz").is_file()  # the eval env matched the model
        assert (trained / algo / "Go2Biped-v0_1" / "Go2Biped-v0" / "vecnormalize.pkl").is_file()
    dppo_tags = _scalar_tags(trained / "tb" / "Go2Biped-v0" / "DPPO_1")
    assert {
        "train/alpha",
        "train/cv",
        "train/cv_raw",
        "train/quantile_loss",
        "go2/reward/linear_tracking",
        "go2/termination_rate",
        "go2/upright_fraction",
        "go2/episode_length/upright_start",
        "go2/tracking_error_x",
        "go2/balance_assist",  # stage 1's curriculum (the tiny run does not reach stage 2's command curriculum)
        "train/env_stage",
        "train/cv_median",
        "train/actor_grad_norm",
    } <= dppo_tags
    ppo_tags = _scalar_tags(trained / "tb" / "Go2Biped-v0" / "PPO_1")
    assert "go2/reward/support_polygon" in ppo_tags and "train/alpha" not in ppo_tags


@pytest.mark.slow
def test_continuing_a_run_resumes_it(trained: Path, tmp_path: Path) -> None:
    from sb3_dppo import DPPO

    first = trained / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0.zip"
    run(
        "train.py",
        "--algo",
        "dppo",
        "--env",
        "Go2Biped-v0",
        "--conf-file",
        str(ROOT / "zoo_hyperparams/dppo_adaptive.yml"),
        "-i",
        str(first),
        "-f",
        str(tmp_path),
        *TINY[:2],
        "--eval-freq",
        "-1",
        "--save-freq",
        "96",
        "--tensorboard-log",
        str(tmp_path / "tb"),
        *TINY[6:],
        cwd=ROOT,
    )
    before, after = DPPO.load(first), DPPO.load(tmp_path / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0.zip")
    assert after.num_timesteps == before.num_timesteps + 192  # the step count went on
    assert after._total_timesteps == before.num_timesteps + 192
    # checkpoints of a resumed run save and load (they once failed to pickle the TensorBoard writer)
    checkpoint = tmp_path / "dppo" / "Go2Biped-v0_1" / f"rl_model_{before.num_timesteps + 96}_steps.zip"
    assert DPPO.load(checkpoint).num_timesteps == before.num_timesteps + 96
    # with their observation statistics of that moment, which load_trained picks up
    stats = checkpoint.with_name(f"rl_model_vecnormalize_{before.num_timesteps + 96}_steps.pkl")
    final_stats = tmp_path / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0" / "vecnormalize.pkl"
    trained = load_trained(checkpoint)
    assert (
        stats.is_file()
        and trained.obs_normalization.obs_rms["policy"].count < pickle.loads(final_stats.read_bytes()).obs_rms["policy"].count
    )

    # continuing from that checkpoint starts from its statistics, not the run's final ones (rl_zoo3's choice)
    out = run(
        "train.py",
        "--algo",
        "dppo",
        "--env",
        "Go2Biped-v0",
        "--conf-file",
        str(ROOT / "zoo_hyperparams/dppo_adaptive.yml"),
        "-i",
        str(checkpoint),
        "-f",
        str(tmp_path / "again"),
        "-n",
        "96",
        "--eval-freq",
        "-1",
        *TINY[6:],
        cwd=ROOT,
    )
    assert "VecNormalize stats of the checkpoint" in out
    assert "constant so far, now normalized with variance 1: {'critic': [" in out  # e.g. the CoM shift, not drawn
    again = (
        pickle.loads((tmp_path / "again" / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0" / "vecnormalize.pkl").read_bytes())
        .obs_rms["policy"]
        .count
    )
    assert again == pytest.approx(trained.obs_normalization.obs_rms["policy"].count + 96, abs=8)


def test_evaluate_writes_paper_tables(trained: Path, tmp_path: Path, run_main) -> None:
    out = run_main(
        "evaluate",
        "--model",
        f"DPPO_adaptive={trained / 'dppo' / 'Go2Biped-v0_1'}",
        "--model",
        f"PPO={trained / 'ppo' / 'Go2Biped-v0_1'}",
        "--n-envs",
        "2",
        "--n-steps",
        "20",
        "--out",
        str(tmp_path),
    )
    tables = (tmp_path / "tables.md").read_text()
    assert "| Method | Success Rate ↑ | x_RMSE ↓ | y_RMSE ↓ |" in tables and "| PPO |" in tables
    assert "evaluated PPO = " in out and "\r" not in out  # a log gets lines, not a redrawn progress bar
    assert "1 m/s Success" in tables and "Success Rate Drop" in tables
    assert "| PPO (paper) | 0.962 ± 0.001 | 0.149 ± 0.000 | 0.077 ± 0.000 |" in tables
    assert "| PPO (paper) | 0.029 ± 0.003 | 89.77% | 0.300 ± 0.001 | 0.118 ± 0.004 |" in tables
    assert tables in out
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert rows[0].startswith("method,model,protocol,seed,randomization,force,target_vx,success_rate,x_rmse,y_rmse,")
    assert "survival_rate" in rows[0] and "x_rmse_upright" in rows[0] and "success_low" in rows[0]
    # 2 methods x randomization on and off x (9 velocities, the forearm test, the pushes and the official model's walk)
    assert len(rows) == 1 + 2 * 2 * (11 + int(official_model_available()))
    assert "randomization on (the headline)" in tables and "randomization off" in tables
    assert "| Method | turning: yaw-rate error at ±0.5 rad/s ↓ |" in tables and "with the training pushes" in tables
    headings = json.loads((tmp_path / "headings.json").read_text())
    assert sorted({row["check"] for row in headings}) == ["straight", "turn_left", "turn_right"] and len(headings) == 12
    assert (tmp_path / "fig5_tracking.png").stat().st_size > 10_000


@pytest.mark.parametrize("scenario", ["cart", "probe", "payload"])
def test_evaluate_scenario(trained: Path, tmp_path: Path, scenario: str, run_main) -> None:
    model = f"DPPO_adaptive={trained / 'dppo' / 'Go2Biped-v0_1'}"
    arguments = ["--scenario", scenario, "--model", model, "--n-episodes", "2", "--n-steps", "20", "--out", str(tmp_path)]
    out = run_main("evaluate", *arguments)
    table = (tmp_path / f"scenario_{scenario}.md").read_text()
    assert "| DPPO_adaptive |" in table and "success_rate" in table and table in out
    assert "(paper)" not in table  # the paper gives no figures for the scenarios
    if scenario == "cart":
        assert "mean_cart_displacement" in table


def test_plots_write_pngs(trained: Path, tmp_path: Path, run_main) -> None:
    curves, fig7 = tmp_path / "curves.png", tmp_path / "fig7.png"
    run_main(
        "plot_learning_curves",
        "--runs",
        f"DPPO={trained / 'tb' / 'Go2Biped-v0' / 'DPPO_*'}",
        "--runs",
        f"PPO={trained / 'tb' / 'Go2Biped-v0' / 'PPO_1'}",
        "--out",
        str(curves),
    )
    run_main(
        "plot_uncertainty",
        "--model",
        str(trained / "dppo" / "Go2Biped-v0_1"),
        "--forces",
        "20",
        "100",
        "--settle-s",
        "0",
        "--n-envs",
        "2",
        "--out",
        str(fig7),
    )
    assert curves.stat().st_size > 10_000 and fig7.stat().st_size > 10_000
    assist = tmp_path / "assist.png"  # other scalars: the stage-1 curriculum's assist, one panel
    run_main("plot_learning_curves", "--runs", f"DPPO={trained / 'tb' / 'Go2Biped-v0' / 'DPPO_*'}", "--out",
             str(assist), "--tags", "go2/balance_assist")  # fmt: skip
    assert assist.stat().st_size > 10_000
    # header + (2 pushes + 1) periods of 2 s at 50 Hz
    assert len((tmp_path / "fig7.csv").read_text().splitlines()) == 1 + 300


def test_learning_curves_end_at_max_steps(tmp_path: Path, script_module) -> None:
    from torch.utils.tensorboard import SummaryWriter

    plot = script_module("plot_learning_curves")
    with SummaryWriter(str(tmp_path)) as writer:
        for step in (1_000, 2_000, 3_000):
            writer.add_scalar("go2/balance_assist", step / 10, step)
            writer.add_scalar("train/std", 0.1, step * 2)
    tags = ["go2/balance_assist", "train/std", "train/alpha"]
    curves = plot.read_scalars(str(tmp_path), tags)  # one read of the folder, every tag that is there
    assert sorted(curves) == ["go2/balance_assist", "train/std"]
    steps, values = curves["go2/balance_assist"]
    assert steps.tolist() == [1_000, 2_000, 3_000] and values.tolist() == [100, 200, 300]
    assert curves["train/std"][0].tolist() == [2_000, 4_000, 6_000]
    curves = plot.read_scalars(str(tmp_path), tags, max_steps=2_500)
    assert curves["go2/balance_assist"][0].tolist() == [1_000, 2_000] and curves["train/std"][0].tolist() == [2_000]
    assert curves["go2/balance_assist"][1].tolist() == [100, 200]
    assert plot.read_scalars(str(tmp_path), tags, max_steps=500) == {}


def test_learning_curves_join_a_seed_and_end_with_it(tmp_path: Path, script_module) -> None:
    from torch.utils.tensorboard import SummaryWriter

    plot = script_module("plot_learning_curves")
    folders = {"stage12": {1: 10.0, 2: 20.0, 3: 30.0}, "stage3": {3: 33.0, 4: 40.0}, "short": {1: 0.0, 2: 2.0}}
    for name, points in folders.items():
        with SummaryWriter(str(tmp_path / name)) as writer:
            for step, value in points.items():
                writer.add_scalar("r", value, step)
    # a seed branched at step 3: the branch replaces the earlier folder's scalars from its first step on
    joined = f"{tmp_path / 'stage12'}+{tmp_path / 'stage3'}"
    steps, values = plot.read_scalars(joined, ["r"])["r"]
    assert steps.tolist() == [1, 2, 3, 4] and values.tolist() == [10.0, 20.0, 33.0, 40.0]
    assert plot.expand(f"{joined},{tmp_path / 'short'}") == [joined, str(tmp_path / "short")]
    with pytest.raises(SystemExit, match="no TensorBoard run folder or scalar log 'nowhere'"):
        plot.expand(f"{tmp_path / 'stage12'}+nowhere")
    # a seed that ends at step 2 is in the mean up to there, and the mean goes on over the others, not its last value
    seeds = [plot.read_scalars(joined, ["r"])["r"], plot.read_scalars(str(tmp_path / "short"), ["r"])["r"]]
    steps, mean, stderr, counts = plot.mean_and_stderr(seeds)
    assert steps.tolist() == [1, 2, 3, 4] and counts.tolist() == [2, 2, 1, 1]
    np.testing.assert_allclose(mean, [5.0, 11.0, 33.0, 40.0])
    np.testing.assert_allclose(stderr, [5.0, 9.0, 0.0, 0.0])  # std (ddof 1) / sqrt(2) of (10, 0) and (20, 2)
    # smoothed over the last 2 steps: each point with the one before it, if that is within the window
    np.testing.assert_allclose(plot.trailing_mean(steps, np.array([10.0, 20.0, 33.0, 40.0]), 2.0), [10.0, 15.0, 26.5, 36.5])
    np.testing.assert_allclose(plot.trailing_mean(np.array([1, 5]), np.array([1.0, 3.0]), 2.0), [1.0, 3.0])


def test_learning_curves_keep_a_method_colour_across_panels(tmp_path: Path, script_module) -> None:
    import matplotlib.pyplot as plt
    from torch.utils.tensorboard import SummaryWriter

    plot = script_module("plot_learning_curves")
    for name, tags in {"stuck": ["r"], "stands": ["r", "four_legged"]}.items():  # the stuck seed never logs the second
        with SummaryWriter(str(tmp_path / name)) as writer:
            for step in (1, 2):
                for tag in tags:
                    writer.add_scalar(tag, float(step), step)
    plot.main(["--runs", f"A={tmp_path / 'stuck'}", "--runs", f"B={tmp_path / 'stands'}", "--tags", "r", "four_legged",
               "--out", str(tmp_path / "curves.png")])  # fmt: skip
    both, only_b = plt.gcf().axes
    assert [line.get_color() for line in both.get_lines()] == ["C0", "C1"]
    assert [line.get_color() for line in only_b.get_lines()] == ["C1"]  # B's colour, not the first free one
    plt.close("all")


@pytest.mark.parametrize(
    "script, args, message",
    [
        ("evaluate", ("--model", "DPPO_adaptive="), "--model 'DPPO_adaptive=': expected METHOD=PATH"),
        ("plot_learning_curves", ("--runs", "logs/tb/x"), "--runs 'logs/tb/x': expected METHOD=DIR"),
    ],
)
def test_a_method_without_runs_is_named(
    script: str, args: tuple[str, ...], message: str, tmp_path: Path, script_module
) -> None:
    with pytest.raises(SystemExit) as exited:
        script_module(script).main([*args, "--out", str(tmp_path / "out")])
    assert message in str(exited.value.code)  # SystemExit(message): Python prints it and exits with 1
    assert not (tmp_path / "out").exists()  # nothing written before the error


def test_stance_report(trained: Path, run_main) -> None:
    out = run_main("stance_report", "--model", str(trained / "dppo" / "Go2Biped-v0_1"), "--n-envs", "2", "--seconds", "2.5")
    assert "episodes of 2.5 s at vx = 0.5 m/s" in out and "per upright step" in out and "x RMSE" in out
    upright = run_main(
        "stance_report",
        "--model",
        str(trained / "dppo" / "Go2Biped-v0_1"),
        "--n-envs",
        "2",
        "--seconds",
        "2.5",
        "--upright-start",
    )
    # the baseline a balancing policy must beat: the stance held open-loop tips over in about a second
    # (a zero action, the four-legged pose's targets, collapses in about 0.2 s)
    held = re.search(
        r"holding the balanced stance without feedback, from the same starts: survived 0.00, crashed after ([0-9.]+) s",
        upright,
    )
    assert held and 0.6 <= float(held.group(1)) <= 1.5, upright


@pytest.mark.slow
def test_record_video_writes_mp4(trained: Path, tmp_path: Path) -> None:
    video = tmp_path / "go2.mp4"
    out = run(
        "record_video.py",
        "--model",
        str(trained / "dppo" / "Go2Biped-v0_1"),
        "--segment",
        "0.5,0,0,0.2",
        "--segment",
        "0,0,0.8,0.2",
        "--width",
        "160",
        "--height",
        "120",
        "--out",
        str(video),
        cwd=ROOT,
    )
    assert "20 frames, 2 segments" in out and video.stat().st_size > 1000


def test_command_curriculum_ramps_from_start_scale_to_full() -> None:
    from stable_baselines3 import PPO

    from go2_biped_env.vec_env import make_go2_vec_env

    curriculum_cls = CommandCurriculum
    curriculum = curriculum_cls(start_scale=0.25, ramp_fraction=0.5)
    scales = [curriculum.value(t, 1000) for t in (0, 250, 500, 900)]
    assert scales == pytest.approx([0.25, 0.625, 1.0, 1.0])
    # in training, the envs get the scale of the last rollout start: t = 16 of 32 steps (2 envs x 8 per rollout)
    for total, expected in ((None, 0.625), (64, 0.4375)):  # T: the run's, or a given one (a resumed run's)
        env = make_go2_vec_env(2, seed=0)
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]))
        model.learn(32, callback=curriculum_cls(start_scale=0.25, ramp_fraction=1.0, total_timesteps=total))
        assert env.task.command_velocity_scale == pytest.approx([expected] * 2)
    for bad in (dict(ramp_fraction=0), dict(start_scale=1.5), dict(total_timesteps=0)):
        with pytest.raises(ValueError, match=f"{next(iter(bad.values()))!r}"):
            curriculum_cls(**bad)


def test_randomization_curriculum_widens_the_ranges_from_the_nominal_model() -> None:
    from stable_baselines3 import PPO

    from go2_biped_env.vec_env import make_go2_vec_env

    # every range fixed, so that each draw shows the scale: mass +2 kg, Kp x1.2, friction 0.3 (the nominal: 0.8)
    ranges = dict(added_base_mass=(2.0, 2.0), kp_factor=(1.2, 1.2), friction=(0.3, 0.3), gravity_offset=(0.5, 0.5))
    assert RandomizationCurriculum(start_scale=0.0, ramp_fraction=0.5).value(125, 1000) == pytest.approx(0.25)
    # a branched run's ramp starts at its first step: 0.25 until 20 M, all of it from 22 M
    branched = RandomizationCurriculum(start_scale=0.25, ramp_fraction=0.5, total_timesteps=44_000_000, ramp_start=20_000_000)
    steps = (0, 20_000_000, 21_000_000, 22_000_000, 30_000_000)
    assert [branched.value(t, 44_000_000) for t in steps] == pytest.approx([0.25, 0.25, 0.625, 1.0, 1.0])
    with pytest.raises(ValueError, match="ramp_start=500"):
        RandomizationCurriculum(ramp_fraction=0.5, total_timesteps=1000, ramp_start=500)
    with pytest.raises(ValueError, match="ramp_start=600 is not before the ramp's end, step 500"):
        RandomizationCurriculum(ramp_fraction=0.5, ramp_start=600).value(0, 1000)
    env = make_go2_vec_env(2, seed=0, randomization=ranges)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]))
    model.learn(32, callback=RandomizationCurriculum(start_scale=0.0, ramp_fraction=1.0))  # 0.5 at the last rollout
    assert env.task.randomization_scale == pytest.approx([0.5, 0.5])
    env.task.reset(0)
    domain = env.task.domain[0]
    assert (domain.added_base_mass, domain.kp_factor, domain.friction) == pytest.approx((1.0, 1.1, 0.55))
    assert domain.gravity_offset == pytest.approx((0.25,) * 3)
    env.env_method("set_randomization_scale", 0.0)
    env.configure(upright_start_fraction=1.0)  # a stage switch keeps the hook's value
    env.task.reset(1)
    assert env.task.randomization_scale[1] == 0.0 and env.task.domain[1].added_base_mass == 0.0
    with pytest.raises(ValueError, match=r"randomization scale=1\.5 must be in"):
        RandomizationCurriculum(start_scale=1.5)
    # a curriculum of some ranges only: the gravity offset narrowed, every other range at its full width
    some = make_go2_vec_env(1, seed=0, randomization={**ranges, "curriculum_ranges": ["gravity_offset"]})
    some.env_method("set_randomization_scale", 0.5)
    some.task.reset(0)
    domain = some.task.domain[0]
    assert (domain.added_base_mass, domain.kp_factor, domain.friction) == pytest.approx((2.0, 1.2, 0.3))
    assert domain.gravity_offset == pytest.approx((0.25,) * 3)
    assert set(RANDOMIZED_RANGES) == {*NO_CHANGE, "friction"}  # every range has its value of no change
    with pytest.raises(ValueError, match=r"curriculum_ranges=\('gravity',\) must name some of .*unknown: \['gravity'\]"):
        make_go2_vec_env(1, seed=0, randomization={"curriculum_ranges": ["gravity"]})


def test_balance_assist_curriculum_follows_the_crash_rate_of_upright_starts(tmp_path: Path) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    from go2_biped_env.vec_env import make_go2_vec_env

    env = make_go2_vec_env(2, seed=0, upright_start_fraction=1.0)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    model.set_logger(configure(None, []))
    curriculum = BalanceAssistCurriculum(start_stiffness=12.0, target_episode_s=5.0, factor=1.1, min_stiffness=10.0)
    curriculum.init_callback(model)
    curriculum.on_training_start({}, {})
    assert env.task.balance_assist == pytest.approx([12.0, 12.0])

    def rollout(steps: int, crashes: int, four_legged_crashes: int = 0) -> None:
        curriculum.on_rollout_start()
        ended = [{"upright_start": True, "termination": "flipped"}] * crashes
        ended += [{"upright_start": False, "termination": "flipped"}] * four_legged_crashes
        going = [{"upright_start": True, "termination": None}] * (steps - crashes)
        for info in ended + going:
            curriculum.update_locals({"infos": [info], "dones": [info["termination"] is not None]})
            curriculum.on_step()
        curriculum.on_rollout_end()

    rollout(steps=500, crashes=1, four_legged_crashes=50)  # 10 s per crash, the four-legged starts not counted
    logged = model.logger.name_to_value
    assert logged["go2/upright_start_crash_interval_s"] == pytest.approx(10.0)
    assert curriculum.stiffness == pytest.approx(12.0 / 1.1) and logged["go2/balance_assist"] == pytest.approx(12.0 / 1.1)
    assert env.task.balance_assist == pytest.approx([12.0 / 1.1] * 2)
    rollout(steps=500, crashes=3)  # 3.3 s per crash: the spring stiffens again, up to its start
    assert curriculum.stiffness == pytest.approx(12.0)
    rollout(steps=500, crashes=3)
    assert curriculum.stiffness == pytest.approx(12.0)
    rollout(steps=250, crashes=0)
    rollout(steps=250, crashes=0)  # 12 / 1.1^2 < 10: the envs get none
    assert curriculum.stiffness == pytest.approx(12.0 / 1.21) and curriculum.applied_stiffness == 0.0
    assert env.task.balance_assist == pytest.approx([0.0, 0.0])
    assert model.balance_assist_stiffness == curriculum.stiffness  # saved with the model
    # in training: a policy that falls within a second keeps the spring near its start, and the envs get it
    in_training = BalanceAssistCurriculum(start_stiffness=800.0, resume=False)
    model.learn(48, callback=in_training)
    assert in_training.stiffness in (pytest.approx(800.0), pytest.approx(800.0 / 1.02))
    assert env.task.balance_assist == pytest.approx([in_training.stiffness] * 2)
    # the tracked stiffness is saved with the model: a resumed run continues from it, unless told to restart
    model.balance_assist_stiffness = 200.0
    model.save(tmp_path / "model")
    resumed = PPO.load(tmp_path / "model", env=env)
    resumed.set_logger(configure(None, []))
    assert resumed.balance_assist_stiffness == 200.0
    for resume, start in ((True, 200.0), (False, 800.0)):  # one rollout: one step of the rule from the start
        resumed.balance_assist_stiffness = 200.0
        resumed.learn(16, callback=BalanceAssistCurriculum(start_stiffness=800.0, resume=resume), reset_num_timesteps=False)
        assert resumed.balance_assist_stiffness in (pytest.approx(min(800.0, start * 1.02)), pytest.approx(start / 1.02))
    for bad in (dict(start_stiffness=0.0), dict(target_episode_s=-1.0), dict(factor=1.0), dict(min_stiffness=2000.0)):
        with pytest.raises(ValueError, match=f"{next(iter(bad.values()))!r}"):
            BalanceAssistCurriculum(**bad)


def test_the_milestone_is_checked_in_the_stage_settings_and_can_end_training() -> None:
    from stable_baselines3 import PPO

    from go2_biped_env.evaluation import evaluation_env_kwargs, hold_count
    from go2_biped_env.vec_env import make_go2_vec_env

    def still(obs: np.ndarray) -> np.ndarray:
        return np.zeros((len(obs), 12), np.float32)

    upright = evaluation_env_kwargs({"task_version": 3}, upright_start_fraction=1.0, command=(0.0, 0.0, 0.0))
    # from the upright stance, zero actions stand for a tenth of a second and are down within three
    assert hold_count(still, make_go2_vec_env, 4, 5, 0, **upright) == 4
    assert hold_count(still, make_go2_vec_env, 4, 150, 0, **upright) == 0
    env = make_go2_vec_env(2, seed=0, task_version=3)
    env.configure(upright_start_fraction=1.0)  # the check reads the env's current (stage) settings
    assert env.env_kwargs == {"task_version": 3, "upright_start_fraction": 1.0}
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    quick = HoldMilestone(check_every=16, n_episodes=3, seconds=0.1, target=3, stop_when_reached=True)
    model.learn(160, callback=quick)
    assert model.milestone_reached["steps"] == 16 and model.milestone_reached["held"] == 3
    assert model.num_timesteps == 16 + 2  # it stopped at the first step (of 2 envs) after the check that reached it
    never = HoldMilestone(check_every=16, n_episodes=2, seconds=3.0, target=1, stop_when_reached=True)
    fresh = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    fresh.learn(48, callback=never)
    assert fresh.num_timesteps == 48 and getattr(fresh, "milestone_reached", None) is None

    # a run that never holds gives up at the first check from give_up_steps on, and a resumed one ends at once
    lottery_loser = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    lottery_loser.training_wall_s = 36_000.0  # as a model resumed after 10 h of training loads it
    lottery_loser.learn(160, callback=HoldMilestone(check_every=16, n_episodes=2, seconds=3.0, give_up_steps=32, target=2))
    assert lottery_loser.num_timesteps == 32 + 2
    gave_up = lottery_loser.gave_up
    assert (gave_up["steps"], gave_up["best_held"]) == (32, 0) and "no check held 1 of 2 episodes for 3 s" in gave_up["reason"]
    assert 36_000.0 < gave_up["wall_s"] < 36_600.0  # the run's wall time, not this process's
    lottery_loser.learn(160, callback=HoldMilestone(give_up_steps=500_000), reset_num_timesteps=False)
    assert lottery_loser.num_timesteps == 34 + 2
    # one whose envs get no balance assist is late, not stuck: it goes on to the later deadline; with the assist on,
    # the first deadline holds
    late, stuck = (
        PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0) for _ in range(2)
    )

    def deadlines() -> HoldMilestone:
        return HoldMilestone(
            check_every=16, n_episodes=2, seconds=3.0, target=2, give_up_steps=32, give_up_steps_unassisted=64
        )

    late.learn(160, callback=deadlines())
    assert late.num_timesteps == 64 + 2 and late.gave_up["steps"] == 64 and "assist off" in late.gave_up["reason"]
    env.env_method("set_balance_assist", 300.0)
    stuck.learn(160, callback=deadlines())
    assert stuck.num_timesteps == 32 + 2 and "by 32 steps (best 0; balance assist on)" in stuck.gave_up["reason"]
    env.env_method("set_balance_assist", 0.0)
    # one that held once does not, though it holds fewer later (here: a check of 3 episodes, held by 3 until 0.1 s)
    held_once = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    held_once.milestone_best_held = 3
    checks = HoldMilestone(check_every=16, n_episodes=3, seconds=3.0, target=3, give_up_steps=16, give_up_below=3)
    held_once.learn(64, callback=checks)
    assert held_once.num_timesteps == 64 and getattr(held_once, "gave_up", None) is None
    assert held_once.milestone_best_held == 3

    # the check draws none of training's random numbers: the same seed trains the same weights without it
    def trained(callback: HoldMilestone | None) -> PPO:  # built and trained in turn: the seed sets torch's global RNG
        env = make_go2_vec_env(2, seed=0, task_version=3, upright_start_fraction=1.0)
        ppo = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
        return ppo.learn(48, callback=callback)

    unchecked, checked = trained(None), trained(HoldMilestone(check_every=16, n_episodes=2, seconds=0.1, target=2))
    assert checked.milestone_reached["steps"] == 16
    for name, weight in unchecked.policy.state_dict().items():
        np.testing.assert_array_equal(checked.policy.state_dict()[name].numpy(), weight.numpy(), err_msg=name)
    with pytest.raises(ValueError, match="target=5"):
        HoldMilestone(n_episodes=4, target=5)
    with pytest.raises(ValueError, match="give_up_steps=10"):
        HoldMilestone(check_every=16, give_up_steps=10)
    with pytest.raises(ValueError, match="give_up_below=0"):
        HoldMilestone(give_up_below=0)
    with pytest.raises(ValueError, match="give_up_steps_unassisted=16 must be None or >= give_up_steps=32"):
        HoldMilestone(check_every=16, give_up_steps=32, give_up_steps_unassisted=16)


def test_zoo_registration_and_optuna_sampler() -> None:
    import optuna
    import rl_zoo3.hyperparams_opt
    import rl_zoo3.utils

    from sb3_dppo import DPPO, PPO, zoo

    zoo.register_algorithms()
    assert rl_zoo3.utils.ALGOS["dppo"] is DPPO and rl_zoo3.utils.ALGOS["ppo"] is PPO
    sampler = rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["dppo"]
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    params = sampler(trial, 1, 2, {})
    assert params["batch_size"] <= params["n_steps"] * 2  # fits the rollout of 2 envs
    model = DPPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), **params)
    assert model.n_quantiles == params["n_quantiles"] and model.alpha == params["alpha"]


def test_runs_recorded_before_task_versions_evaluate_as_version_1(trained: Path, tmp_path: Path) -> None:
    seen = []

    def fake_create_test_env(env_id, n_envs=1, hyperparams=None, env_kwargs=None):
        seen.append((env_id, env_kwargs))

    create = with_recorded_env_kwargs(fake_create_test_env)
    create("Go2Biped-v0", env_kwargs={"privileged_obs": True})
    create("Go2BipedCart-v0", env_kwargs={"task_version": 2})
    create("CartPole-v1")
    # the run's config.yml settings (which rl_zoo3's record_video leaves out), under the given ones
    recorded = {"env_kwargs": {"task_version": 2, "privileged_obs": True, "render_mode": "human"}}
    create("Go2Biped-v0", hyperparams=recorded, env_kwargs={"render_mode": "rgb_array"})
    assert seen == [
        ("Go2Biped-v0", {"task_version": 1, "privileged_obs": True}),
        ("Go2BipedCart-v0", {"task_version": 2}),
        ("CartPole-v1", None),
        ("Go2Biped-v0", {"task_version": 2, "privileged_obs": True, "render_mode": "rgb_array"}),
    ]
    # a run records its version (the YAMLs set it); one without it is version 1
    run_dir = trained / "dppo" / "Go2Biped-v0_1"
    assert load_trained(run_dir).env_kwargs["task_version"] == 3
    assert trained_env_kwargs(load_trained(run_dir).env_kwargs)["task_version"] == 3
    config = yaml.unsafe_load((run_dir / "Go2Biped-v0" / "config.yml").read_text())
    config["env_kwargs"] = {k: v for k, v in config["env_kwargs"].items() if k != "task_version"}
    old = tmp_path / "old_run"
    (old / "Go2Biped-v0").mkdir(parents=True)
    (old / "Go2Biped-v0" / "config.yml").write_text(yaml.dump(config))
    for suffix in (".zip", ".safetensors", ".json"):
        (old / f"Go2Biped-v0{suffix}").write_bytes((run_dir / f"Go2Biped-v0{suffix}").read_bytes())
    assert "task_version" not in load_trained(old).env_kwargs
    assert trained_env_kwargs(load_trained(old).env_kwargs)["task_version"] == 1


def test_old_callback_names_map_to_the_moved_callbacks() -> None:
    assert {name: get_class_by_name(path) for name, path in LEGACY_CALLBACKS.items()} == {
        "go2_zoo.Go2TrainingCallback": Go2TrainingCallback,
        "go2_zoo.CommandCurriculum": CommandCurriculum,
    }
    # every form of rl_zoo3's callback hyperparameter; other names stay as they are
    assert upgrade_callbacks("go2_zoo.Go2TrainingCallback") == "go2_biped_env.sb3.Go2TrainingCallback"
    assert upgrade_callbacks(None) is None
    assert upgrade_callbacks(
        [
            {"sb3_dppo.RiskAdaptiveCallback": {"alpha_T": -0.2}},
            "go2_zoo.Go2TrainingCallback",
            {"go2_zoo.CommandCurriculum": {"start_scale": 0.25}},
        ]
    ) == [
        {"sb3_dppo.RiskAdaptiveCallback": {"alpha_T": -0.2}},
        "go2_biped_env.sb3.Go2TrainingCallback",
        {"go2_biped_env.sb3.CommandCurriculum": {"start_scale": 0.25}},
    ]
    # the first shipped run recorded the old names
    shipped = yaml.unsafe_load((ROOT / "models" / "dppo_adaptive_v1" / "Go2Biped-v0" / "config.yml").read_text())
    assert "go2_zoo.Go2TrainingCallback" in shipped["callback"]
    assert "go2_biped_env.sb3.Go2TrainingCallback" in upgrade_callbacks(shipped["callback"])


@pytest.mark.slow
def test_a_run_recorded_with_the_old_callback_names_resumes(trained: Path, tmp_path: Path) -> None:
    """A run of a YAML that named ``go2_zoo.*`` (before the callbacks moved) continues with ``--resume``."""
    old_yaml = tmp_path / "dppo_adaptive_old.yml"
    config = yaml.safe_load((ROOT / "zoo_hyperparams" / "dppo_adaptive.yml").read_text())
    callbacks = [c for c in config["Go2Biped-v0"]["callback"] if not (isinstance(c, dict) and "sb3_dppo.EnvStages" in c)]
    # such a YAML had its curricula at the top level, as today's stages hold them
    callbacks.append({"go2_biped_env.sb3.CommandCurriculum": {"start_scale": 0.25, "ramp_fraction": 0.5}})
    config["Go2Biped-v0"]["callback"] = callbacks
    old_yaml.write_text(yaml.dump(config).replace("go2_biped_env.sb3.", "go2_zoo."))
    run_dir = tmp_path / "dppo" / "Go2Biped-v0_1"
    shutil.copytree(trained / "dppo" / "Go2Biped-v0_1", run_dir)
    params = run_dir / "Go2Biped-v0"
    args = yaml.unsafe_load((params / "args.yml").read_text())
    args["conf_file"], args["log_folder"], args["tensorboard_log"] = str(old_yaml), str(tmp_path), str(tmp_path / "tb")
    (params / "args.yml").write_text(yaml.dump(args))
    record = json.loads((params / "run.json").read_text())
    (params / "run.json").write_text(
        json.dumps({"total_timesteps": record["total_timesteps"] + 96, "tensorboard": str(tmp_path / "tb" / "DPPO_1")})
    )
    resumed_from = newest_saved_model(run_dir, "Go2Biped-v0", with_vecnormalize=True).steps
    out = run("train.py", "--resume", str(run_dir), "--eval-freq", "-1", cwd=ROOT)
    assert "go2_zoo.CommandCurriculum" in out  # rl_zoo3 read the old names from the YAML
    # the run goes on under another recipe than config.yml's, and its folder says so
    (resumed_config,) = params.glob("config_from_*_steps.yml")
    assert resumed_config.name == f"config_from_{resumed_from}_steps.yml"
    staged = [
        ["sb3_dppo.EnvStages" in str(c) for c in read_yaml(path)["callback"]]
        for path in (resumed_config, params / "config.yml")
    ]
    assert not any(staged[0]) and any(staged[1])  # this resume's callbacks (no stages), and the first run's
    assert f"differ from config.yml in callback: {resumed_config.name}" in (params / "command.txt").read_text()
    trained_after = load_trained(run_dir)
    assert trained_after.model.num_timesteps == record["total_timesteps"] + 96
    # it evaluates under the recipe it trained with last: no stages, so the YAML's upright_start_fraction (stage 1
    # of config.yml's would have set 1.0)
    assert trained_after.env_kwargs["upright_start_fraction"] == 0.5
    # resumed again with that same YAML: it differs from config.yml still, but not from the latest record
    (params / "run.json").write_text(
        json.dumps({**json.loads((params / "run.json").read_text()), "total_timesteps": record["total_timesteps"] + 192})
    )
    run("train.py", "--resume", str(run_dir), "--eval-freq", "-1", cwd=ROOT)
    assert list(params.glob("config_from_*_steps.yml")) == [resumed_config]
    assert "differ" not in (params / "command.txt").read_text().split("scripts/train.py --resume")[-1]
    keep_run(run_dir, tmp_path / "kept")  # a kept copy carries that record too
    assert (tmp_path / "kept" / "Go2Biped-v0" / resumed_config.name).read_text() == resumed_config.read_text()
    assert "go2/command_velocity_scale" in _scalar_tags(tmp_path / "tb" / "DPPO_1")  # the curriculum ran


def test_plot_uncertainty_runs_at_the_run_control_rate(trained: Path, tmp_path: Path, run_main) -> None:
    run_dir = tmp_path / "slow_run"
    shutil.copytree(trained / "dppo" / "Go2Biped-v0_1", run_dir)
    config = yaml.unsafe_load((run_dir / "Go2Biped-v0" / "config.yml").read_text())
    config["env_kwargs"] = {**config["env_kwargs"], "n_substeps": 8}  # 25 Hz
    (run_dir / "Go2Biped-v0" / "config.yml").write_text(yaml.dump(config))
    run_main(
        "plot_uncertainty",
        "--model",
        str(run_dir),
        "--forces",
        "20",
        "100",
        "--settle-s",
        "0",
        "--n-envs",
        "1",
        "--out",
        str(tmp_path / "fig7.png"),
    )
    lines = (tmp_path / "fig7.csv").read_text().splitlines()
    assert len(lines) == 1 + 150  # (2 pushes + 1) periods of 2 s at 25 Hz
    assert float(lines[2].split(",")[0]) == pytest.approx(0.04)
