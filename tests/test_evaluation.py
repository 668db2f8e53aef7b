"""The evaluation metrics on synthetic trajectories with known success rates and RMSEs, and the evaluation presets."""

from __future__ import annotations

import configparser
import math
from pathlib import Path

import numpy as np
import pytest

from go2_biped_env import Go2BipedEnv
from go2_biped_env.evaluation import (
    PAPER_PROTOCOL,
    TrackingResult,
    evaluation_env_kwargs,
    heading_metrics,
    judged_env_kwargs,
    mean_std,
    paper_tables,
    run_heading,
    run_protocol,
    success_rate_drop,
    tracking_metrics,
    trained_env_kwargs,
    wilson_interval,
)
from go2_biped_env.vec_env import make_go2_vec_env


def test_all_survive_constant_error() -> None:
    errors = np.zeros((10, 4, 2))
    errors[..., 0], errors[..., 1] = 0.3, -0.1
    result = tracking_metrics(errors, np.zeros((10, 4), bool), target_vx=0.5)
    assert result.success_rate == 1.0
    assert result.x_rmse == pytest.approx(0.3) and result.y_rmse == pytest.approx(0.1)


def test_crash_counts_its_steps_up_to_the_crash_only() -> None:
    errors = np.zeros((4, 2, 2))
    errors[:, 0, 0] = 1.0  # env 0: error 1 at every step, crashes at step 1
    errors[2:, 0, 0] = 100.0  # after its crash (ignored)
    terminated = np.zeros((4, 2), bool)
    terminated[1, 0] = True
    terminated[3, 0] = True  # a second episode's crash does not count twice
    result = tracking_metrics(errors, terminated, target_vx=0.0)
    assert result.success_rate == 0.5
    # live steps: env 0 -> steps 0, 1 (error 1); env 1 -> 4 steps (error 0)
    assert result.x_rmse == pytest.approx(np.sqrt(2 / 6))
    assert result.y_rmse == 0.0


def test_bad_shapes_are_named() -> None:
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        tracking_metrics(np.zeros((3, 2)), np.zeros((3, 2), bool), 0.0)


def test_mean_std_over_seeds() -> None:
    rows = [TrackingResult(0.5, 1.0, 0.1, 0.05, 4, 10), TrackingResult(0.5, 0.5, 0.3, 0.05, 4, 10)]
    agg = mean_std(rows)
    # the sample std (ddof 1) of two runs is |a - b| / sqrt(2)
    assert agg["success_rate"] == pytest.approx((0.75, 0.5 / np.sqrt(2)))
    assert agg["x_rmse"] == pytest.approx((0.2, 0.2 / np.sqrt(2)))
    assert mean_std(rows[:1])["success_rate"] == (1.0, None)  # one run has no spread to show


def test_success_requires_standing_up_in_time_and_staying_on_the_hind_legs() -> None:
    """Five episodes of 200 steps (4 s), none terminated: only those that stand within 2 s and keep their front
    feet up from then on succeed; the paper's literal success (survival) counts all five."""
    n_steps, dt = 200, 0.02
    upright = np.zeros((n_steps, 5), bool)
    upright[20:, 0] = True  # stands at 0.42 s and stays up: success
    upright[99:, 1] = True  # stands at exactly 2.0 s: success
    upright[100:, 2] = True  # 2.02 s: too late
    # episode 3 never stands (a policy that stays on four legs)
    upright[10:, 4] = True  # stands, then a front foot comes down at 3 s
    front_feet = np.zeros((n_steps, 5), bool)
    front_feet[:10, :] = True  # on four legs before standing: allowed
    front_feet[150, 4] = True
    errors = np.zeros((n_steps, 5, 2))
    errors[:50, :, 0] = 1.0  # the first second tracks badly, the rest perfectly
    heights = np.where(upright, 0.5, 0.25)  # on four legs low, on the hind legs high
    heights[:, 4] += 0.1
    result = tracking_metrics(
        errors, np.zeros((n_steps, 5), bool), 0.0, upright, front_feet, control_dt=dt, base_height=heights
    )
    assert result.survival_rate == 1.0
    assert result.success_rate == pytest.approx(2 / 5)
    assert result.success_low < 0.4 < result.success_high
    assert result.stand_up_time_s == pytest.approx(np.median([0.42, 2.0, 2.02, 0.22]))
    assert result.upright_fraction == pytest.approx(np.mean([180, 101, 100, 0, 190]) / n_steps)
    assert result.x_rmse == pytest.approx(np.sqrt(50 / 200))
    # from the first upright step on: episode 0 has 30 bad steps of 180, 4 has 40 of 190, the others none
    assert result.x_rmse_upright == pytest.approx(np.sqrt(70 / (180 + 101 + 100 + 190)))
    # and so are the speed (the target 0 plus the x error) and the base height, never the four-legged steps
    assert result.forward_speed == pytest.approx(70 / (180 + 101 + 100 + 190))
    assert result.base_height == pytest.approx((0.5 * (180 + 101 + 100) + 0.6 * 190) / (180 + 101 + 100 + 190))
    assert result.x_rmse_low == result.x_rmse == result.x_rmse_high  # every episode alike: no spread to resample


