"""Export the deterministic actor of a trained PPO or DPPO model to ONNX and TorchScript.

Usage::

    python scripts/export_policy.py MODEL.zip --out-dir exported/ [--vecnormalize vecnormalize.pkl]
                                    [--algo auto|ppo|dppo] [--name policy]

writes ``exported/policy.onnx`` (input ``obs``, output ``action``, dynamic batch) and
``exported/policy.pt`` (TorchScript; ``torch.jit.load``). Both map a batch of raw observations
(float32, ``(batch, obs_dim)``) to the action that ``model.predict(normalized_obs, deterministic=True)``
returns:

1. observation normalization of the VecNormalize statistics, when given:
   ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``;
2. the actor: features extractor, ``mlp_extractor.forward_actor``, ``action_net``; the
   deterministic action is the mean of the Gaussian;
3. as SB3's ``predict``: clipped to the action-space bounds ([-1, 1] for Go2Biped), or, for a
   policy with ``squash_output`` (gSDE), squashed by tanh and rescaled to the bounds.

For Dict observations (the asymmetric DPPO ``MultiInputPolicy``, whose actor reads only
``obs["policy"]``, and PPO with sb3_dppo's ``AsymmetricActorCriticPolicy``), the exported input is that
actor vector alone. ``--algo auto`` tells DPPO from PPO by the data saved in the zip.
"""

from __future__ import annotations

import argparse
import json
import pickle
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

ALGOS = ("auto", "ppo", "dppo")


def detect_algo(model_path: str | Path) -> str:
    """``"dppo"`` when the zip's saved data has DPPO's ``n_quantiles`` (the rule of ``go2_zoo.load_trained``), else ``"ppo"``.

    The policy class cannot tell: PPO baselines use sb3_dppo's ``AsymmetricActorCriticPolicy`` too.
    """
    with zipfile.ZipFile(model_path) as archive:
        data = json.loads(archive.read("data"))
    return "dppo" if "n_quantiles" in data else "ppo"


def load_model(model_path: str | Path, algo: str = "auto") -> BaseAlgorithm:
    """Loads a PPO or DPPO model on the CPU; ``algo="auto"`` detects which (see :func:`detect_algo`)."""
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} must be one of {ALGOS}")
    if not Path(model_path).is_file():
        raise FileNotFoundError(f"model file {str(model_path)!r} does not exist")
    if algo == "auto":
        algo = detect_algo(model_path)
    if algo == "dppo":
        from sb3_dppo import DPPO
        return DPPO.load(model_path, device="cpu")
    return PPO.load(model_path, device="cpu")


def load_vecnormalize(path: str | Path) -> VecNormalize:
    """The VecNormalize statistics saved by ``VecNormalize.save`` (a pickle, without its VecEnv)."""
    with open(path, "rb") as file:
        vec_normalize = pickle.load(file)
    if not isinstance(vec_normalize, VecNormalize):
        raise TypeError(f"{str(path)!r} holds a {type(vec_normalize).__name__}, not VecNormalize statistics")
    return vec_normalize


def actor_obs_key(policy: ActorCriticPolicy) -> str | None:
    """The observation key that the actor reads (Dict observations), None for a Box observation."""
    if not isinstance(policy.observation_space, spaces.Dict):
        return None
    key = getattr(policy, "actor_obs_key", None)
    if key is None:
        raise ValueError(f"the actor reads every key of the Dict observation {list(policy.observation_space.spaces)}; "
                         "export needs an actor that reads one vector (the actor_obs_key of DPPO's MultiInputPolicy "
                         "or of AsymmetricActorCriticPolicy)")
    return key


