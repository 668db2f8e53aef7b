"""Risk as an input (issue 33): the wrapper's draws and layout, and one policy whose choice follows the alpha it is
given, on a two-step lottery with a known answer."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy.stats import norm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_dppo import DPPO, RiskConditionedVecEnv
from sb3_dppo.common.risk_conditioning import PerEnvRiskWeights, alpha_preserving_mirror
from sb3_dppo.common.risk_measures import WangRiskMeasure, distorted_expectation

ROOT = Path(__file__).resolve().parent.parent
SURE, PRIZE = 0.5, 1.2
#: Wang's distorted value of the lottery (0 or PRIZE, even odds) is (1 - Phi(alpha)) * PRIZE: indifferent here.
INDIFFERENCE_ALPHA = float(norm.ppf(1 - SURE / PRIZE))


class Lottery(gym.Env):
    """Step 1 chooses, with no reward: action 0 leads to a state that pays SURE, action 1 to one that pays 0 or PRIZE
    with even odds. Step 2 collects it, whatever the action. The observation is the one-hot state."""

    observation_space = spaces.Box(0.0, 1.0, (3,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.state = 0
        return np.eye(3, dtype=np.float32)[0], {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.state == 0:
            self.state = 1 + int(action)
            return np.eye(3, dtype=np.float32)[self.state], 0.0, False, False, {}
        reward = SURE if self.state == 1 else PRIZE * float(self.np_random.random() < 0.5)
        return np.eye(3, dtype=np.float32)[self.state], reward, True, False, {}


def _lottery_probability(model: DPPO, alpha: float) -> float:
    """The trained policy's probability of the lottery at the start, told ``alpha`` (or not, if it cannot see it)."""
    obs = np.eye(3, dtype=np.float32)[:1]
    if model.observation_space.shape[0] == 4:
        obs = np.append(obs, [[alpha]], axis=1).astype(np.float32)
    with th.no_grad():
        distribution = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0])
    return float(distribution.distribution.probs[0, 1])


def _train(observe: bool, seed: int) -> DPPO:
    env = RiskConditionedVecEnv(
        make_vec_env(Lottery, n_envs=16, seed=seed), alpha_range=(-0.5, 1.0), observe=observe, seed=seed
    )
    model = DPPO(
        "MlpPolicy",
        env,
        alpha_range=(-0.5, 1.0),
        n_steps=16,
        batch_size=128,
        n_epochs=4,
        learning_rate=3e-3,
        gamma=1.0,
        gae_lambda=0.0,  # one-step targets: the choice is judged by the distorted value of where it leads
        ent_coef=0.0,
        n_quantiles=32,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=seed,
    )
    return model.learn(16_000)


def test_the_closed_form_of_the_lottery() -> None:
    weights = WangRiskMeasure().weights(64, 0.5)
    lottery = th.tensor([0.0] * 32 + [PRIZE] * 32)
    assert float(distorted_expectation(lottery, weights)) == pytest.approx((1 - norm.cdf(0.5)) * PRIZE, abs=1e-5)
    assert INDIFFERENCE_ALPHA == pytest.approx(0.21, abs=0.005)


def _chooses_by_alpha(model: DPPO) -> bool:
    """The issue's target: the lottery (worth more than SURE up to alpha 0.21) at alpha <= 0, the sure reward at 0.5."""
    return all(_lottery_probability(model, alpha) > 0.8 for alpha in (-0.5, -0.2, 0.0)) and all(
        _lottery_probability(model, alpha) < 0.2 for alpha in (0.5, 0.8)
    )


@pytest.mark.slow
def test_one_policy_takes_the_lottery_when_seeking_risk_and_the_sure_reward_when_averse() -> None:
    """Seeds 0, 1 and 2 all pass (each switches between alpha 0.0 and 0.3, about the closed form's 0.21)."""
    conditioned = _train(observe=True, seed=0)
    assert _chooses_by_alpha(conditioned), {a: _lottery_probability(conditioned, a) for a in (-0.5, 0.0, 0.2, 0.5)}
    # the control: the same draws of alpha, which its values use, but the policy cannot see them
    blind = _train(observe=False, seed=0)
    assert blind.observation_space.shape == (3,) and not _chooses_by_alpha(blind)


def test_the_algorithms_seed_fixes_the_alpha_draws() -> None:
    def first_alphas(seed: int) -> np.ndarray:
        env = RiskConditionedVecEnv(DummyVecEnv([Lottery] * 4), alpha_range=(-0.3, 0.5))
        DPPO("MlpPolicy", env, alpha_range=(-0.3, 0.5), n_steps=4, batch_size=16, seed=seed)
        env.reset()
        return env.alphas.copy()

    assert np.array_equal(first_alphas(0), first_alphas(0))
    assert not np.array_equal(first_alphas(0), first_alphas(1))