def test_a_policy_that_stays_on_four_legs_scores_zero() -> None:
    """Zero actions keep the robot on four legs: nothing terminates, so the paper's literal success would be 1."""
    quiet = dict(randomization={"enabled": False}, perturbations={"push_force_max": 0}, init_joint_noise=0.0)
    result = run_protocol(lambda obs: np.zeros((len(obs), 12), np.float32), make_go2_vec_env, 0.0, 2, 120, **quiet)
    assert result.survival_rate == 1.0 and result.success_rate == 0.0 and result.upright_fraction == 0.0
    assert math.isnan(result.base_height) and math.isnan(result.forward_speed)  # it never stood
    # from upright starts it stands from the first step: the height of the loaded stance, which sinks back at rest
    upright = run_protocol(
        lambda obs: np.zeros((len(obs), 12), np.float32), make_go2_vec_env, 0.0, 2, 5,
        upright_start_fraction=1.0, upright_start_pose="loaded_stance", **quiet,
    )  # fmt: skip
    assert upright.upright_fraction == 1.0 and 0.45 < upright.base_height < 0.52 and upright.forward_speed < -0.1


def test_wilson_interval() -> None:
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    low, high = wilson_interval(50, 100)
    assert low == pytest.approx(0.4038, abs=1e-3) and high == pytest.approx(0.5962, abs=1e-3)


def test_the_judge_scores_every_model_in_the_same_env() -> None:
    narrowed = {
        "task_version": 3,
        "privileged_obs": True,
        "upright_start_fraction": 0.5,
        "init_joint_noise": 0.02,
        "randomization": {"gravity_offset": (0.0, 0.0), "added_base_mass": (-0.5, 0.5)},
        "perturbations": {"balance_assist": 300.0},
        "thigh_contact_terminates": "never",
    }
    full = {"task_version": 3, "privileged_obs": True, "reward_scales": {"gait": 5.0}}
    for randomized in (True, False):
        assert judged_env_kwargs(narrowed, randomized) == judged_env_kwargs(full, randomized)
    judged = judged_env_kwargs(narrowed, True)
    assert judged == {
        "privileged_obs": True,
        "task_version": 3,
        "perturbations": {"push_force_max": 0.0},
        "upright_start_fraction": 0.0,
    }
    assert judged_env_kwargs(narrowed, False)["randomization"] == {"enabled": False}
    assert Go2BipedEnv(**judged).settings.randomization.added_base_mass == (-1.0, 3.0)  # the task's ranges
    with pytest.raises(ValueError, match="task version 1, the protocol 'paper_v3' judges version 3"):
        judged_env_kwargs({"privileged_obs": True}, True)
    assert judged_env_kwargs({"privileged_obs": True}, True, allow_other_task=True)["task_version"] == 1
    with pytest.raises(ValueError, match=r"bare \.zip"):
        judged_env_kwargs({}, True)
    assert PAPER_PROTOCOL.episodes_per_velocity >= 1000


def test_success_rate_drop_is_the_papers() -> None:
    paper = paper_tables()
    # Table IV's drop is relative to Table III's success at 1 m/s: it reproduces three of the paper's four rows
    # (PPO's printed 89.77 % does not follow from its 0.029 and 0.929, which give 96.9 %)
    for method in ("DPPO_adaptive", "DPPO_averse", "DPPO_neutral"):
        forced, free = paper[method]["IV"][0][0], paper[method]["III"][0][0]
        assert success_rate_drop(forced, free) == pytest.approx(paper[method]["IV"][1], abs=0.02)
    assert success_rate_drop(0.5, 0.5) == 0.0
    assert success_rate_drop(0.3, 0.0) is None  # nothing to drop from: undefined, not nan or infinite


