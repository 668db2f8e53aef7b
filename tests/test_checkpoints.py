"""Training that survives being killed: atomic checkpoints, SIGTERM saves, ``--resume`` from the newest one."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tqdm import tqdm

from sb3_dppo import DPPO
from sb3_dppo.common.checkpoints import (
    AtomicCheckpointCallback,
    SigtermStop,
    atomic_write,
    checkpoints,
    newest_complete_checkpoint,
    saved_timesteps,
    stop_on_sigterm,
)
from sb3_dppo.common.scalar_logs import read_scalars
from sb3_dppo.run_folder import keep_run, resume_arguments, run_gave_up

ROOT = Path(__file__).resolve().parent.parent
# 4 envs x 24 steps a rollout, a checkpoint every rollout, small nets.
TINY = [
    "--algo",
    "dppo",
    "--env",
    "Go2Biped-v0",
    "--conf-file",
    str(ROOT / "zoo_hyperparams/dppo_adaptive.yml"),
    "--seed",
    "0",
    "--eval-freq",
    "-1",
    "--save-freq",
    "96",
    "--hyperparams",
    "n_envs:4",
    "batch_size:48",
    "policy_kwargs:dict(net_arch=[32])",
]


def _fake_checkpoint(folder: Path, steps: int, stats: bool = True) -> None:
    (folder / f"rl_model_{steps}_steps.zip").write_bytes(b"")
    if stats:
        (folder / f"rl_model_vecnormalize_{steps}_steps.pkl").write_bytes(b"")


def test_checkpoints_are_ordered_by_step_number_not_by_name(tmp_path: Path) -> None:
    for steps in (98304, 147456, 1000):
        _fake_checkpoint(tmp_path, steps)
    assert [c.steps for c in checkpoints(tmp_path)] == [1000, 98304, 147456]
    assert sorted(p.name for p in tmp_path.glob("*.zip"))[-1] == "rl_model_98304_steps.zip"  # what name order picks


def test_an_interrupted_write_leaves_the_old_file_and_no_partial_one(tmp_path: Path) -> None:
    target = tmp_path / "model.zip"
    target.write_text("old")

    def half_then_killed(path: str) -> None:
        Path(path).write_text("half of the ne")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(half_then_killed, target)
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]
    atomic_write(lambda path: Path(path).write_text("new"), target)
    assert target.read_text() == "new" and list(tmp_path.iterdir()) == [target]


def test_callback_writes_complete_pairs_and_keeps_the_newest_k(tmp_path: Path) -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(make_vec_env("CartPole-v1", n_envs=2, seed=0))
    model = DPPO("MlpPolicy", env, n_steps=16, batch_size=32, n_epochs=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    callback = AtomicCheckpointCallback(16, str(tmp_path), save_vecnormalize=True, keep_last=2)
    model.learn(32 * 5, callback=callback)
    kept = checkpoints(tmp_path)
    assert [c.steps for c in kept] == [128, 160] and all(c.vecnormalize is not None for c in kept)
    pickle_free = [f"rl_model_{c.steps}_steps.{suffix}" for c in kept for suffix in ("safetensors", "json")]
    pickle_free += [f"rl_model_vecnormalize_{c.steps}_steps.json" for c in kept]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [c.model.name for c in kept] + [c.vecnormalize.name for c in kept] + pickle_free
    )
    # the model of a pair whose statistics went missing is not complete
    kept[-1].vecnormalize.unlink()
    assert newest_complete_checkpoint(tmp_path, with_vecnormalize=True).steps == 128
    assert newest_complete_checkpoint(tmp_path, with_vecnormalize=False).steps == 160
    kept[-1].model.write_bytes(kept[-1].model.read_bytes()[:100])  # truncated
    assert newest_complete_checkpoint(tmp_path, with_vecnormalize=False).steps == 128
    with pytest.raises(ValueError, match="keep_last=0"):
        AtomicCheckpointCallback(16, str(tmp_path), keep_last=0)


_SLOW_SAVE = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from stable_baselines3.common.env_util import make_vec_env
    from sb3_dppo import DPPO
    from sb3_dppo.common.checkpoints import AtomicCheckpointCallback

    model = DPPO("MlpPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=16, batch_size=32, n_epochs=1,
                 policy_kwargs=dict(net_arch=[8]), seed=0)
    callback = AtomicCheckpointCallback(16, sys.argv[1])
    model.learn(64, callback=callback)  # two complete checkpoints, at 32 and 64 steps
    save = model.save

    def slow_save(path, *args, **kwargs):  # half a zip on disk, then the kill comes
        save(path, *args, **kwargs)
        Path(path).write_bytes(Path(path).read_bytes()[:200])
        print("saving", flush=True)
        time.sleep(60)

    model.save = slow_save
    model.learn(64, callback=callback, reset_num_timesteps=False)
""")


