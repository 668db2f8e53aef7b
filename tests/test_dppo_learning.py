"""DPPO learns standard control tasks with rl-zoo PPO hyperparameters (small networks)."""

import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import LinearSchedule

from sb3_dppo import DPPO


def evaluate(model, env_id: str) -> float:
    mean_return, _ = evaluate_policy(model, make_vec_env(env_id, n_envs=4, seed=123), n_eval_episodes=20)
    return float(mean_return)


@pytest.mark.slow
def test_cartpole():
    """rl-zoo PPO hyperparameters for CartPole-v1 (with smaller networks), from a policy that falls at once.

    At seed 0 the untrained deterministic policy already balanced for 360 steps, so reaching 475 showed little; at
    seed 1 it scores 9. Measured at seeds 1, 2 and 3 (session 26): 9, 9 and 123 before; 500, 500 and 408 after 100k
    steps (seed 3 falls short of 475); at 50k steps 132 and 370 (seeds 1 and 2), so the budget stays rl-zoo's.
    """
    model = DPPO(
        "MlpPolicy",
        make_vec_env("CartPole-v1", n_envs=8, seed=1),
        n_steps=32,
        batch_size=256,
        gae_lambda=0.8,
        gamma=0.98,
        n_epochs=20,
        learning_rate=LinearSchedule(1e-3, 0.0, 1.0),
        clip_range=LinearSchedule(0.2, 0.0, 1.0),
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=1,
    )
    assert evaluate(model, "CartPole-v1") < 50
    model.learn(100_000)
    assert evaluate(model, "CartPole-v1") >= 475


def train_pendulum(algo: type[DPPO] | type[PPO]) -> tuple[float, float]:
    """rl-zoo PPO hyperparameters for Pendulum-v1 (with smaller networks and a budget of 32,768 steps)."""
    model = algo(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=4, seed=0),
        n_steps=1024,
        gae_lambda=0.95,
        gamma=0.9,
        n_epochs=10,
        learning_rate=1e-3,
        use_sde=True,
        sde_sample_freq=4,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=0,
    )
    initial_return = evaluate(model, "Pendulum-v1")
    # 8 rollouts: DPPO scored -221 and -180 here (seeds 0 and 1), PPO -204; 60k steps gave -207 / -204 / -203
    model.learn(32_768)
    return initial_return, evaluate(model, "Pendulum-v1")


@pytest.mark.slow
def test_pendulum_same_budget_as_ppo():
    dppo_initial, dppo_final = train_pendulum(DPPO)
    _, ppo_final = train_pendulum(PPO)
    # A random policy scores about -1400, a solved task about -150
    assert dppo_initial < -1000
    assert dppo_final > -400
    assert dppo_final > ppo_final - 100