def test_protocol_on_the_env_with_a_still_policy() -> None:
    """Zero actions: the command does not change the motion v_t, so with errors v_t - target,
    RMSE(a)^2 + RMSE(-a)^2 = 2 RMSE(0)^2 + 2 a^2 exactly, and nothing crashes."""
    quiet = dict(randomization={"enabled": False}, perturbations={"push_force_max": 0}, init_joint_noise=0.0)
    results = {
        vx: run_protocol(
            lambda obs: np.zeros((len(obs), 12), np.float32), make_go2_vec_env, target_vx=vx, n_envs=3, n_steps=40, **quiet
        )
        for vx in (-0.5, 0.0, 0.5)
    }
    assert all(r.survival_rate == 1.0 and r.success_rate == 0.0 for r in results.values())  # alive, never stood
    assert results[0.5].x_rmse ** 2 + results[-0.5].x_rmse ** 2 == pytest.approx(2 * results[0.0].x_rmse ** 2 + 0.5)
    assert results[0.0].y_rmse < 0.01


def test_heading_metrics_on_trajectories_with_a_known_answer() -> None:
    """Three episodes of 100 steps, upright from step 10 on: one turns at 0.4 rad/s for a command of 0.5 through the
    heading's wrap at pi, one holds its heading with a yaw-rate error of +-0.2, one never stands up."""
    n_steps, dt = 100, 0.02
    upright = np.zeros((n_steps, 3), bool)
    upright[10:, :2] = True
    errors = np.zeros((n_steps, 3))
    errors[:, 0] = 0.4 - 0.5
    errors[:, 1] = np.where(np.arange(n_steps) % 2 == 0, 0.2, -0.2)
    errors[:, 2] = 9.0  # never upright: counts nowhere
    headings = np.zeros((n_steps, 3))
    headings[:, 0] = np.angle(np.exp(1j * (3.0 + 0.4 * dt * np.arange(n_steps))))  # wraps past pi
    result = heading_metrics(errors, headings, np.zeros((n_steps, 3), bool), upright, (0.0, 0.0, 0.5))
    assert result.survival_rate == 1.0 and result.n_envs == 3
    assert result.yaw_rate_error == pytest.approx((0.1 + 0.0) / 2)
    assert result.yaw_rate_rmse == pytest.approx(np.sqrt((0.01 + 0.04) / 2))
    turned = np.degrees(0.4 * dt * (n_steps - 1 - 10))
    assert result.heading_change_deg == pytest.approx((turned + 0.0) / 2)  # the median of two
    # a crash at step 50 ends the first episode's count there
    terminated = np.zeros((n_steps, 3), bool)
    terminated[50, 0] = True
    crashed = heading_metrics(errors, headings, terminated, upright, (0.0, 0.0, 0.5))
    assert crashed.survival_rate == pytest.approx(2 / 3)
    assert crashed.heading_change_deg == pytest.approx(np.degrees(0.4 * dt * 40) / 2)
    with pytest.raises(ValueError, match=r"every input must be \(T, N\)"):
        heading_metrics(errors[:, :2], headings, terminated, upright, (0.0, 0.0, 0.5))


def test_a_still_robot_turns_by_nothing() -> None:
    quiet = dict(randomization={"enabled": False}, perturbations={"push_force_max": 0}, init_joint_noise=0.0)
    result = run_heading(
        lambda obs: np.zeros((len(obs), 12), np.float32), make_go2_vec_env, (0.0, 0.0, 0.5), n_envs=2, n_steps=30, **quiet
    )
    assert result.survival_rate == 1.0 and np.isnan(result.yaw_rate_error)  # it never stood: nothing to score


def test_the_evaluation_env_preset() -> None:
    recorded = {
        "privileged_obs": True,
        "task_version": 2,
        "upright_start_fraction": 0.5,
        "perturbations": {"forearm_force": (0.0, 0.0, -5.0), "balance_assist": 500.0},  # a training aid, dropped
    }
    assert evaluation_env_kwargs(recorded) == {
        "privileged_obs": True,
        "task_version": 2,
        "upright_start_fraction": 0.0,
        "perturbations": {"push_force_max": 0.0},
    }
    assert evaluation_env_kwargs(recorded, upright_start_fraction=1.0)["upright_start_fraction"] == 1.0
    assert evaluation_env_kwargs({"privileged_obs": True})["task_version"] == 1  # recorded before versions existed
    assert trained_env_kwargs(None) == {"task_version": 1}
    # a run trained on the GPU backend through the zoo recorded it; its single envs (videos, deployment) take no backend
    gpu_run = trained_env_kwargs({**recorded, "backend": "warp", "device": "cuda:0", "n_threads": 16})
    assert gpu_run == {**recorded} and Go2BipedEnv(**gpu_run).settings.task_version == 2
    assert recorded["upright_start_fraction"] == 0.5  # the run's own settings are not touched