def test_sigkill_during_a_save_keeps_the_previous_checkpoint(tmp_path: Path) -> None:
    script = tmp_path / "slow_save.py"
    script.write_text(_SLOW_SAVE)
    folder = tmp_path / "ckpt"
    process = subprocess.Popen([sys.executable, str(script), str(folder)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert process.stdout.readline().strip() == "saving"
    process.kill()
    process.wait(timeout=30)
    assert [c.steps for c in checkpoints(folder)] == [32, 64]  # the partial file never got a checkpoint's name
    newest = newest_complete_checkpoint(folder, with_vecnormalize=False)
    assert newest.steps == 64 and DPPO.load(newest.model).num_timesteps == 64


def _train(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "train.py"), *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_for_checkpoints(run_dir: Path, count: int, process: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while len(checkpoints(run_dir)) < count:
        assert process.poll() is None, process.stdout.read()[-3000:]
        assert time.monotonic() < deadline, f"no {count} checkpoints in {run_dir} after {timeout} s"
        time.sleep(0.05)


def _finish(process: subprocess.Popen) -> str:
    output = process.communicate(timeout=300)[0]
    assert process.returncode == 0, output[-3000:]
    return output


class _SigtermInsideTqdmsLock(BaseCallback):
    """Sends this process SIGTERM at env step ``at_step`` while it holds tqdm's lock, where the progress bar's writes
    hold it: an exception from the handler there once turned the stop into a crash."""

    def __init__(self, at_step: int) -> None:
        super().__init__()
        self.at_step = at_step

    def _on_step(self) -> bool:
        if self.n_calls == self.at_step:
            with tqdm.get_lock():
                os.kill(os.getpid(), signal.SIGTERM)
        return True


@pytest.fixture
def sigterm_handler_restored():
    previous = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, previous)
    SigtermStop.running = SigtermStop.stop_requested = False


def test_sigterm_in_learn_ends_it_after_that_rollout_and_raises_nothing(sigterm_handler_restored) -> None:
    model = DPPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, policy_kwargs=dict(net_arch=[8]), seed=0)
    stop_on_sigterm()
    updates = []
    model.train = lambda: updates.append(model.num_timesteps)  # record the updates, skip their cost
    model.learn(10_000, callback=[_SigtermInsideTqdmsLock(at_step=40), SigtermStop()])
    # the signal came at step 40, in the second rollout: that rollout and its update end, and nothing after them
    # (the old handler raised KeyboardInterrupt from inside tqdm's lock)
    assert model.num_timesteps == 64 and updates == [32, 64]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN  # a second SIGTERM cannot cut the save short
    assert not SigtermStop.running
    stop_on_sigterm()  # outside learn() (setting up, an Optuna trial), SIGTERM interrupts as Ctrl-C does
    with pytest.raises(KeyboardInterrupt, match="signal 15"):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)


