"""sb3_dppo.export and scripts/export_policy.py: ONNX and TorchScript actors equal SB3's deterministic predict."""

from __future__ import annotations

import runpy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from go2_biped_env import Go2BipedEnv
from sb3_dppo import DPPO, AsymmetricActorCriticPolicy
from sb3_dppo.common.activations import FastELU
from sb3_dppo.export import DeterministicActor
from sb3_dppo.run_folder import load_trained, saved_algorithm
from sb3_dppo.safe_format import save_model, save_normalization

ort = pytest.importorskip("onnxruntime")
TINY = dict(n_steps=16, batch_size=16, seed=0, device="cpu")
ROOT = Path(__file__).resolve().parents[1]


#: scripts/export_policy.py's main(argv), run in this process.
export_policy = runpy.run_path(str(ROOT / "scripts" / "export_policy.py"))["main"]


def _tiny_model(algo: str, privileged: bool, **kwargs: Any) -> PPO | DPPO:
    env = Go2BipedEnv(privileged_obs=privileged)
    net = dict(net_arch=dict(pi=[16, 16], vf=[8]), **kwargs.pop("policy_kwargs", {}))
    if algo == "dppo":
        model = DPPO(
            "MultiInputPolicy" if privileged else "MlpPolicy", env, n_quantiles=4, policy_kwargs=net, **TINY, **kwargs
        )
    else:
        policy = AsymmetricActorCriticPolicy if privileged else "MlpPolicy"
        model = PPO(policy, env, policy_kwargs=net, **TINY, **kwargs)
    with th.no_grad():  # SB3 initializes action_net with gain 0.01; make the means reach past the bounds
        model.policy.action_net.weight.mul_(300.0)
    return model


def _vec_normalize(model: PPO | DPPO, rng: np.random.Generator, path: Path) -> VecNormalize:
    env = model.get_env()
    vec_normalize = VecNormalize(DummyVecEnv([lambda: env.envs[0]]), clip_obs=3.0)
    stats = vec_normalize.obs_rms
    for rms in stats.values() if isinstance(stats, dict) else [stats]:
        rms.mean = rng.normal(size=rms.mean.shape)
        rms.var = rng.uniform(0.2, 4.0, size=rms.var.shape)
    vec_normalize.save(str(path))
    save_normalization(vec_normalize, path.with_suffix(".json"))  # what load_trained reads
    return vec_normalize


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
@pytest.mark.parametrize(
    "algo, privileged, normalized, kwargs",
    [
        ("ppo", False, False, {}),
        ("ppo", False, True, {}),
        ("ppo", False, True, dict(use_sde=True, policy_kwargs=dict(squash_output=True))),
        ("ppo", True, True, {}),
        ("dppo", False, False, {}),
        ("dppo", True, True, {}),
        ("dppo", True, True, dict(policy_kwargs=dict(activation_fn=FastELU))),  # the YAMLs' activation
    ],
)
def test_exported_actions_equal_sb3_predict(
    tmp_path: Path, algo: str, privileged: bool, normalized: bool, kwargs: dict
) -> None:
    rng = np.random.default_rng(0)
    model = _tiny_model(algo, privileged, **kwargs)
    model.save(tmp_path / "model.zip")
    save_model(model, tmp_path / "model.zip")  # the pickle-free twin, which load_trained reads
    args = [str(tmp_path / "model.zip"), "--out-dir", str(tmp_path / "out")]
    vec_normalize = None
    if normalized:
        vec_normalize = _vec_normalize(model, rng, tmp_path / "vecnormalize.pkl")
        args += ["--vecnormalize", str(tmp_path / "vecnormalize.pkl")]
    export_policy(args)  # algo detected from the zip

    policy_obs = rng.normal(scale=3.0, size=(64, 46)).astype(np.float32)
    obs: Any = {"policy": policy_obs, "critic": rng.normal(size=(64, 29)).astype(np.float32)} if privileged else policy_obs
    expected, _ = model.predict(vec_normalize.normalize_obs(obs) if normalized else obs, deterministic=True)
    if not kwargs.get("use_sde"):  # the test covers clipping: some actions at the bounds, some inside
        assert 0.05 < np.mean(np.abs(expected) == 1.0) < 0.95
    session = ort.InferenceSession(str(tmp_path / "out" / "policy.onnx"))
    onnx_actions = session.run(["action"], {"obs": policy_obs})[0]
    with th.no_grad():
        torchscript_actions = th.jit.load(str(tmp_path / "out" / "policy.pt"))(th.as_tensor(policy_obs)).numpy()
    np.testing.assert_allclose(onnx_actions, expected, atol=1e-5, rtol=0)
    np.testing.assert_allclose(torchscript_actions, expected, atol=1e-5, rtol=0)
    assert saved_algorithm(tmp_path / "model.zip") == algo


