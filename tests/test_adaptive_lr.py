"""The KL-adaptive learning rate (rsl_rl's rule), shared by DPPO and the PPO baseline."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import (
    CategoricalDistribution,
    DiagGaussianDistribution,
    MultiCategoricalDistribution,
)
from stable_baselines3.common.logger import configure
from torch.distributions import kl_divergence

from sb3_dppo import DPPO, PPO
from sb3_dppo.common.adaptive_lr import adapted_learning_rate, distribution_parameters, mean_kl


@pytest.mark.parametrize(
    "kl, expected",
    [(0.03, 1e-3 / 1.5), (0.021, 1e-3 / 1.5), (0.02, 1e-3), (0.01, 1e-3), (0.005, 1e-3), (0.004, 1.5e-3), (0.0, 1.5e-3)],
)
def test_rule_on_a_synthetic_kl(kl: float, expected: float) -> None:
    assert adapted_learning_rate(1e-3, kl, desired_kl=0.01) == pytest.approx(expected)


def test_rule_stays_in_its_bounds() -> None:
    assert adapted_learning_rate(1.2e-5, 1.0, 0.01) == 1e-5
    assert adapted_learning_rate(9e-3, 0.0, 0.01) == 1e-2


def kl_of(old, new) -> float:
    """The mean KL between two SB3 distributions, through their stored parameters."""
    return mean_kl(distribution_parameters(old), distribution_parameters(new), new)


def test_kl_is_analytic() -> None:
    gaussian = DiagGaussianDistribution(2)
    old = gaussian.proba_distribution(th.zeros(3, 2), th.zeros(2))
    old = distribution_parameters(old)  # SB3 reuses one distribution object: keep the parameters
    new = DiagGaussianDistribution(2).proba_distribution(th.tensor([[0.5, 0.0]] * 3), th.log(th.tensor([2.0, 1.0])))
    # KL(N(0, 1) || N(0.5, 2^2)) = log 2 + (1 + 0.25) / 8 - 1/2, in the first dimension; 0 in the second
    assert mean_kl(old, distribution_parameters(new), new) == pytest.approx(math.log(2) + 1.25 / 8 - 0.5, rel=1e-6)
    p, q = th.tensor([[0.5, 0.5]]), th.tensor([[0.9, 0.1]])
    expected = 0.5 * math.log(0.5 / 0.9) + 0.5 * math.log(0.5 / 0.1)
    assert kl_of(
        CategoricalDistribution(2).proba_distribution(th.log(p)), CategoricalDistribution(2).proba_distribution(th.log(q))
    ) == pytest.approx(expected, rel=1e-6)
    multi = MultiCategoricalDistribution([2, 2])
    assert kl_of(
        multi.proba_distribution(th.log(th.cat([p, p], 1))),
        MultiCategoricalDistribution([2, 2]).proba_distribution(th.log(th.cat([q, q], 1))),
    ) == pytest.approx(2 * expected, rel=1e-6)


#: A small on-policy setup on Pendulum-v1 for the tests that train.
SMALL = dict(n_steps=64, batch_size=32, n_epochs=4, seed=0, device="cpu", policy_kwargs=dict(net_arch=[16]))


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_rate_adapts_is_logged_saved_and_resumes(algo: type, tmp_path: Path) -> None:
    # a large initial rate: the KL overshoots and the rate falls; a tiny one: it rises
    falling = algo("MlpPolicy", "Pendulum-v1", learning_rate=1e-2, desired_kl=1e-4, **SMALL).learn(128)
    rising = algo("MlpPolicy", "Pendulum-v1", learning_rate=1e-5, desired_kl=1.0, **SMALL).learn(128)
    assert falling.current_learning_rate < 1e-2 and rising.current_learning_rate > 1e-5
    assert falling.policy.optimizer.param_groups[0]["lr"] == falling.current_learning_rate
    assert (
        falling.logger.name_to_value.get("train/learning_rate", falling.current_learning_rate) == falling.current_learning_rate
    )
    falling.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", env=falling.get_env(), device="cpu")
    assert loaded.current_learning_rate == falling.current_learning_rate and loaded.desired_kl == 1e-4
    loaded.set_logger(configure(None, [""]))
    loaded._update_learning_rate(loaded.policy.optimizer)  # what the next train() does first
    assert loaded.policy.optimizer.param_groups[0]["lr"] == falling.current_learning_rate
    rates = []
    adapt = loaded._adapt_learning_rate
    loaded._adapt_learning_rate = lambda *args: (adapt(*args), rates.append(loaded.current_learning_rate))[0]
    loaded.learn(64, reset_num_timesteps=False)  # and it goes on adapting from there:
    assert rates[0] == pytest.approx(1.5 * falling.current_learning_rate)  # the first minibatch has KL 0


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_bounds_are_a_hyperparameter_saved_with_the_model(algo: type, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a synthetic KL, always above twice desired_kl, drives the rate down to the floor; one below half of it,
    # up to the ceiling; 24 minibatches are enough to reach either bound (1.5^17 > 1000)
    monkeypatch.setattr("sb3_dppo.common.adaptive_lr.mean_kl", lambda old, new, like: 1.0)
    falling = algo(
        "MlpPolicy", "Pendulum-v1", learning_rate=1e-3, desired_kl=0.01, learning_rate_bounds=(1e-6, 1e-2), **SMALL
    ).learn(192)
    assert falling.current_learning_rate == 1e-6  # rsl_rl's floor would have held it at 1e-5
    monkeypatch.setattr("sb3_dppo.common.adaptive_lr.mean_kl", lambda old, new, like: 0.0)
    rising = algo(
        "MlpPolicy", "Pendulum-v1", learning_rate=1e-5, desired_kl=0.01, learning_rate_bounds=[1e-6, 1e-4], **SMALL
    ).learn(192)
    assert rising.current_learning_rate == 1e-4
    falling.save(tmp_path / "model.zip")
    assert tuple(algo.load(tmp_path / "model.zip", device="cpu").learning_rate_bounds) == (1e-6, 1e-2)
    assert algo("MlpPolicy", "Pendulum-v1", desired_kl=0.01).learning_rate_bounds == (1e-5, 1e-2)  # rsl_rl's


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_rate_adapts_with_state_dependent_exploration(algo: type) -> None:
    # gSDE's std depends on the state: the buffer keeps it per sample
    model = algo("MlpPolicy", "Pendulum-v1", use_sde=True, learning_rate=1e-2, desired_kl=1e-4, **SMALL).learn(128)
    assert model.current_learning_rate < 1e-2
    kl = model.logger.name_to_value["train/policy_kl"]
    assert np.isfinite(kl) and kl > 0
    stds = model.rollout_buffer.old_distribution[:, 1]
    assert stds.std() > 0  # state-dependent, unlike a DiagGaussian's


def test_without_desired_kl_the_schedule_rules() -> None:
    model = PPO(
        "MlpPolicy",
        "Pendulum-v1",
        learning_rate=lambda progress: 1e-3 * progress,
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        device="cpu",
        policy_kwargs=dict(net_arch=[8]),
    )
    model.learn(64)
    assert model.current_learning_rate is None and model.policy.optimizer.param_groups[0]["lr"] < 1e-3


def test_a_schedule_gives_the_initial_rate() -> None:
    """rl_zoo3 hands every learning rate over as a schedule."""
    from stable_baselines3.common.utils import ConstantSchedule

    for algo in (DPPO, PPO):
        model = algo("MlpPolicy", "Pendulum-v1", learning_rate=ConstantSchedule(2e-3), desired_kl=0.01)
        assert model.current_learning_rate == 2e-3


@pytest.mark.parametrize(
    "kwargs, bad",
    [
        (dict(desired_kl=0.0), "desired_kl=0.0"),
        (dict(desired_kl=0.01, learning_rate=lambda p: -1.0), "learning_rate="),
        (dict(desired_kl=0.01, learning_rate_bounds=(1e-2, 1e-5)), r"learning_rate_bounds=\(0.01, 1e-05\)"),
        (dict(desired_kl=0.01, learning_rate_bounds=(1e-5,)), r"learning_rate_bounds=\(1e-05,\)"),
        (dict(desired_kl=0.01, learning_rate=0.1), "learning_rate=0.1 must lie in learning_rate_bounds"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, bad: str) -> None:
    for algo in (DPPO, PPO):
        with pytest.raises(ValueError, match=bad):
            algo("MlpPolicy", "Pendulum-v1", **kwargs)


def test_dppo_rate_follows_the_kl_of_its_own_updates() -> None:
    """Each minibatch's adaptation uses the KL from the rollout policy: with 10 epochs at a high rate the rate
    keeps falling within one update."""
    model = DPPO(
        "MlpPolicy",
        "Pendulum-v1",
        learning_rate=5e-3,
        desired_kl=1e-3,
        n_steps=128,
        batch_size=32,
        n_epochs=10,
        seed=1,
        device="cpu",
        policy_kwargs=dict(net_arch=[16]),
    )
    seen = []
    adapt = model._adapt_learning_rate
    model._adapt_learning_rate = lambda *args: seen.append(adapt(*args)) or seen[-1]
    model.learn(128)
    assert len(seen) == 10 * 4 and seen[0] == pytest.approx(0.0, abs=1e-9)  # the first minibatch: same policy
    assert max(seen) > 2e-3 and model.current_learning_rate < 5e-3
    assert np.all(np.isfinite(seen))
    assert model.logger.name_to_value["train/policy_kl"] == pytest.approx(np.mean(seen))  # what the rule saw, logged


@pytest.mark.parametrize("algo", [DPPO, PPO])
def test_critic_keeps_its_own_rate(algo: type, tmp_path: Path) -> None:
    """With critic_learning_rate the KL rule moves the actor's group alone; the split survives save/load."""
    model = algo(
        "MlpPolicy",
        "Pendulum-v1",
        learning_rate=1e-2,
        desired_kl=1e-4,
        critic_learning_rate=3e-4,
        n_steps=64,
        batch_size=32,
        n_epochs=4,
        seed=0,
        device="cpu",
        policy_kwargs=dict(net_arch=[16]),
    )
    actor_group, critic_group = model.policy.optimizer.param_groups
    critic_names = {name for name, p in model.policy.named_parameters() if any(p is q for q in critic_group["params"])}
    assert critic_names == {
        "value_net.weight",
        "value_net.bias",
        "mlp_extractor.value_net.0.weight",
        "mlp_extractor.value_net.0.bias",
    }
    assert len(actor_group["params"]) + len(critic_group["params"]) == len(list(model.policy.parameters()))
    model.learn(128)
    assert model.current_learning_rate < 1e-2 and actor_group["lr"] == model.current_learning_rate
    assert critic_group["lr"] == 3e-4
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", device="cpu")
    assert [g["lr"] for g in loaded.policy.optimizer.param_groups] == [model.current_learning_rate, 3e-4]