def test_paper_tables_are_package_data() -> None:
    tables = paper_tables()
    assert set(tables) == {"DPPO_adaptive", "DPPO_averse", "DPPO_neutral", "PPO"}
    assert [len(tables["PPO"][t]) for t in ("II", "III", "IV")] == [3, 6, 4]
    assert tables["DPPO_adaptive"]["II"][0] == (0.964, 0.0044) and tables["PPO"]["IV"][1] == 89.77
    setup = configparser.ConfigParser()
    setup.read(Path(__file__).resolve().parents[1] / "setup.cfg")  # shipped by a non-editable install too
    assert "paper_tables.json" in setup["options.package_data"]["go2_biped_env"]


def test_the_success_difference_interval_widens_with_the_spread_between_seeds() -> None:
    from go2_biped_env.evaluation import success_difference

    difference, low, high = success_difference([(30, 32)], [(1, 32)])
    assert difference == pytest.approx(29 / 32) and 0.75 < low < difference < high <= 1.0
    same, low, high = success_difference([(16, 32)], [(16, 32)])
    assert same == 0.0 and low < -0.15 and high > 0.15  # episodes alone: half a success rate is uncertain
    # the same pooled episodes, but one seed that always succeeds and one that never does: the seeds' spread counts
    difference, low, high = success_difference([(32, 32), (0, 32)], [(16, 32), (16, 32)])
    assert difference == 0.0 and low <= -0.45 and high >= 0.45
    with pytest.raises(ValueError, match=r"\(33, 32\)"):
        success_difference([(33, 32)], [(1, 32)])
    with pytest.raises(ValueError, match=r"runs \[\] must be"):
        success_difference([], [(1, 32)])


def test_the_trend_test_against_alpha_is_cochran_armitage_stratified_over_runs() -> None:
    from go2_biped_env.evaluation import trend_test

    rising = {0.0: (10, 100), 1.0: (20, 100), 2.0: (30, 100)}  # pooled rate 0.2, levels centred on 1
    z, p = trend_test([rising])
    assert z == pytest.approx(20 / math.sqrt(0.2 * 0.8 * 200)) and p == pytest.approx(4.07e-4, rel=0.01)
    assert trend_test([{-level: counts for level, counts in rising.items()}])[0] == pytest.approx(-z)
    assert trend_test([rising, rising])[0] == pytest.approx(z * math.sqrt(2))  # two like runs: the evidence adds
    flat, falling = {0.0: (20, 100), 1.0: (20, 100)}, {0.0: (30, 100), 1.0: (10, 100)}
    assert trend_test([flat])[0] == 0.0
    assert abs(trend_test([rising, falling])[0]) < z  # runs that disagree weaken the trend
    assert all(math.isnan(value) for value in trend_test([{0.0: (0, 50), 0.5: (0, 50)}]))  # no variation
    with pytest.raises(ValueError, match=r"\(51, 50\)"):
        trend_test([{0.0: (51, 50), 0.5: (0, 50)}])


def test_the_tables_name_every_run_that_gave_up(script_module) -> None:
    evaluate = script_module("evaluate")
    note = evaluate.gave_up_note(
        {"PPO": ["runs/a", "runs/b"], "DPPO_adaptive": ["runs/c"]}, {"runs/b": {"steps": 4_000_000, "reason": "stuck"}}
    )
    assert "- PPO = runs/b: gave up at 4,000,000 steps (stuck)" in note
    assert "runs/a" not in note and "runs/c" not in note
    assert evaluate.gave_up_note({"PPO": ["runs/a"]}, {}) == ""