def test_normalization_is_applied_not_ignored(tmp_path: Path) -> None:
    model = _tiny_model("ppo", False)
    vec_normalize = _vec_normalize(model, np.random.default_rng(1), tmp_path / "vecnormalize.pkl")
    obs = np.random.default_rng(2).normal(size=(8, 46)).astype(np.float32)
    with th.no_grad():
        raw = DeterministicActor(model.policy)(th.as_tensor(obs)).numpy()
        folded = DeterministicActor(model.policy, vec_normalize)(th.as_tensor(obs)).numpy()
    assert np.abs(raw - folded).max() > 0.1


def test_actor_reading_every_dict_key_is_rejected() -> None:
    model = PPO("MultiInputPolicy", Go2BipedEnv(privileged_obs=True), **TINY)
    with pytest.raises(ValueError, match=r"reads the keys \['critic', 'policy'\]"):
        DeterministicActor(model.policy)


def test_actor_reading_two_keys_is_rejected() -> None:
    from sb3_dppo import DPPO

    model = DPPO(
        "MultiInputPolicy",
        Go2BipedEnv(privileged_obs=True),
        policy_kwargs=dict(net_arch=[8], actor_obs_keys=["critic", "policy"], share_features_extractor=False),
        n_steps=8,
        batch_size=8,
    )
    with pytest.raises(ValueError, match=r"reads the keys \['critic', 'policy'\]"):
        DeterministicActor(model.policy)


def test_missing_model_and_bad_algo_fail_clearly(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope.zip"):
        load_trained(tmp_path / "nope.zip")
    with pytest.raises(FileNotFoundError, match=r"neither a model file nor a zoo run folder"):
        load_trained(tmp_path)
    model = _tiny_model("ppo", False)
    model.save(tmp_path / "model.zip")
    save_model(model, tmp_path / "model.zip")
    with pytest.raises(ValueError, match="algo='sac'"):
        load_trained(tmp_path / "model.zip", algo="sac")
    with pytest.raises(FileNotFoundError, match=r"nope.pkl"):
        load_trained(tmp_path / "model.zip", vecnormalize=tmp_path / "nope.pkl")


def test_a_run_folder_exports_with_its_own_statistics(tmp_path: Path) -> None:
    """``export_policy.py models/dppo_adaptive``: the run's model and VecNormalize statistics, as load_trained has them."""
    shipped = ROOT / "models" / "dppo_adaptive"
    export_policy([str(shipped), "--out-dir", str(tmp_path)])
    trained = load_trained(shipped)
    assert trained.obs_normalization is not None
    rng = np.random.default_rng(3)
    obs = {"policy": rng.normal(size=(16, 46)).astype(np.float32), "critic": rng.normal(size=(16, 29)).astype(np.float32)}
    onnx_actions = ort.InferenceSession(str(tmp_path / "policy.onnx")).run(["action"], {"obs": obs["policy"]})[0]
    np.testing.assert_allclose(onnx_actions, trained.act(obs), atol=1e-5, rtol=0)