@pytest.mark.slow
def test_sigterm_saves_and_resume_continues_the_run(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    # --env-kwargs without task_version: the run records the version it trains on all the same
    process = _train(
        *TINY,
        "-n",
        "960",
        "-f",
        str(logs),
        "--tensorboard-log",
        str(logs / "tb"),
        "--env-kwargs",
        "privileged_obs:True",
        "upright_start_fraction:0.5",
    )
    run_dir = logs / "dppo" / "Go2Biped-v0_1"
    _wait_for_checkpoints(run_dir, 2, process)
    start = time.monotonic()
    process.send_signal(signal.SIGTERM)
    _finish(process)
    assert time.monotonic() - start < 30
    stopped = DPPO.load(run_dir / "Go2Biped-v0.zip")
    assert 192 <= stopped.num_timesteps < 960 and stopped.alpha < 0.0  # alpha left alpha_0 = 0
    assert (run_dir / "Go2Biped-v0" / "vecnormalize.pkl").is_file()
    assert newest_complete_checkpoint(run_dir, with_vecnormalize=True).steps == stopped.num_timesteps  # a tagged pair
    for record in ("config.yml", "args.yml"):
        assert yaml.unsafe_load((run_dir / "Go2Biped-v0" / record).read_text())["env_kwargs"]["task_version"] == 3
    # another run of the same algorithm starts meanwhile, in the same TensorBoard folder (DPPO_2)
    _finish(_train(*TINY, "-n", "96", "-f", str(logs), "--tensorboard-log", str(logs / "tb")))

    output = _finish(_train("--resume", str(run_dir), "--keep-checkpoints", "3"))
    assert f"-n {960 - stopped.num_timesteps}" in (run_dir / "Go2Biped-v0" / "command.txt").read_text()
    assert not list((run_dir / "Go2Biped-v0").glob("config_from_*"))  # the same YAML: nothing changed to record
    assert f"rl_model_{stopped.num_timesteps}_steps.zip" in output  # it continued from the newest complete pair
    finished = DPPO.load(run_dir / "Go2Biped-v0.zip")
    assert finished.num_timesteps == 960  # SIGTERM ends a rollout, so T - stopped is whole rollouts of 4 x 24
    assert len(checkpoints(run_dir)) == 3  # the disk stays bounded
    assert yaml.unsafe_load((run_dir / "Go2Biped-v0" / "args.yml").read_text())["n_timesteps"] == 960
    assert sorted(p.name for p in run_dir.glob("*.monitor.csv")) == ["0.monitor.csv", "1.monitor.csv"]
    assert sorted(p.name for p in (logs / "tb" / "Go2Biped-v0").iterdir()) == ["DPPO_1", "DPPO_2"]
    other = EventAccumulator(str(logs / "tb" / "Go2Biped-v0" / "DPPO_2"))
    other.Reload()
    assert max(event.step for event in other.Scalars("train/alpha")) <= 96  # the resume went on in its own run
    events = EventAccumulator(str(logs / "tb" / "Go2Biped-v0" / "DPPO_1"))
    events.Reload()
    steps = [event.step for event in events.Scalars("train/alpha")]
    assert steps == sorted(steps) and steps[-1] >= 864 and any(step <= stopped.num_timesteps for step in steps)
    # after the resume, alpha follows eq. (8) with t counted from the start and the first run's T = 960
    cvs = {event.step: event.value for event in events.Scalars("train/cv")}
    resumed = [(e.step, e.value) for e in events.Scalars("train/alpha") if e.step > stopped.num_timesteps]
    assert resumed
    for step, alpha in resumed:
        assert alpha == pytest.approx(0.2 * np.exp(-(step / 960) / cvs[step]) - 0.2, abs=1e-5)
    assert _finish(_train("--resume", str(run_dir))).strip().endswith("nothing to resume")
    # the run kept for a later session: its final save, and its curve over both processes in 50-step bins
    kept = tmp_path / "kept"
    assert keep_run(run_dir, kept, bin_steps=50).steps == finished.num_timesteps
    alpha_steps = read_scalars(str(kept / "Go2Biped-v0" / "scalars.csv"), ["train/alpha"])["train/alpha"][0]
    assert alpha_steps[0] <= stopped.num_timesteps and alpha_steps[-1] >= 864


@pytest.mark.slow
def test_sigkill_at_random_moments_loses_at_most_one_checkpoint_interval(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    run_dir = logs / "dppo" / "Go2Biped-v0_1"
    rng = np.random.default_rng(0)
    process = _train(*TINY, "-n", "4800", "-f", str(logs), "--tensorboard-log", str(logs / "tb"), "--keep-checkpoints", "0")
    newest = 0
    for _ in range(3):
        _wait_for_checkpoints(run_dir, len(checkpoints(run_dir)) + 1, process)
        time.sleep(rng.uniform(0.0, 1.0))  # mid-rollout, mid-update or mid-save
        complete_before = newest_complete_checkpoint(run_dir, with_vecnormalize=True).steps
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
        found = newest_complete_checkpoint(run_dir, with_vecnormalize=True)
        assert found.steps >= complete_before >= newest  # nothing complete is lost, and the run went on
        assert saved_timesteps(found.model) == found.steps
        with open(found.vecnormalize, "rb") as f:
            assert pickle.load(f).obs_rms["policy"].count > 1
        newest = found.steps
        process = _train("--resume", str(run_dir), "--keep-checkpoints", "0")
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    assert newest >= 3 * 96
    assert os.path.isfile(run_dir / "Go2Biped-v0" / "args.yml")


def _fake_run(
    folder: Path, n_timesteps: int, trained_agent: str = "", record: dict | None = None, gave_up: dict | None = None
) -> Path:
    params = folder / "Go2Biped-v0"
    params.mkdir(parents=True)
    (params / "args.yml").write_text(
        yaml.dump(
            {"algo": "dppo", "env": "Go2Biped-v0", "n_timesteps": n_timesteps, "trained_agent": trained_agent, "seed": 1}
        )
    )
    (params / "config.yml").write_text(yaml.dump({"n_timesteps": 960.0, "normalize": True}))
    if record is not None:
        (params / "run.json").write_text(json.dumps(record))
    with zipfile.ZipFile(folder / "rl_model_100_steps.zip", "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": 100, **({"gave_up": gave_up} if gave_up else {})}))
    (folder / "rl_model_vecnormalize_100_steps.pkl").write_bytes(pickle.dumps({"stats": 1}))
    return folder


