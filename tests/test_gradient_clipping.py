"""Gradient clipping: one norm over all parameters, or the actor's and the critic's apart (issue 36)."""

from __future__ import annotations

import pytest
import torch as th

from sb3_dppo import DPPO, PPO
from sb3_dppo.common.adaptive_lr import actor_and_critic_parameters


def actor_after_one_update(algo: type, vf_coef: float, separately: bool) -> list[th.Tensor]:
    model = algo(
        "MlpPolicy",
        "Pendulum-v1",
        n_steps=64,
        batch_size=32,
        n_epochs=2,
        vf_coef=vf_coef,
        max_grad_norm=0.5,
        clip_grad_separately=separately,
        seed=0,
        device="cpu",
        policy_kwargs=dict(net_arch=[16]),
    )
    model.learn(64)  # one rollout, one update: the advantages come from the same untrained critic
    assert model.logger.name_to_value["train/actor_clip_factor"] < 1.0  # the clip binds
    return [p.detach().clone() for p in actor_and_critic_parameters(model.policy)[0]]


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_apart_the_actors_step_does_not_depend_on_the_critics_loss_scale(algo: type) -> None:
    """The critic's loss scaled by 100: clipped apart, the actor moves exactly as before; under one norm it moves
    less, because the critic's larger gradient takes the clip."""
    calm, scaled = (actor_after_one_update(algo, vf_coef, separately=True) for vf_coef in (0.5, 50.0))
    assert all(th.equal(a, b) for a, b in zip(calm, scaled, strict=True))
    calm, scaled = (actor_after_one_update(algo, vf_coef, separately=False) for vf_coef in (0.5, 50.0))
    assert not all(th.allclose(a, b) for a, b in zip(calm, scaled, strict=True))


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_the_norms_before_clipping_are_logged_and_the_setting_saved(algo: type, tmp_path) -> None:
    model = algo("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, n_epochs=1, clip_grad_separately=True, device="cpu")
    model.learn(64)
    values = model.logger.name_to_value
    assert values["train/actor_grad_norm"] > 0 and values["train/critic_grad_norm"] > 0
    assert 0 < values["train/actor_clip_factor"] <= 1.0
    assert model.max_grad_norm == 0.5  # PPO's update disables SB3's own clip for its duration only
    model.save(tmp_path / "model.zip")
    assert algo.load(tmp_path / "model.zip", device="cpu").clip_grad_separately is True