def test_a_metric_taken_from_standing_averages_the_runs_that_stood_and_counts_them(script_module) -> None:
    """A run that never stood has no x_RMSE from standing (NaN): the cell is the mean of the runs that stood, with
    their count, where a plain mean over runs would print NaN for the whole method (session 27's comparison)."""
    evaluate = script_module("evaluate")

    def run(*x_rmse_upright: float) -> list[TrackingResult]:
        return [TrackingResult(0.0, 0.5, 0.2, 0.1, 8, 10, x_rmse_upright=value) for value in x_rmse_upright]

    stood_twice, stood_at_one_speed, never = run(0.1, 0.3), run(math.nan, 0.4), run(math.nan, math.nan)
    assert evaluate.cell([stood_twice, stood_at_one_speed, never], "x_rmse_upright").startswith("0.300 ± 0.141 [")
    assert evaluate.cell([stood_twice, stood_at_one_speed, never], "x_rmse_upright").endswith("] (2 of 3 runs)")
    assert evaluate.cell([stood_twice, never], "x_rmse_upright") == "0.200 (1 of 2 runs)"
    assert evaluate.cell([never, never], "x_rmse_upright") == "– (0 of 2 runs)"
    assert evaluate.cell([stood_twice, stood_at_one_speed], "x_rmse_upright").endswith("]")  # all stood: no count
    assert evaluate.cell([stood_twice, never], "success_rate").startswith("0.500 ± 0.000 [")


def test_a_comparison_reuses_only_the_records_of_the_same_model_and_options(script_module, monkeypatch, tmp_path) -> None:
    """``--reuse`` reads back a model's kept results only where the model and every option match; its tables are
    then the first call's, though a new evaluation would give other numbers here (each fake one differs)."""
    from stable_baselines3 import PPO

    from go2_biped_env.evaluation import HeadingResult
    from go2_biped_env.robot import official_model_available
    from sb3_dppo.run_folder import TrainedModel

    evaluate = script_module("evaluate")
    calls: list[float] = []

    def fake_protocol(act, make_env, vx, n_envs, n_steps, seed, progress, **kwargs) -> TrackingResult:
        calls.append(vx)
        return TrackingResult(vx, len(calls) / 1000, 0.1, 0.1, n_envs, n_steps, success_low=0.0, success_high=1.0)

    def fake_heading(act, make_env, command, n_envs, n_steps, seed, progress, **kwargs) -> HeadingResult:
        return HeadingResult(command, n_envs, n_steps, 1.0, len(calls) / 100, 0.2, 3.0)

    policies = {name: PPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[4]), seed=seed) for name, seed in
                (("runs/a", 0), ("runs/b", 1), ("runs/a_retrained", 2))}  # fmt: skip
    models = {"runs/a": "runs/a", "runs/b": "runs/b"}
    monkeypatch.setattr(evaluate, "run_protocol", fake_protocol)
    monkeypatch.setattr(evaluate, "run_heading", fake_heading)
    monkeypatch.setattr(evaluate, "plot_fig5", lambda *args: None)  # 1 s a call, and not what is tested
    task = {"task_version": 3}
    monkeypatch.setattr(evaluate, "load_trained", lambda path, **_: TrainedModel(policies[models[path]], task, None))
    out = tmp_path / "results"

    def compare(*options: str) -> tuple[int, str]:
        before = len(calls)
        evaluate.main(["--model", "PPO=runs/a", "--model", "DPPO_adaptive=runs/b", "--out", str(out), *options])
        return len(calls) - before, (out / "tables.md").read_text()

    per_model = compare("--n-envs", "2", "--n-steps", "4", "--randomization", "off")[0] // 2
    assert per_model == 11 + int(official_model_available())  # 9 velocities, the forearm force, the pushes, the official Go2
    first = (out / "tables.md").read_text()
    assert len(list((out / evaluate.RECORDS).glob("*.json"))) == 2
    assert compare("--n-envs", "2", "--n-steps", "4", "--randomization", "off", "--reuse") == (0, first)
    # not asked to reuse, or another option, or another model under the same path: evaluated again
    assert compare("--n-envs", "2", "--n-steps", "4", "--randomization", "off")[0] == 2 * per_model
    assert compare("--n-envs", "2", "--n-steps", "5", "--randomization", "off", "--reuse")[0] == 2 * per_model
    models["runs/a"] = "runs/a_retrained"
    evaluated, tables = compare("--n-envs", "2", "--n-steps", "4", "--randomization", "off", "--reuse")
    assert evaluated == per_model and tables != first
    # one record per model and options, each kept: a and b with 4 and 5 steps, a retrained with 4
    assert len(list((out / evaluate.RECORDS).glob("*.json"))) == 5