def test_the_wrapper_appends_alpha_and_redraws_it_at_episode_starts() -> None:
    env = RiskConditionedVecEnv(DummyVecEnv([Lottery] * 4), alpha_range=(-0.3, 0.5), seed=1)
    assert env.observation_space.shape == (4,) and env.observation_space.high[-1] == np.float32(0.5)
    obs = env.reset()
    assert np.array_equal(obs[:, -1], env.alphas) and np.all((-0.3 <= env.alphas) & (env.alphas <= 0.5))
    first = env.alphas.copy()
    obs, _, dones, _ = env.step(np.zeros(4, dtype=np.int64))
    assert not dones.any() and np.array_equal(env.alphas, first)  # one alpha per episode
    obs, _, dones, infos = env.step(np.zeros(4, dtype=np.int64))
    assert dones.all() and not np.array_equal(env.alphas, first) and np.array_equal(obs[:, -1], env.alphas)
    assert [info["terminal_observation"][-1] for info in infos] == list(first)  # the ended episode's alpha
    env.set_alpha(0.2)
    env.step(np.zeros(4, dtype=np.int64))
    obs, *_ = env.step(np.zeros(4, dtype=np.int64))
    assert np.all(obs[:, -1] == np.float32(0.2))
    with pytest.raises(ValueError, match=r"alpha_range=\(0.5, -0.5\)"):
        RiskConditionedVecEnv(DummyVecEnv([Lottery]), alpha_range=(0.5, -0.5))


def test_each_env_gets_the_weights_of_its_own_alpha() -> None:
    weights = PerEnvRiskWeights(WangRiskMeasure(), 8)
    alphas = np.array([-0.3, 0.0, 0.4], np.float32)
    table = weights(alphas)
    for row, alpha in zip(table, alphas, strict=True):
        assert th.allclose(row, WangRiskMeasure().weights(8, float(alpha)))
    alphas[1] = 0.7
    assert th.allclose(weights(alphas)[1], WangRiskMeasure().weights(8, 0.7)) and th.equal(weights(alphas)[0], table[0])
    quantiles = th.linspace(0, 1, 8).repeat(3, 1)
    assert distorted_expectation(quantiles, weights(alphas)).shape == (3,)


def test_the_mirror_keeps_alpha() -> None:
    mirror = alpha_preserving_mirror(lambda obs, actions: (-obs, -actions))
    obs, actions = mirror(np.array([[1.0, 2.0, 0.3]]), np.array([[1.0]]))
    assert obs.tolist() == [[-1.0, -2.0, 0.3]] and actions.tolist() == [[-1.0]]
    # a Dict: each entry keeps its own alpha, so that the mirror is an involution on the space's own samples,
    # whose entries draw their alphas apart (the check every symmetry_augmentation passes)
    dict_mirror = alpha_preserving_mirror(lambda obs, actions: ({key: -entry for key, entry in obs.items()}, -actions))
    obs, _ = dict_mirror({"critic": np.array([[5.0, 0.1]]), "policy": np.array([[1.0, 2.0, -0.2]])}, np.array([[1.0]]))
    assert obs["critic"].tolist() == [[-5.0, 0.1]] and obs["policy"].tolist() == [[-1.0, -2.0, -0.2]]


def test_dppo_names_the_missing_wrapper() -> None:
    with pytest.raises(ValueError, match=r"alpha_range=\(-0.5, 1.0\) needs an env wrapped in RiskConditionedVecEnv"):
        DPPO("MlpPolicy", make_vec_env(Lottery, n_envs=2), alpha_range=(-0.5, 1.0), n_steps=8, batch_size=16)
    wrapped = RiskConditionedVecEnv(make_vec_env(Lottery, n_envs=2), alpha_range=(0.0, 0.5))
    with pytest.raises(ValueError, match=r"the env draws alpha from \(0.0, 0.5\)"):
        DPPO("MlpPolicy", wrapped, alpha_range=(-0.5, 1.0), n_steps=8, batch_size=16)


def test_a_saved_model_loads_onto_its_env_and_trains_on(tmp_path: Path) -> None:
    # the zip stores alpha_range as a JSON list; the env's is a tuple (a resume failed on that)
    def wrapped() -> RiskConditionedVecEnv:
        return RiskConditionedVecEnv(make_vec_env(Lottery, n_envs=2), alpha_range=(-0.5, 1.0))

    DPPO("MlpPolicy", wrapped(), alpha_range=(-0.5, 1.0), n_steps=8, batch_size=16).learn(16).save(tmp_path / "model.zip")
    model = DPPO.load(tmp_path / "model.zip", env=wrapped())
    assert model.alpha_range == (-0.5, 1.0)
    assert model.learn(16, reset_num_timesteps=False).num_timesteps == 32