class DeterministicActor(nn.Module):
    """Raw observation (batch, obs_dim) -> the action of ``predict(..., deterministic=True)``, normalization folded in.

    Args:
        policy: an SB3 ``ActorCriticPolicy`` (PPO's, or DPPO's quantile policy) with a Gaussian actor.
        vec_normalize: VecNormalize statistics of the training env, or None for raw observations.
    """

    def __init__(self, policy: ActorCriticPolicy, vec_normalize: VecNormalize | None = None) -> None:
        super().__init__()
        if not isinstance(policy.action_space, spaces.Box):
            raise ValueError(f"only Box action spaces can be exported, got {policy.action_space}")
        self.obs_key = actor_obs_key(policy)
        obs_space = policy.observation_space[self.obs_key] if self.obs_key else policy.observation_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(f"the actor's observation must be a vector Box, got {obs_space}")
        self.obs_dim = obs_space.shape[0]
        self.features_extractor = policy.pi_features_extractor
        self.mlp_extractor = policy.mlp_extractor
        self.action_net = policy.action_net
        self.squash_output = bool(policy.squash_output)
        self.register_buffer("action_low", th.as_tensor(policy.action_space.low, dtype=th.float32))
        self.register_buffer("action_high", th.as_tensor(policy.action_space.high, dtype=th.float32))
        mean, inv_std, clip_obs = np.zeros(self.obs_dim), np.ones(self.obs_dim), np.inf
        if vec_normalize is not None and vec_normalize.norm_obs:
            stats = vec_normalize.obs_rms
            if self.obs_key is not None:
                stats = stats[self.obs_key] if self.obs_key in vec_normalize.norm_obs_keys else None
            if stats is not None:
                if stats.mean.shape != (self.obs_dim,):
                    raise ValueError(f"VecNormalize statistics of shape {stats.mean.shape} do not fit the actor's "
                                     f"observation ({self.obs_dim},)")
                mean, inv_std = stats.mean, 1.0 / np.sqrt(stats.var + vec_normalize.epsilon)
                clip_obs = vec_normalize.clip_obs
        self.register_buffer("obs_mean", th.as_tensor(mean, dtype=th.float32))
        self.register_buffer("obs_inv_std", th.as_tensor(inv_std, dtype=th.float32))
        self.clip_obs = float(clip_obs)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        normalized = th.clamp((obs - self.obs_mean) * self.obs_inv_std, -self.clip_obs, self.clip_obs)
        features = self.features_extractor({self.obs_key: normalized} if self.obs_key else normalized)
        mean_action = self.action_net(self.mlp_extractor.forward_actor(features))
        if self.squash_output:  # gSDE's tanh bijector, then SB3's unscale_action to the bounds
            return self.action_low + 0.5 * (th.tanh(mean_action) + 1.0) * (self.action_high - self.action_low)
        return th.maximum(th.minimum(mean_action, self.action_high), self.action_low)


def export(actor: DeterministicActor, out_dir: str | Path, name: str = "policy") -> tuple[Path, Path]:
    """Writes ``name.onnx`` and ``name.pt`` (TorchScript) of the actor into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    onnx_path, torchscript_path = out_dir / f"{name}.onnx", out_dir / f"{name}.pt"
    actor = actor.eval()
    example = th.zeros(1, actor.obs_dim)
    # The legacy (TorchScript-based) ONNX exporter needs no onnxscript; both it and torch.jit warn that
    # they are deprecated in favour of torch.export, which is not what deployment runtimes load.
    with th.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        th.onnx.export(actor, (example,), str(onnx_path), dynamo=False, input_names=["obs"], output_names=["action"],
                       dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}})
        th.jit.trace(actor, example).save(str(torchscript_path))
    return onnx_path, torchscript_path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path, help="SB3 model zip (PPO or DPPO)")
    parser.add_argument("--out-dir", type=Path, default=Path("exported"), help="output folder (default: exported/)")
    parser.add_argument("--vecnormalize", type=Path, default=None,
                        help="VecNormalize statistics (.pkl) to fold into the exported policy")
    parser.add_argument("--algo", choices=ALGOS, default="auto", help="algorithm of the model (default: auto)")
    parser.add_argument("--name", default="policy", help="file stem of the exported files (default: policy)")
    args = parser.parse_args(argv)
    model = load_model(args.model, args.algo)
    vec_normalize = load_vecnormalize(args.vecnormalize) if args.vecnormalize is not None else None
    actor = DeterministicActor(model.policy, vec_normalize)
    for path in export(actor, args.out_dir, args.name):
        print(f"wrote {path}")
    source = f"observation[{actor.obs_key!r}]" if actor.obs_key else "observation"
    normalization = "VecNormalize folded in" if vec_normalize is not None else "no normalization"
    print(f"input 'obs': the raw {source} ({actor.obs_dim},), {normalization}; output 'action' "
          f"{tuple(model.policy.action_space.shape)}")


if __name__ == "__main__":
    main()
