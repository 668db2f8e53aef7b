"""The pickle-free model format: bit-equal predictions, training that goes on, refused pickles, and clear errors."""

from __future__ import annotations

import base64
import hashlib
import json
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th
from safetensors.torch import load_file, save_file
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dppo import DPPO, PPO
from sb3_dppo.common.checkpoints import save_checkpoint
from sb3_dppo.run_folder import PickleRefusedError, convert_run, load_trained, read_yaml, recorded_config
from sb3_dppo.safe_format import SafeFormatError, load_model, load_normalization, model_files, save_model, save_normalization
from tests.test_symmetry_augmentation import GoToZero

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "models" / "dppo_adaptive"
MIRROR = "tests.test_symmetry_augmentation.negate"
KWARGS = dict(n_steps=32, batch_size=32, n_epochs=2, policy_kwargs=dict(net_arch=[16]), seed=0)


def _trained(algo: type, **kwargs: object) -> DPPO | PPO:
    env = VecNormalize(make_vec_env(GoToZero, n_envs=2, seed=0), norm_reward=False)
    options = dict(desired_kl=0.01, symmetry_augmentation=MIRROR, **KWARGS, **kwargs)
    return algo("MlpPolicy", env, **options).learn(256)


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_a_safe_load_predicts_bit_for_bit_as_the_zip_and_trains_on(algo: type, tmp_path: Path) -> None:
    model = _trained(algo, **({"alpha": 0.3} if algo is DPPO else {}))
    model.current_learning_rate = 3.3e-4  # as the KL rule would have set it
    save_checkpoint(model, tmp_path, with_vecnormalize=True)
    stem = tmp_path / f"rl_model_{model.num_timesteps}_steps"
    from_zip = algo.load(f"{stem}.zip", device="cpu")
    safe = load_model(stem, allow_imports=True)
    obs = np.random.default_rng(0).normal(size=(64, 1)).astype(np.float32) * 3
    assert np.array_equal(safe.predict(obs, deterministic=True)[0], from_zip.predict(obs, deterministic=True)[0])
    for (name, ours), (_, theirs) in zip(safe.policy.state_dict().items(), from_zip.policy.state_dict().items(), strict=True):
        assert th.equal(ours, theirs), name
    ours_opt, theirs_opt = safe.policy.optimizer.state_dict(), from_zip.policy.optimizer.state_dict()
    assert ours_opt["param_groups"] == theirs_opt["param_groups"]
    assert all(th.equal(ours_opt["state"][i]["exp_avg_sq"], theirs_opt["state"][i]["exp_avg_sq"]) for i in theirs_opt["state"])
    assert (safe.current_learning_rate, safe.num_timesteps) == (3.3e-4, model.num_timesteps)
    assert safe.learning_rate == model.learning_rate and safe.clip_range(0.5) == model.clip_range(0.5)
    if algo is DPPO:
        assert safe.alpha == 0.3 and type(safe.risk_measure) is type(model.risk_measure)
    stats = load_normalization(tmp_path / f"rl_model_vecnormalize_{model.num_timesteps}_steps.json")
    raw = np.array([[2.0]], np.float32)
    assert np.array_equal(stats.normalize_obs(raw), model.get_vec_normalize_env().normalize_obs(raw))

    stats.set_venv(make_vec_env(GoToZero, n_envs=2, seed=1))
    stats.training = True
    safe.set_env(stats)
    before = safe.num_timesteps
    safe.learn(128, reset_num_timesteps=False)
    assert safe.num_timesteps == before + 128 and safe._n_updates > from_zip._n_updates


def test_the_mirror_named_in_a_file_is_imported_only_when_asked(tmp_path: Path) -> None:
    model = _trained(DPPO)
    save_model(model, tmp_path / "m")
    held_back = load_model(tmp_path / "m")
    assert held_back.symmetry_augmentation == MIRROR and held_back._mirror is None
    held_back.set_env(make_vec_env(GoToZero, n_envs=2, seed=1))
    with pytest.raises(RuntimeError, match="allow_imports=True"):
        held_back.learn(64)
    assert load_model(tmp_path / "m", allow_imports=True)._mirror(np.ones((1, 1)), np.ones((1, 1)))[0][0, 0] == -1.0