def test_a_risk_conditioned_go2_model_is_evaluated_exported_and_deployed_at_a_chosen_alpha(tmp_path: Path, run_main) -> None:
    import onnxruntime as ort
    from stable_baselines3.common.vec_env import VecNormalize

    from go2_biped_env.deploy import Deployment
    from go2_biped_env.sb3 import HoldMilestone
    from go2_biped_env.symmetry import mirror_batch
    from go2_biped_env.vec_env import make_go2_vec_env
    from sb3_dppo.common.callbacks import OnlineRiskRule
    from sb3_dppo.common.checkpoints import save_model_files, save_statistics
    from sb3_dppo.common.risk_conditioning import append_alpha
    from sb3_dppo.export import DeterministicActor, QuantileCritic, export
    from sb3_dppo.run_folder import load_trained

    settings = {"task_version": 3, "privileged_obs": True}
    env = VecNormalize(
        RiskConditionedVecEnv(make_go2_vec_env(2, seed=0, **settings), alpha_range=(-0.3, 0.5)), norm_reward=False
    )
    model = DPPO(
        "MultiInputPolicy", env, alpha_range=(-0.3, 0.5), n_steps=8, batch_size=16, n_epochs=1, n_quantiles=8, seed=0,
        policy_kwargs=dict(net_arch=[16]), symmetry_augmentation=mirror_batch,
    ).learn(16)  # fmt: skip
    run = tmp_path / "run"
    (run / "Go2Biped-v0").mkdir(parents=True)
    (run / "Go2Biped-v0" / "config.yml").write_text("env_kwargs:\n  task_version: 3\n  privileged_obs: true\n")
    save_model_files(model, run / "Go2Biped-v0.zip")
    save_statistics(env, run / "Go2Biped-v0" / "vecnormalize.pkl")

    trained = load_trained(run)
    obs = make_go2_vec_env(3, seed=5, **settings).reset()
    with pytest.raises(ValueError, match=r"risk-conditioned \(alpha_range=\(-0.3, 0.5\)\)"):
        trained.act(obs)
    trained.alpha = 0.4
    expected = model.predict(env.normalize_obs(append_alpha(obs, np.full(3, 0.4, np.float32))), deterministic=True)[0]
    assert np.array_equal(trained.act(obs), expected)
    trained.alpha = -0.3
    assert not np.allclose(trained.act(obs), expected)  # the policy reads its alpha

    paths = export(DeterministicActor(trained.model.policy, trained.obs_normalization, risk_input=True), tmp_path / "out")
    session = ort.InferenceSession(str(paths[0]))
    assert [entry.name for entry in session.get_inputs()] == ["obs", "alpha"]
    onnx = session.run(None, {"obs": obs["policy"], "alpha": np.full((3, 1), -0.3, np.float32)})[0]
    np.testing.assert_allclose(onnx, trained.act(obs), atol=1e-5)
    assert Deployment(str(paths[0]), alpha=0.2).run(5).steps == 5
    with pytest.raises(ValueError, match="is risk-conditioned: give its alpha"):
        Deployment(str(paths[0]))

    # the critic exported: the model's own quantiles, sorted, from raw observations at a chosen alpha
    critic = QuantileCritic(trained.model.policy, trained.obs_normalization, risk_input=True)
    critic_path = export(critic, tmp_path / "out", "critic")[0]
    session = ort.InferenceSession(str(critic_path))
    assert sorted(entry.name for entry in session.get_inputs()) == ["alpha", "critic", "policy"]
    feed = {"policy": obs["policy"], "critic": obs["critic"], "alpha": np.full((3, 1), 0.1, np.float32)}
    normalized = env.normalize_obs(append_alpha(obs, np.full(3, 0.1, np.float32)))
    with th.no_grad():
        expected = model.policy.predict_quantiles(model.policy.obs_to_tensor(normalized)[0]).sort(dim=-1).values.numpy()
    np.testing.assert_allclose(session.run(None, feed)[0], expected, atol=1e-5)

    # --alpha cv: each step the critic reads the alpha of the step before, and the policy acts at the rule's alpha
    critic_alphas, rule_outputs, policy_alphas = [], [], []
    deployment = Deployment(str(paths[0]), alpha=0.0, critic_path=str(critic_path), alpha_rule=OnlineRiskRule())
    onnx_critic, onnx_policy = deployment.critic, deployment.policy

    def critic_call(actor_obs: np.ndarray, privileged_obs: np.ndarray, alpha: float) -> np.ndarray:
        critic_alphas.append(alpha)
        return onnx_critic(actor_obs, privileged_obs, alpha)

    def rule(quantiles: np.ndarray) -> tuple[float, float]:
        rule_outputs.append(OnlineRiskRule()(quantiles))
        return rule_outputs[-1]

    deployment.critic, deployment.alpha_rule = critic_call, rule
    deployment.policy = lambda observation, alpha: policy_alphas.append(alpha) or onnx_policy(observation, alpha)
    report = deployment.run(6)
    assert critic_alphas[0] == 0.0 and critic_alphas[1:] == policy_alphas[:-1]
    assert policy_alphas == [alpha for alpha, _ in rule_outputs] and all(-0.2 <= a <= 0.0 for a in policy_alphas)
    assert report.alpha == (np.median(policy_alphas), min(policy_alphas), max(policy_alphas))
    assert "alpha from the critic's CV: median -0." in run_main("deploy_sim", str(paths[0]), "--alpha=cv", "--steps=5")

    options = [f"--model=RC={run}", "--n-envs=2", "--n-steps=5", "--randomization=off"]
    run_main("evaluate", *options, "--alpha=0.4", f"--out={tmp_path / 'e'}")
    rows = list(csv.DictReader((tmp_path / "e" / "results.csv").open()))
    assert {row["alpha"] for row in rows} == {"0.4"}
    with pytest.raises(SystemExit, match="--alpha"):
        run_main("evaluate", *options, f"--out={tmp_path / 'f'}")
    # and with the rule: each state's alpha from the critic's quantiles there, the critic reading alpha 0
    trained.alpha, trained.alpha_rule = None, OnlineRiskRule()
    with th.no_grad():
        neutral = model.policy.obs_to_tensor(env.normalize_obs(append_alpha(obs, np.zeros(3, np.float32))))[0]
        rule_alphas = np.array([OnlineRiskRule()(row)[0] for row in model.policy.predict_quantiles(neutral).numpy()])
    expected = model.predict(env.normalize_obs(append_alpha(obs, rule_alphas.astype(np.float32))), deterministic=True)[0]
    np.testing.assert_allclose(trained.act(obs), expected, atol=1e-6)
    np.testing.assert_allclose(trained.rule_alphas, rule_alphas, atol=1e-6)
    assert len(set(np.round(rule_alphas, 6))) == 3  # one alpha per state
    # several alphas: each a row of its own, and the trade-off drawn
    printed = run_main("evaluate", *options, "--alpha", "-0.3", "0.5", "cv", f"--out={tmp_path / 'g'}")
    assert "RC (alpha=cv) = " in printed and "--alpha cv set alpha median -0." in printed
    rows = list(csv.DictReader((tmp_path / "g" / "results.csv").open()))
    assert {(row["method"], row["alpha"]) for row in rows} == {
        ("RC (alpha=-0.3)", "-0.3"),
        ("RC (alpha=0.5)", "0.5"),
        ("RC (alpha=cv)", "cv"),
    }
    report = (tmp_path / "g" / "tables.md").read_text()
    assert "| RC (alpha=0.5) |" in report and "The risk trade-off (randomization off)" in report
    assert "Trend against alpha, RC (Cochran-Armitage, its runs as strata" in report
    assert (tmp_path / "g" / "alpha_tradeoff.png").stat().st_size > 10_000
    # more episodes under the forearm force and the pushes only, said in the tables
    run_main("evaluate", *options, "--alpha", "0", "0.5", "--robustness-episodes=3", f"--out={tmp_path / 'h'}")
    rows = list(csv.DictReader((tmp_path / "h" / "results.csv").open()))
    episodes = {row["force"]: int(row["n_envs"]) for row in rows}
    assert episodes == {"none": 2, "forearm_10N": 3, "training_pushes": 3} | (
        {"official_go2": 2} if "official_go2" in episodes else {}
    )
    report = (tmp_path / "h" / "tables.md").read_text()
    assert report.count("; 3 episodes per run under the forearm force and the training pushes") == 2  # Table IV, trade-off
    with pytest.raises(SystemExit, match="--robustness-episodes 0 must be in"):
        run_main("evaluate", *options, "--alpha=0", "--robustness-episodes=0", f"--out={tmp_path / 'i'}")

    # the quick check of a run acts at a chosen alpha, and refuses to guess one
    assert f"| {run} | on vx=0.5 |" in run_main("check_run", str(run), "--alpha=0.4", "--n-envs=2", "--n-steps=5")
    with pytest.raises(SystemExit, match="check it at an --alpha"):
        run_main("check_run", str(run), "--n-envs=2", "--n-steps=5")

    # the stage-1 milestone, checked in training, spreads the episodes' alphas over the model's range
    seen_alphas = []
    observe = model.observe_with_alpha
    model.observe_with_alpha = lambda obs, alphas, statistics: seen_alphas.append(alphas) or observe(obs, alphas, statistics)
    milestone = HoldMilestone(n_episodes=3, seconds=0.1, target=3)
    milestone.init_callback(model)
    assert milestone.check() == 3  # from the upright stance a near-zero action holds a tenth of a second
    assert len(seen_alphas) == 5 and np.allclose(seen_alphas[0], [-0.3, 0.1, 0.5])