def test_resume_finds_the_total_steps_of_any_run(tmp_path: Path) -> None:
    def steps_left(run: Path) -> str:
        argv = resume_arguments(run)
        return argv[argv.index("-n") + 1]

    assert steps_left(_fake_run(tmp_path / "recorded", -1, record={"total_timesteps": 500})) == "400"
    assert steps_left(_fake_run(tmp_path / "yaml_total", -1)) == "860"  # no -n: the YAML's 960
    assert steps_left(_fake_run(tmp_path / "cli_total", 300)) == "200"
    with pytest.raises(ValueError, match="total steps are unknown"):
        resume_arguments(_fake_run(tmp_path / "warm_start", 300, trained_agent="old.zip"))
    assert resume_arguments(_fake_run(tmp_path / "done", -1, record={"total_timesteps": 100})) is None
    assert run_gave_up(tmp_path / "done") is None and run_gave_up(tmp_path / "recorded") is None


def _log_scalars(folder: Path, steps: range) -> None:
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(folder)) as writer:
        for step in steps:
            writer.add_scalar("r", float(step), step)


def test_a_kept_run_resumes_from_its_copy_and_keeps_its_whole_curve(tmp_path: Path) -> None:
    """Session 1 trains to step 100 and is kept; its disk goes, TensorBoard folder and all. Session 2 resumes from
    the copy, trains to 200 in the same TensorBoard folder, and is kept again: the copy's curve spans both sessions."""
    tb = tmp_path / "tb" / "DPPO_1"
    run = _fake_run(tmp_path / "session1", -1, record={"total_timesteps": 500, "tensorboard": str(tb)})
    _log_scalars(tb, range(1, 101))
    kept = tmp_path / "kept"
    assert keep_run(run, kept, bin_steps=50).steps == 100
    assert sorted(p.name for p in (kept / "Go2Biped-v0").iterdir()) == [
        "args.yml", "config.yml", "run.json", "scalars.csv", "vecnormalize.pkl"
    ]  # fmt: skip
    assert (kept / "Go2Biped-v0.zip").read_bytes() == (run / "rl_model_100_steps.zip").read_bytes()
    argv = resume_arguments(kept)  # the copy resumes where the run was, to the recorded total
    assert argv[argv.index("-n") + 1] == "400" and argv[argv.index("-i") + 1] == str(kept / "Go2Biped-v0.zip")

    shutil.rmtree(run)
    shutil.rmtree(tb)
    resumed = tmp_path / "session2"
    shutil.copytree(kept, resumed)
    _log_scalars(tb, range(101, 201))  # the resumed run goes on in its recorded folder, from step 101
    with zipfile.ZipFile(resumed / "rl_model_200_steps.zip", "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": 200}))
    (resumed / "rl_model_vecnormalize_200_steps.pkl").write_bytes(pickle.dumps({"stats": 2}))
    assert keep_run(resumed, kept, bin_steps=50).steps == 200
    steps, values = read_scalars(str(kept / "Go2Biped-v0" / "scalars.csv"))["r"]
    assert steps.tolist() == [50, 100, 150, 200]  # bins of 50 steps: two kept from session 1, two from session 2
    assert values.tolist() == [25.5, 75.5, 125.5, 175.5]