class WritesMarker:
    """Unpickled, it writes a file: what a stranger's pickle could do, harmlessly."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (Path.write_text, (self.marker, "unpickled"))


def _booby_trap(run: Path, marker: Path) -> None:
    """Replaces the run's zip and statistics by files that write ``marker`` when unpickled (the zip keeps a data
    entry whose policy class is such a pickle, as SB3 stores its objects)."""
    payload = base64.b64encode(pickle.dumps(WritesMarker(marker))).decode()
    zip_path = run / "Go2Biped-v0.zip"
    with zipfile.ZipFile(zip_path) as archive:
        data = json.loads(archive.read("data"))
        entries = {name: archive.read(name) for name in archive.namelist() if name != "data"}
    data["policy_class"] = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": payload}
    with zipfile.ZipFile(zip_path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        for name, content in entries.items():
            archive.writestr(name, content)
    (run / "Go2Biped-v0" / "vecnormalize.pkl").write_bytes(pickle.dumps(WritesMarker(marker)))


def test_a_booby_trapped_model_is_evaluated_from_its_safe_files_and_never_unpickled(tmp_path: Path) -> None:
    run, marker = tmp_path / "stranger", tmp_path / "marker.txt"
    shutil.copytree(SHIPPED, run)
    _booby_trap(run, marker)
    trained = load_trained(run)
    assert trained.obs_normalization is not None and trained.env_kwargs["task_version"] == 3
    command = [sys.executable, str(ROOT / "scripts" / "evaluate.py"), f"--model=X={run}", "--n-envs=2", "--n-steps=5"]
    result = subprocess.run([*command, "--randomization=off", f"--out={tmp_path / 'out'}"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (tmp_path / "out" / "tables.md").is_file() and not marker.exists()

    for path in model_files(run / "Go2Biped-v0"):
        path.unlink()
    with pytest.raises(PickleRefusedError, match="--allow-pickle"):
        load_trained(run)
    result = subprocess.run([*command, f"--out={tmp_path / 'out2'}"], capture_output=True, text=True)
    assert result.returncode != 0 and "--allow-pickle" in result.stderr and not marker.exists()
    with pytest.raises(Exception):  # noqa: B017 (the trap's own failure, after it ran)
        load_trained(run, allow_pickle=True)
    assert marker.read_text() == "unpickled"  # the trap is real: the refusal is what kept it shut


def test_a_converted_run_loads_as_its_pickles_did(tmp_path: Path) -> None:
    model = _trained(PPO)
    run = tmp_path / "run"
    (run / "Env-v0").mkdir(parents=True)
    (run / "Env-v0" / "config.yml").write_text("env_kwargs:\n  speed: 2\n")
    model.save(run / "Env-v0.zip")
    model.get_vec_normalize_env().save(run / "Env-v0" / "vecnormalize.pkl")
    with pytest.raises(PickleRefusedError):
        load_trained(run)
    written = convert_run(run)
    assert sorted(p.name for p in written) == ["Env-v0.json", "Env-v0.safetensors", "vecnormalize.json"]
    safe, pickled = load_trained(run), load_trained(run, allow_pickle=True)
    assert safe.env_kwargs == {"speed": 2}
    obs = np.linspace(-3, 3, 32, dtype=np.float32)[:, None]
    assert np.array_equal(safe.act(obs), pickled.act(obs))
    # what acts is the same, so is its fingerprint (evaluate.py --reuse keys on it); a change to what acts is seen
    assert safe.fingerprint() == pickled.fingerprint() == load_trained(run).fingerprint()
    pickled.obs_normalization.obs_rms.var[0] *= 1.001
    safe.alpha = 0.1
    assert len({safe.fingerprint(), pickled.fingerprint(), load_trained(run).fingerprint()}) == 3


def _saved(tmp_path: Path) -> Path:
    save_model(_trained(DPPO), tmp_path / "m")
    return tmp_path / "m"


def test_a_truncated_tensors_file_is_refused_by_name(tmp_path: Path) -> None:
    stem = _saved(tmp_path)
    tensors = model_files(stem)[0]
    tensors.write_bytes(tensors.read_bytes()[:1000])
    with pytest.raises(SafeFormatError, match=rf"{tensors.name}.*tensors\.sha256"):
        load_model(stem)


def test_a_missing_field_is_named(tmp_path: Path) -> None:
    stem = _saved(tmp_path)
    json_path = model_files(stem)[1]
    document = json.loads(json_path.read_text())
    del document["data"]["n_steps"]
    json_path.write_text(json.dumps(document))
    with pytest.raises(SafeFormatError, match=rf"{json_path.name}: missing field 'data.n_steps'"):
        load_model(stem)
    # an argument that the saving version did not have (not listed) takes its default: older files still load
    document["hyperparameters"].remove("n_steps")
    json_path.write_text(json.dumps(document))
    assert load_model(stem).n_steps == 2048
    del document["data"]["observation_space"]
    json_path.write_text(json.dumps(document))
    with pytest.raises(SafeFormatError, match=r"missing field 'data\.observation_space'"):
        load_model(stem)


def test_a_tensor_of_the_wrong_shape_is_named(tmp_path: Path) -> None:
    stem = _saved(tmp_path)
    tensors_path, json_path = model_files(stem)
    tensors = load_file(tensors_path)
    key = "policy/mlp_extractor.policy_net.0.weight"
    tensors[key] = th.zeros(17, 1)
    save_file(tensors, tensors_path)
    document = json.loads(json_path.read_text())
    document["tensors"]["sha256"] = hashlib.sha256(tensors_path.read_bytes()).hexdigest()
    json_path.write_text(json.dumps(document))
    expected = rf"{tensors_path.name}: tensor '{key}' has shape \(17, 1\); the model's is \(16, 1\)"
    with pytest.raises(SafeFormatError, match=expected):
        load_model(stem)


def test_a_class_outside_the_allowed_ones_is_refused(tmp_path: Path) -> None:
    stem = _saved(tmp_path)
    json_path = model_files(stem)[1]
    document = json.loads(json_path.read_text())
    document["data"]["policy_kwargs"]["activation_fn"] = {"__type__": "class", "name": "subprocess.Popen"}
    json_path.write_text(json.dumps(document))
    with pytest.raises(SafeFormatError, match=r"'data.policy_kwargs.activation_fn' names the class 'subprocess.Popen'"):
        load_model(stem)


def test_statistics_round_trip_exactly_and_missing_ones_are_named(tmp_path: Path) -> None:
    env = VecNormalize(make_vec_env(GoToZero, n_envs=3, seed=0))
    env.reset()
    for _ in range(20):
        env.step(np.random.default_rng(0).uniform(-1, 1, size=(3, 1)))
    save_normalization(env, tmp_path / "stats.json")
    loaded = load_normalization(tmp_path / "stats.json")
    assert np.array_equal(loaded.obs_rms.mean, env.obs_rms.mean) and loaded.obs_rms.count == env.obs_rms.count
    assert np.array_equal(loaded.ret_rms.var, env.ret_rms.var) and not loaded.training
    document = json.loads((tmp_path / "stats.json").read_text())
    del document["state"]["obs_rms"]
    (tmp_path / "stats.json").write_text(json.dumps(document))
    with pytest.raises(SafeFormatError, match=r"stats\.json: missing field 'state\.obs_rms'"):
        load_normalization(tmp_path / "stats.json")


def test_run_yaml_is_read_as_data_only(tmp_path: Path) -> None:
    shipped = read_yaml(ROOT / "models" / "dppo_adaptive_v2" / "Go2Biped-v0" / "config.yml")  # its tuples
    assert shipped["env_kwargs"]["randomization"]["added_base_mass"] == (-0.5, 0.5) and shipped["n_envs"] == 64
    (tmp_path / "config.yml").write_text("x: !!python/object/apply:os.system ['touch pwned']\n")
    with pytest.raises(ValueError, match="not plain data"):
        read_yaml(tmp_path / "config.yml")
    assert not (tmp_path / "pwned").exists()


def test_the_recorded_config_is_the_one_in_effect_at_the_step_count(tmp_path: Path) -> None:
    """A resume that changed the YAML recorded ``config_from_<s>_steps.yml``: it holds from step s + 1 on."""
    assert recorded_config(tmp_path) == {}  # no config.yml: no record
    for name, lr in (("config.yml", 1), ("config_from_100_steps.yml", 2), ("config_from_20_steps.yml", 3)):
        (tmp_path / name).write_text(f"learning_rate: {lr}\n")
    (tmp_path / "config_from_x_steps.yml").write_text("learning_rate: 9\n")  # no step count: not a resume's record
    rates = {steps: recorded_config(tmp_path, steps)["learning_rate"] for steps in (0, 20, 21, 100, 101, 10**9)}
    assert rates == {0: 1, 20: 1, 21: 3, 100: 3, 101: 2, 10**9: 2}  # by number: 100 after 20, not by name
    assert recorded_config(tmp_path)["learning_rate"] == 2  # the latest