def test_critic_rate_needs_desired_kl() -> None:
    with pytest.raises(ValueError, match=r"critic_learning_rate=0.001 needs desired_kl"):
        DPPO("MlpPolicy", "Pendulum-v1", critic_learning_rate=1e-3)


def reflect(observations: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pendulum's left-right mirror: the angle and its rate change sign, and so does the torque."""
    return observations * np.array([1.0, -1.0, -1.0], dtype=np.float32), -actions


@pytest.mark.parametrize("algo", [DPPO, PPO])
@pytest.mark.parametrize("mirror", [None, reflect])
def test_the_rule_reads_the_kl_from_the_collection_policy(algo: type, mirror) -> None:
    """The KL the rule sees equals the KL computed directly, between a copy of the policy taken before the update
    and the current policy, on the minibatch's collected samples (the first half, with a mirror)."""
    model = algo("MlpPolicy", "Pendulum-v1", learning_rate=3e-3, desired_kl=0.01, symmetry_augmentation=mirror, **SMALL)
    collection_policy, minibatches, checked = [None], [], []
    train, with_mirrors, adapt = model.train, model._with_mirrors, model._adapt_learning_rate

    def train_from_a_copy() -> None:
        collection_policy[0] = copy.deepcopy(model.policy)
        train()

    def recorded(batches):
        for samples in with_mirrors(batches):
            minibatches.append(samples)
            yield samples

    def adapt_and_check(*args) -> float:
        kl = adapt(*args)
        observations = minibatches[-1].observations
        n = len(observations) // 2 if mirror else len(observations)
        with th.no_grad():
            old = collection_policy[0].get_distribution(observations[:n]).distribution
            new = model.policy.get_distribution(observations[:n]).distribution
            direct = float(kl_divergence(old, new).sum(-1).mean())
            everything = kl_divergence(
                collection_policy[0].get_distribution(observations).distribution,
                model.policy.get_distribution(observations).distribution,
            )
        checked.append((kl, direct, float(everything.sum(-1).mean())))
        return kl

    model.train, model._with_mirrors, model._adapt_learning_rate = train_from_a_copy, recorded, adapt_and_check
    model.learn(128)
    kls, direct, whole = np.array(checked).T
    assert len(kls) == 2 * 4 * 2 and kls[0] == 0.0 and kls.max() > 1e-4
    np.testing.assert_allclose(kls, direct, rtol=1e-4, atol=1e-9)
    if mirror:  # the mirror images would have given another KL: the rule reads the collected half
        assert np.abs(whole - direct).max() > 1e-2 * kls.max()


def test_a_ppo_saved_with_sb3s_buffer_loads_and_trains_with_the_rule(tmp_path: Path) -> None:
    """Models saved before the KL rule kept the distribution recorded SB3's RolloutBuffer; they load and train."""
    model = PPO("MlpPolicy", "Pendulum-v1", learning_rate=1e-3, desired_kl=0.01, **SMALL)
    model.rollout_buffer_class = RolloutBuffer  # what such a model saved
    model.save(tmp_path / "old.zip")
    loaded = PPO.load(tmp_path / "old.zip", env=model.get_env(), device="cpu")
    loaded.learn(64)
    assert loaded.rollout_buffer.old_distribution.shape == (64, 2) and loaded.current_learning_rate != 1e-3
    with pytest.raises(ValueError, match="rollout_buffer_class=ExoticBuffer is no"):
        PPO("MlpPolicy", "Pendulum-v1", desired_kl=0.01, rollout_buffer_class=type("ExoticBuffer", (RolloutBuffer,), {}))