def test_a_run_that_gave_up_is_over_for_resume_and_the_grid(tmp_path: Path) -> None:
    from sb3_dppo.grid import GridRun, Method, State, run_state

    gave_up = {"reason": "stage-1 milestone missed", "steps": 100, "wall_s": 1.0, "best_held": 0}
    folder = tmp_path / "dppo_adaptive" / "seed_2"
    run = GridRun("dppo_adaptive", Method("dppo_adaptive", Path("dppo_adaptive.yml"), "dppo"), 2, "Go2Biped-v0", folder)
    _fake_run(run.run_dir, -1, record={"total_timesteps": 500}, gave_up=gave_up)
    assert resume_arguments(run.run_dir) is None  # 400 steps short of its total, and over
    assert run_gave_up(run.run_dir) == gave_up and run_state(run) is State.GAVE_UP
    shorter = GridRun("ppo", Method("ppo", Path("ppo.yml"), "ppo"), 1, "Go2Biped-v0", tmp_path / "ppo" / "seed_1")
    _fake_run(shorter.run_dir, -1, record={"total_timesteps": 500})
    assert run_state(shorter) is State.CUT_SHORT
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), "--resume", str(run.run_dir)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "gave up at 100 steps (stage-1 milestone missed); nothing to resume" in result.stdout


def test_continuing_widens_the_statistics_of_entries_that_never_varied() -> None:
    from gymnasium.envs.classic_control import PendulumEnv
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from go2_biped_env.vec_env import make_go2_vec_env
    from sb3_dppo.common.stages import widen_constant_statistics

    box = VecNormalize(DummyVecEnv([PendulumEnv]))
    box.obs_rms.mean[:], box.obs_rms.var[:] = [0.5, 0.0, 1.0], [0.0, 4.0, 1e-7]
    assert widen_constant_statistics(box) == {"": [0, 2]}
    assert box.obs_rms.var == pytest.approx([1.0, 4.0, 1.0])
    # an entry that begins to vary passes unscaled instead of clipped at 10; one that stays constant stays 0
    assert box.normalize_obs(np.array([0.8, 2.0, 1.0])) == pytest.approx([0.3, 1.0, 0.0], abs=1e-6)

    batched = VecNormalize(make_go2_vec_env(2, seed=0, privileged_obs=True, command=(0.0, 0.0, 0.0)))
    batched.reset()
    for _ in range(100):  # the prior variance (1 at a count of 1e-4) fades below min_var
        batched.step(np.zeros((2, 12)))
    policy_before = batched.obs_rms["policy"].var.copy()
    widened = widen_constant_statistics(batched)
    assert 27 in widened["policy"] and 0 not in widened["policy"]  # the fixed command's vx; a joint angle varied
    assert batched.obs_rms["policy"].var[widened["policy"]] == pytest.approx(1.0)
    unchanged = np.setdiff1d(np.arange(policy_before.size), widened["policy"])
    assert batched.obs_rms["policy"].var[unchanged] == pytest.approx(policy_before[unchanged])
    with pytest.raises(ValueError, match="min_var=0"):
        widen_constant_statistics(batched, min_var=0)
