"""A run that starts from a trained model (sb3_dppo.common.branching): a risk-conditioned DPPO started from a model
trained without alpha acts and predicts at every alpha as that model did, and then trains on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import VecNormalize

from go2_biped_env.symmetry import mirror_batch
from go2_biped_env.vec_env import make_go2_vec_env
from sb3_dppo import DPPO, RiskConditionedVecEnv
from sb3_dppo.common.branching import StartFrom
from sb3_dppo.common.checkpoints import save_model_files, save_statistics
from sb3_dppo.common.risk_conditioning import append_alpha

SETTINGS = {"task_version": 3, "privileged_obs": True}
ALPHA_RANGE = (-0.3, 0.5)


def _model(env: VecNormalize, net: list[int], **kwargs) -> DPPO:
    return DPPO(
        "MultiInputPolicy", env, n_steps=8, batch_size=16, n_epochs=1, n_quantiles=8, seed=0,
        policy_kwargs=dict(net_arch=net), symmetry_augmentation=mirror_batch, learning_rate=1e-3, desired_kl=0.01,
        critic_learning_rate=1e-3, **kwargs,
    )  # fmt: skip


def _conditioned_env() -> VecNormalize:
    return VecNormalize(
        RiskConditionedVecEnv(make_go2_vec_env(2, seed=1, **SETTINGS), alpha_range=ALPHA_RANGE), norm_reward=False
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DPPO, VecNormalize]:
    """A DPPO trained a little without alpha, saved as a run folder in the pickle-free format."""
    env = VecNormalize(make_go2_vec_env(2, seed=0, **SETTINGS), norm_reward=False)
    model = _model(env, [16]).learn(32)
    run = tmp_path_factory.mktemp("source") / "run"
    (run / "Go2Biped-v0").mkdir(parents=True)
    (run / "Go2Biped-v0" / "config.yml").write_text("env_kwargs:\n  task_version: 3\n  privileged_obs: true\n")
    save_model_files(model, run / "Go2Biped-v0.zip")
    save_statistics(env, run / "Go2Biped-v0" / "vecnormalize.pkl")
    env.training = False
    return run, model, env


def test_a_risk_conditioned_start_acts_and_predicts_at_every_alpha_as_its_source(trained) -> None:
    run, source, source_env = trained
    target = _model(_conditioned_env(), [16], alpha_range=ALPHA_RANGE)
    target.learn(0, callback=StartFrom(run))

    obs = make_go2_vec_env(5, seed=3, **SETTINGS).reset()
    source_obs = source_env.normalize_obs(obs)
    expected_actions = source.predict(source_obs, deterministic=True)[0]
    expected_quantiles = source.policy.predict_quantiles(source.policy.obs_to_tensor(source_obs)[0])
    normalization = target.get_vec_normalize_env()
    for alpha in (-0.3, 0.1, 0.5):
        target_obs = normalization.normalize_obs(append_alpha(obs, np.full(5, alpha, np.float32)))
        np.testing.assert_allclose(target.predict(target_obs, deterministic=True)[0], expected_actions, atol=1e-6)
        quantiles = target.policy.predict_quantiles(target.policy.obs_to_tensor(target_obs)[0])
        th.testing.assert_close(quantiles, expected_quantiles)
    # alpha, uniform on [-0.3, 0.5], is normalized by its own mean 0.1 and variance 0.8^2 / 12
    for key, rms in normalization.obs_rms.items():
        np.testing.assert_allclose(rms.mean[-1], 0.1, atol=1e-12)
        np.testing.assert_allclose(rms.var[-1], 0.8**2 / 12, atol=1e-12)
        np.testing.assert_array_equal(rms.mean[:-1], source_env.obs_rms[key].mean)
    # the KL rule's rate and Adam's moments go on from the source's, not from a fresh start
    assert target.current_learning_rate == source.current_learning_rate != 1e-3
    source_state, target_state = source.policy.optimizer.state_dict()["state"], target.policy.optimizer.state_dict()["state"]
    by_id = {id(parameter): name for name, parameter in target.policy.named_parameters()}
    names = [by_id[id(p)] for group in target.policy.optimizer.param_groups for p in group["params"]]  # state's order
    first_layer, log_std = names.index("mlp_extractor.policy_net.0.weight"), names.index("log_std")
    for key in ("exp_avg", "exp_avg_sq"):
        th.testing.assert_close(target_state[log_std][key], source_state[log_std][key])
        widened = target_state[first_layer][key]
        assert th.all(widened[:, -1] == 0) and th.equal(widened[:, :-1], source_state[first_layer][key])
    assert target_state[first_layer]["step"] == source_state[first_layer]["step"] > 0
    # and it trains on: the zero weights of alpha's columns move
    columns = target.policy.mlp_extractor.policy_net[0].weight[:, -1]
    assert th.all(columns == 0)
    target.learn(32, reset_num_timesteps=False)
    assert th.any(target.policy.mlp_extractor.policy_net[0].weight[:, -1] != 0)


def test_a_resumed_run_keeps_its_own_weights(trained) -> None:
    run, _, _ = trained
    target = _model(_conditioned_env(), [16], alpha_range=ALPHA_RANGE).learn(16)
    before = {name: weight.clone() for name, weight in target.policy.state_dict().items()}
    target.learn(0, callback=StartFrom(run), reset_num_timesteps=False)
    for name, weight in target.policy.state_dict().items():
        assert th.equal(weight, before[name]), name


def test_a_source_with_other_nets_is_refused_by_weight(trained) -> None:
    run, _, _ = trained
    target = _model(_conditioned_env(), [32], alpha_range=ALPHA_RANGE)
    with pytest.raises(
        ValueError, match=r"weight 'mlp_extractor.policy_net.0.weight' is \(16, 46\) in the source and \(32, 47\)"
    ):
        target.learn(0, callback=StartFrom(run))
