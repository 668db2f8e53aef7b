"""FastELU: torch's ELU, to one rounding, in its values, gradients, traces and model files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn
from torch.nn import functional as F

from sb3_dppo import DPPO
from sb3_dppo.common.activations import FastELU
from sb3_dppo.safe_format import load_model, save_model

# every regime: the saturated tail, the curve, either side of 0 and 0 itself, the linear side
POINTS = th.cat([th.linspace(-30.0, 30.0, 6001), th.tensor([0.0, -0.0, 1e-8, -1e-8, -1e-30, 1e-30, -88.0, 88.0])])


def test_values_and_gradients_are_torch_elu_to_one_rounding() -> None:
    x = POINTS.clone().requires_grad_()
    expected = F.elu(x)
    (expected_grad,) = th.autograd.grad(expected.sum(), x)
    got = FastELU()(x)
    (got_grad,) = th.autograd.grad(got.sum(), x)
    assert (got - expected).abs().max().item() <= 6e-8
    assert (got_grad - expected_grad).abs().max().item() <= 6e-8
    assert got[POINTS > 0].equal(POINTS[POINTS > 0]) and got_grad[POINTS > 0].eq(1).all()
    assert got.min().item() == pytest.approx(-1.0, abs=1e-7)  # the saturated tail, where expm1 and exp - 1 agree


def test_a_chain_of_layers_backpropagates_as_with_torch_elu() -> None:
    th.manual_seed(0)
    torch_net = nn.Sequential(nn.Linear(8, 32), nn.ELU(), nn.Linear(32, 32), nn.ELU(), nn.Linear(32, 1))
    fast_net = nn.Sequential(nn.Linear(8, 32), FastELU(), nn.Linear(32, 32), FastELU(), nn.Linear(32, 1))
    fast_net.load_state_dict(torch_net.state_dict())
    x = 3 * th.randn(64, 8)
    for net in (torch_net, fast_net):
        net.zero_grad()
        net(x).square().mean().backward()
    for a, b in zip(torch_net.parameters(), fast_net.parameters(), strict=True):
        th.testing.assert_close(b.grad, a.grad, rtol=1e-5, atol=1e-6)


def test_without_gradients_and_traced_it_is_the_same_function() -> None:
    with th.no_grad():
        th.testing.assert_close(FastELU()(POINTS), F.elu(POINTS), rtol=0, atol=6e-8)
    traced = th.jit.trace(FastELU(), POINTS[:10])
    th.testing.assert_close(traced(POINTS), F.elu(POINTS), rtol=0, atol=6e-8)
    assert "PythonOp" not in str(traced.graph)  # plain ops: TorchScript and ONNX can run it without Python


def test_a_model_with_it_saves_and_loads_in_the_safe_format(tmp_path: Path) -> None:
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    kwargs = dict(net_arch=[16], activation_fn=FastELU, optimizer_kwargs=dict(eps=1e-5, fused=True))
    model = DPPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, policy_kwargs=kwargs).learn(64)
    assert isinstance(model.policy.optimizer, th.optim.Adam) and model.policy.optimizer.defaults["fused"] is True
    save_model(model, tmp_path / "model")
    loaded = load_model(tmp_path / "model", env=env)
    assert loaded.policy_kwargs["activation_fn"] is FastELU
    assert any(isinstance(m, FastELU) for m in loaded.policy.modules())
    observations = env.reset()
    np.testing.assert_array_equal(
        loaded.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )
