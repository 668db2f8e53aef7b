"""Optuna through scripts/train.py: DPPO's search space (risk measures, the risk schedule) and a study shared by
two workers through a journal file."""

from __future__ import annotations

import collections
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml

from sb3_dppo.common.risk_measures import RISK_MEASURES, get_risk_measure
from sb3_dppo.zoo import (
    RISK_PARAMETER_RANGES,
    RISK_SCHEDULE_RANGES,
    SCHEDULED_ALPHA,
    convert_dppo_params,
    sample_dppo_params,
    sample_risk_schedule,
    schedules_alpha,
    with_risk_schedule,
)

ROOT = Path(__file__).resolve().parent.parent
ADAPTIVE = ROOT / "zoo_hyperparams" / "dppo_adaptive.yml"


def _callbacks(name: str) -> list:
    return yaml.safe_load((ROOT / "zoo_hyperparams" / f"{name}.yml").read_text())["Go2Biped-v0"]["callback"]


def test_the_sampler_draws_every_risk_measure_with_a_valid_parameter() -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    measures = collections.Counter()
    for _ in range(60):
        trial = study.ask()
        params = sample_dppo_params(trial, 12, 10_000, {})
        measures[params["risk_measure"]] += 1
        parameter = RISK_PARAMETER_RANGES[params["risk_measure"]]
        if parameter is None:
            assert params["alpha"] == 0.0
        else:
            assert parameter[1] <= params["alpha"] <= parameter[2]
        weights = get_risk_measure(params["risk_measure"]).weights(params["n_quantiles"], params["alpha"])
        assert abs(float(weights.sum()) - 1.0) < 1e-5 and bool((weights >= 0).all())  # a valid distortion
        assert convert_dppo_params(trial.params) == params  # --trial-id gives the trial's hyperparameters back
        study.tell(trial, 0.0)
    assert set(measures) == set(RISK_MEASURES)


def test_a_scheduled_alpha_samples_the_schedule_instead() -> None:
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    trial.set_user_attr(SCHEDULED_ALPHA, "sb3_dppo.RiskAdaptiveCallback")
    schedule = sample_risk_schedule(trial)
    params = sample_dppo_params(trial, 12, 4, {})
    assert "alpha" not in params and "risk_measure" not in params and "risk_measure" not in trial.params
    assert params["batch_size"] <= params["n_steps"] * 4
    assert all(low <= schedule[name] <= high for name, (low, high) in RISK_SCHEDULE_RANGES.items())
    # the schedule is the callback's, not the model's (and the batch, cut to the rollout here, is the drawn one)
    assert convert_dppo_params(trial.params) == {**params, "batch_size": trial.params["batch_size"]}
    adaptive = _callbacks("dppo_adaptive")
    assert schedules_alpha(adaptive) and not schedules_alpha(_callbacks("dppo_neutral")) and not schedules_alpha(None)
    updated = with_risk_schedule(adaptive, schedule)
    # the sampled schedule replaces alpha_0 and alpha_T; the YAML's other settings of the callback stay
    yaml_kwargs = adaptive[0]["sb3_dppo.RiskAdaptiveCallback"]
    assert updated[0] == {"sb3_dppo.RiskAdaptiveCallback": {**yaml_kwargs, **schedule}} and updated[1:] == adaptive[1:]
    assert with_risk_schedule("sb3_dppo.RiskAdaptiveCallback", {"alpha_T": -0.1}) == [
        {"sb3_dppo.RiskAdaptiveCallback": {"alpha_T": -0.1}}
    ]


def _train(*args: str, cwd: Path) -> subprocess.Popen:
    """scripts/train.py of DPPO_adaptive with 4 envs and small nets."""
    command = [sys.executable, str(ROOT / "scripts" / "train.py"), "--algo", "dppo", "--env", "Go2Biped-v0"]
    command += ["--conf-file", str(ADAPTIVE), "--num-threads", "1", *args]
    return subprocess.Popen(
        [*command, "-params", "n_envs:4", "policy_kwargs:dict(net_arch=[32])"],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _finish(process: subprocess.Popen) -> str:
    out, _ = process.communicate(timeout=600)
    assert process.returncode == 0, out[-3000:]
    return out


@pytest.mark.slow
def test_two_workers_share_one_journal_file_study(tmp_path: Path) -> None:
    storage = tmp_path / "optuna" / "study.log"
    # each worker: 2 trials of 192 steps, evaluated once on 1 episode of at most 50 steps
    tune = ["-optimize", "--storage", str(storage), "--study-name", "shared", "--n-trials", "2", "-n", "192"]
    tune += ["--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "random", "--pruner", "none", "--no-optim-plots"]
    tune += ["-f", str(tmp_path / "logs"), "--env-kwargs", "privileged_obs:True", "max_episode_steps:50"]
    workers = [_train(*tune, cwd=tmp_path) for _ in range(2)]
    for worker in workers:
        _finish(worker)
    study = optuna.load_study(
        study_name="shared", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage)))
    )
    trials = study.get_trials()
    assert sorted(trial.number for trial in trials) == [0, 1, 2, 3]  # each trial recorded once
    assert {trial.state for trial in trials} == {optuna.trial.TrialState.COMPLETE}
    assert sorted(collections.Counter(trial.user_attrs["worker"] for trial in trials).values()) == [2, 2]
    for trial in trials:  # DPPO_adaptive's alpha follows RiskAdaptiveCallback: the trials tuned its schedule
        assert trial.user_attrs[SCHEDULED_ALPHA] == "sb3_dppo.RiskAdaptiveCallback"
        assert set(RISK_SCHEDULE_RANGES) <= set(trial.params) and "risk_measure" not in trial.params

    # a trial's hyperparameters, its schedule too, train a model (rl_zoo3's --trial-id; trial 0 reads as none)
    best = ["--storage", str(storage), "--study-name", "shared", "--trial-id", "1", "-n", "96", "--eval-freq", "-1"]
    _finish(_train(*best, "-f", str(tmp_path / "best"), cwd=tmp_path))
    config = dict(yaml.unsafe_load((tmp_path / "best" / "dppo" / "Go2Biped-v0_1" / "Go2Biped-v0" / "config.yml").read_text()))
    params = study.trials[1].params
    sampled = {name: params[name] for name in RISK_SCHEDULE_RANGES}
    recipe = _callbacks("dppo_adaptive")[0]["sb3_dppo.RiskAdaptiveCallback"]  # the sampled schedule over the YAML's
    assert config["callback"][0] == {"sb3_dppo.RiskAdaptiveCallback": {"cv_reduction": recipe["cv_reduction"], **sampled}}
    assert config["n_quantiles"] == params["n_quantiles"] and config["learning_rate"] == params["learning_rate"]
