"""EnvStages: a recipe's stages of env settings by step count, switched between rollouts and resumed by step count."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecNormalize

from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo import PPO, EnvStages

#: Stage 0: every episode upright at zero command, randomization off, a strong assist; stage 1: four-legged starts,
#: sampled commands, the task's randomization, a weaker assist that starts afresh.
STAGES = [
    {
        "until": 320,  # VecNormalize's prior (variance 1, count 1e-4) fades below 1e-6 on constant entries by then
        "env": {"upright_start_fraction": 1.0, "command": [0.0, 0.0, 0.0], "randomization": {"enabled": False}},
        "callbacks": [{"go2_biped_env.sb3.BalanceAssistCurriculum": {"start_stiffness": 1000.0}}],
    },
    {
        "env": {"upright_start_fraction": 0.0},
        "callbacks": [{"go2_biped_env.sb3.BalanceAssistCurriculum": {"start_stiffness": 300.0}}],
    },
]


class Seen(BaseCallback):
    """Records, per step, the stage, the commands and the assist the envs had."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[int, int, float, float, bool]] = []

    def _on_step(self) -> bool:
        venv = self.training_env.venv
        for info in self.locals["infos"]:
            command = np.abs(info["command"][:3]).sum()
            self.rows.append(
                (self.num_timesteps, self.model.env_stage, command, float(venv.task.balance_assist[0]), info["upright_start"])
            )
        return True


def model_on_go2(seed: int = 0) -> PPO:
    env = VecNormalize(make_go2_vec_env(2, seed=seed, privileged_obs=True), norm_reward=False)
    return PPO("MultiInputPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=seed, policy_kwargs=dict(net_arch=[8]))


def test_the_stages_switch_settings_callbacks_and_statistics_between_rollouts(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    model = model_on_go2()
    seen = Seen()
    model.learn(384, callback=CallbackList([EnvStages(STAGES, verbose=1), seen]))
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("stage 0 from step 0") and printed[1].startswith("stage 1 from step 320")
    # the critic's entries that stage 0 held constant (its randomization was off) pass unscaled into stage 1
    assert "widened statistics {'critic': [" in printed[1]
    steps, stage, command, assist, upright = map(np.array, zip(*seen.rows, strict=True))
    first, second = steps <= 320, steps > 320
    assert (stage[first] == 0).all() and (stage[second] == 1).all()  # switched at the rollout that reached 320 steps
    assert (command[first] == 0).all() and command[second].max() > 0  # fixed zero command, then sampled ones
    assert upright[first].all() and not upright[second].any()
    assert assist[first].max() > 900 and 250 < assist[second][0] <= 300  # the stage's own assist, from its start
    assert model.env_stage == 1 and model.balance_assist_stage == 1

    # a resumed run takes up the stage it is in, and its assist where it was
    model.save(tmp_path / "model.zip")
    model.get_vec_normalize_env().save(tmp_path / "vecnormalize.pkl")
    stiffness = model.balance_assist_stiffness
    env = VecNormalize.load(tmp_path / "vecnormalize.pkl", make_go2_vec_env(2, seed=1, privileged_obs=True))
    resumed = PPO.load(tmp_path / "model.zip", env=env)
    seen = Seen()
    resumed.learn(32, reset_num_timesteps=False, callback=CallbackList([EnvStages(STAGES), seen]))
    _, stage, command, assist, upright = map(np.array, zip(*seen.rows, strict=True))
    assert (stage == 1).all() and not upright.any() and assist[0] == pytest.approx(stiffness)


@pytest.mark.parametrize(
    "stages, message",
    [
        ([], "at least one stage"),
        ([{"env": {}, "until": 10}], "the last has none"),
        ([{"env": {}}, {"env": {}}], "every stage but the last needs 'until'"),
        ([{"until": 10}, {"until": 5}, {}], "positive and increasing"),
        ([{"until": 10, "after": 3}, {}], r"unknown keys \['after'\]"),
        (
            [{"callbacks": ["go2_biped_env.sb3.NoSuchCurriculum"]}],
            "a stage's callback 'go2_biped_env.sb3.NoSuchCurriculum' names nothing importable",
        ),
    ],
)
def test_bad_stages_are_named(stages: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        EnvStages(stages)


def test_a_stage_may_not_change_the_spaces() -> None:
    env = make_go2_vec_env(2, seed=0)
    with pytest.raises(ValueError, match="changes the observation or action space"):
        env.env_method("configure", privileged_obs=True)
    env.env_method("configure", upright_start_fraction=1.0)
    assert env.settings.upright_start_fraction == 1.0
    env.env_method("configure")  # back to the creation settings
    assert env.settings.upright_start_fraction == 0.0


def test_a_staged_run_loads_with_the_settings_of_the_stage_its_model_was_in() -> None:
    from types import SimpleNamespace

    from sb3_dppo.run_folder import trained_stage_env_kwargs

    unimportable = [{"nowhere.Curriculum": {}}]  # read as data: a recorded callback is never imported
    stages = [{**STAGES[0], "callbacks": unimportable}, STAGES[1]]
    config = {
        "env_kwargs": {"privileged_obs": True, "upright_start_fraction": 0.5, "init_joint_noise": 0.02},
        "callback": ["go2_biped_env.sb3.Go2TrainingCallback", {"sb3_dppo.EnvStages": {"stages": stages}}],
    }
    stage_0 = {"privileged_obs": True, "init_joint_noise": 0.02, **STAGES[0]["env"]}
    stage_1 = {"privileged_obs": True, "init_joint_noise": 0.02, "upright_start_fraction": 0.0}
    assert trained_stage_env_kwargs(config, SimpleNamespace(num_timesteps=319)) == stage_0
    assert trained_stage_env_kwargs(config, SimpleNamespace(num_timesteps=320)) == stage_1
    # the stage saved with the model wins over its step count (a run whose schedule was edited later)
    assert trained_stage_env_kwargs(config, SimpleNamespace(num_timesteps=400, env_stage=0)) == stage_0
    unstaged = {"env_kwargs": config["env_kwargs"], "callback": "go2_biped_env.sb3.Go2TrainingCallback"}
    assert trained_stage_env_kwargs(unstaged, SimpleNamespace(num_timesteps=400)) == config["env_kwargs"]
    with pytest.raises(ValueError, match="stage index 2 is not one of the 2 stages"):
        trained_stage_env_kwargs(config, SimpleNamespace(num_timesteps=400, env_stage=2))
