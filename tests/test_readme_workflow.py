"""Every command of the README runs as written, in a user's order, on tiny budgets, and writes what the README says.

The README is the source. :func:`readme_commands` collects its commands: each line of its ```bash blocks (a line
ending in ``\\`` goes on on the next, ``#`` starts a comment; a block with a shell loop is one command) and each cell
of the ``command`` column of its tables, with the file names of that row's ``output`` column. Every command must be
claimed by exactly one step of :data:`WORKFLOW` (by a regular expression) or of :data:`NOT_RUN`, and every step must
claim one, so that a command added to, changed in or removed from the README fails here until the two agree.

The steps run in :data:`WORKFLOW`'s order, each in one folder shared by all (linking the checkout's ``scripts/``,
``zoo_hyperparams/``, ``models/`` and ``Makefile``, so that nothing is written into the checkout), with only these
changes to the README's text (:meth:`Workspace.argv`):

- interpreter: ``.venv/bin/python`` and a bare ``scripts/X.py`` (the tables' convention, which the README states) run
  with this test's Python, the checkout first on ``PYTHONPATH``; leading ``NAME=value`` words set the environment.
  ``make`` gets ``PY=`` this Python and skips its install step (``-o .venv/.installed``: nothing may download);
- placeholders, as the README defines them: ``RUN`` is the run folder of the train step; ``...`` is more of the same,
  so a ``,...`` and an option whose value is ``...`` or ends in ``=...`` are dropped; a choice ``a\\|b\\|c`` runs
  ``a``, and an optional ``[...]`` runs with it;
- budget: a step's options replace the command's own (with its one value) or are appended; for ``make``, they are
  the ``DEMO_*_ARGS`` variables that the README documents.

Each step then checks the files of its row's ``output`` column (they exist, are non-empty and of their type;
``<name>`` is the scenario run) and what its own command promises (printed tables, an MP4, the resumed steps).
The train step stops its run with SIGTERM after the first checkpoint, as a preemption would, so that the resume
step continues a run that was cut short. Not run (:data:`NOT_RUN`): ``make test`` (this suite), ``make lint`` (CI's
own step), and the grid and the Optuna workers, which tests/test_grid.py and tests/test_optuna_study.py run end to
end on tiny budgets. A step whose prerequisites (:data:`NEEDS`) did not pass is skipped.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from sb3_dppo.common.checkpoints import saved_timesteps
from sb3_dppo.run_folder import resume_arguments

slow = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: What the steps' folder links from the checkout.
LINKED = ("scripts", "zoo_hyperparams", "models", "Makefile")
TRAIN_STEPS = 1920  # 20 rollouts of 4 envs x 24 steps, checkpointed at every rollout
SHORT_VIDEO = {"--segment": ("0.5,0,0,0.2",), "--width": ("160",), "--height": ("120",)}

#: The workflow in a user's order: step -> (the regular expression that picks its README command, its budget).
WORKFLOW: dict[str, tuple[str, dict[str, tuple[str, ...]]]] = {
    "train": (
        r"^\.venv/bin/python scripts/train\.py --algo .* -f logs/dppo_adaptive ",
        {
            "-n": (str(TRAIN_STEPS),),
            "--save-freq": ("96",),
            "--hyperparams": ("n_envs:4", "batch_size:48", "policy_kwargs:dict(net_arch=[32])"),
        },
    ),
    "resume": (r"scripts/train\.py --resume", {}),
    "enjoy": (r"^scripts/train\.py enjoy", {"-n": ("30",), "--no-render": ()}),
    "zoo_video": (r"scripts/train\.py record_video", {"-n": ("10",)}),
    "video": (r"scripts/record_video\.py", SHORT_VIDEO),
    "tables": (r"^scripts/evaluate\.py --model", {"--n-envs": ("2",), "--n-steps": ("20",)}),
    "scenario": (r"^scripts/evaluate\.py --scenario", {"--n-episodes": ("2",), "--n-steps": ("20",)}),
    "learning_curves": (r"^scripts/plot_learning_curves\.py", {}),
    "keep_scalars": (r"^scripts/export_scalars\.py", {}),
    "keep_run": (r"^scripts/keep_run\.py", {}),
    "check_run": (r"^scripts/check_run\.py", {"--n-envs": ("2",), "--n-steps": ("20",)}),
    "uncertainty": (r"^scripts/plot_uncertainty\.py", {"--forces": ("20",), "--settle-s": ("0",), "--n-envs": ("2",)}),
    "export": (r"^scripts/export_policy\.py", {}),
    "deploy_sim": (r"^scripts/deploy_sim\.py", {"--steps": ("50",)}),
    "stance": (r"^scripts/stance_report\.py", {"--n-envs": ("2",), "--seconds": ("2.5",)}),
    "risk_sensitivity": (r"^scripts/risk_sensitivity\.py", {"--n-envs": ("2",), "--steps": ("20",)}),
    "balance_reference": (r"^scripts/stance_lqr\.py", {"--episodes": ("2",), "--seconds": ("2",)}),
    "benchmark": (
        r"^scripts/benchmark\.py",
        {"--n-envs": ("4",), "--seconds": ("0.2",), "--learn-steps": ("96",), "--anchor-steps": ("32",)},
    ),
    "rsl_rl": (r"^\.venv/bin/python scripts/train_rsl_rl\.py", {"-n": ("192",), "--n-envs": ("4",)}),
    "demo_train": (r"^make demo-train\b", {"DEMO_TRAIN_ARGS": ("--timesteps", "192", "--n-envs", "4")}),
    "shipped_tables": (r"^make tables\b", {"TABLES_ARGS": ("--n-envs", "2", "--n-steps", "20")}),
    "demo": (
        r"^make demo(\s|$)",
        {
            "DEMO_EVALUATE_ARGS": ("--n-envs", "2", "--n-steps", "20"),
            "DEMO_VIDEO_ARGS": tuple(word for option, values in SHORT_VIDEO.items() for word in (option, *values)),
        },
    ),
}
#: The steps that need earlier ones (the run that the train step writes, the exported policy).
NEEDS = {
    **{step: ("train",) for step in ("resume", "enjoy", "zoo_video", "video", "tables", "scenario", "learning_curves")},
    **{step: ("train",) for step in ("uncertainty", "export", "stance", "risk_sensitivity", "check_run")},
    **{step: ("resume",) for step in ("keep_scalars", "keep_run")},
    "deploy_sim": ("export",),
}
#: README commands this test does not run: regular expression -> why.
NOT_RUN = {
    r"^make test\b": "this suite",
    r"^make lint\b": "CI's own step, before the tests",
    r"scripts/grid\.py --seeds 1 2 3 --": "tests/test_grid.py runs the grid on Ray, tiny",
    r"scripts/grid\.py --methods dppo_adaptive ppo --seeds 1 2 --no-ray": "tests/test_grid.py runs it without Ray",
    r"scripts/grid\.py --methods dppo_adaptive --variant": "a variant axis: tests/test_grid.py's overrides",
    r"-f logs/grid/dppo_adaptive/seed_1\b": "what a grid run executes, as tests/test_grid.py checks",
    r"^for worker in": "tests/test_optuna_study.py: two workers on one journal-file study",
    r"-optimize --storage postgresql://": "needs a database server; the journal file's loop is the same command",
    r'pip install -e "\.\[gpu\]"': "installs; `make` installs the gpu extra, and nothing here may download",
    r"benchmark\.py --backend warp --device cuda:0": "needs a GPU; tests/test_warp_backend.py runs the backend on the CPU",
}


@dataclass(frozen=True)
class Command:
    """A command of the README, with the files its table row says it writes (none for a bash block)."""

    text: str
    outputs: tuple[str, ...] = ()


def _code_spans(text: str) -> list[str]:
    return re.findall(r"`([^`]+)`", text)


def readme_commands(readme: str) -> list[Command]:
    """The commands of the README's ```bash blocks and of its tables' ``command`` column, in the README's order."""
    commands: list[tuple[int, Command]] = []
    for block in re.finditer(r"^```bash\n(.*?)^```", readme, re.M | re.S):
        body = block.group(1).replace("\\\n", " ")
        if re.search(r"^\s*for\b", body, re.M):  # a loop, as one shell script
            commands.append((block.start(), Command(body.strip())))
        else:
            commands += [
                (block.start(), Command(re.sub(r"\s+", " ", line.strip()))) for line in body.splitlines() if line.strip()
            ]
    header: list[str] | None = None
    for match in re.finditer(r"^\|.*\|$", readme, re.M):
        cells = [cell.strip() for cell in re.split(r"(?<!\\)\|", match.group(0).strip("|"))]
        if "command" in cells:
            header = cells
        elif header is not None and len(cells) == len(header) and not set(cells[0]) <= set("-: "):
            (command,) = _code_spans(cells[header.index("command")])
            outputs = [span for span in _code_spans(cells[header.index("output")]) if re.fullmatch(r"\S+\.\w+", span)]
            commands.append((match.start(), Command(command.replace("\\|", "|"), tuple(outputs))))
        if header is not None and not readme[match.end() + 1 :].startswith("|"):
            header = None  # the table ends
    return [command for _, command in sorted(commands, key=lambda item: item[0])]


def claimed(command: Command) -> list[str]:
    """The steps (of :data:`WORKFLOW`) and :data:`NOT_RUN` entries whose expression matches ``command``."""
    patterns = {name: pattern for name, (pattern, _) in WORKFLOW.items()} | {pattern: pattern for pattern in NOT_RUN}
    return [name for name, pattern in patterns.items() if re.search(pattern, command.text)]


def check_file(path: Path) -> None:
    """``path`` exists, is not empty and, for the types the workflow writes, starts as its type does."""
    assert path.is_file() and path.stat().st_size > 0, f"{path} is missing or empty"
    head = path.read_bytes()[:16]
    if path.suffix == ".png":
        assert head.startswith(b"\x89PNG"), path
    elif path.suffix == ".mp4":
        assert head[4:8] == b"ftyp", path
    elif path.suffix == ".json":
        json.loads(path.read_text())


class Workspace:
    """The folder the workflow runs in, the README's commands by step, and which steps passed."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        for name in LINKED:
            (folder / name).symlink_to(ROOT / name)
        self.commands = {step: command for command in readme_commands(README.read_text()) for step in claimed(command)}
        self.passed: set[str] = set()
        self.env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}

    def command(self, step: str) -> Command:
        """The README command of a step; skips when a step it needs did not pass."""
        if missing := [name for name in NEEDS.get(step, ()) if name not in self.passed]:
            pytest.skip(f"needs the steps {missing}")
        return self.commands[step]

    @property
    def run_dir(self) -> Path:
        """``RUN``: the run folder the train command writes, ``<-f>/<algo>/<env>_1`` as rl_zoo3 lays it out."""
        words = shlex.split(self.commands["train"].text)
        option = {flag: words[words.index(flag) + 1] for flag in ("-f", "--algo", "--env")}
        return Path(option["-f"]) / option["--algo"] / f"{option['--env']}_1"

    def argv(self, step: str, text: str) -> tuple[list[str], dict[str, str]]:
        """The arguments and environment of a README command, as the module's docstring describes."""
        text = re.sub(r"\[([^\]]*)\]", r"\1", text)  # an optional part runs
        words = shlex.split(text, comments=True)
        env = dict(self.env)
        while re.fullmatch(r"[A-Z_]+=\S*", words[0]):
            name, value = words.pop(0).split("=", 1)
            env[name] = value
        words = [re.sub(r"\bRUN\b", str(self.run_dir), word).removesuffix(",...").split("|")[0] for word in words]
        kept: list[str] = []
        for word in words:
            if word == "..." or word.endswith("=..."):  # dropped, with its option
                if kept and kept[-1].startswith("-"):
                    kept.pop()
            else:
                kept.append(word)
        words = kept
        budget = WORKFLOW[step][1]
        if words[0] == "make":
            words = ["make", "-o", ".venv/.installed", f"PY={sys.executable}", *words[1:]]
            words += [f"{name}={shlex.join(values)}" for name, values in budget.items()]
        else:
            if words[0] == ".venv/bin/python":
                words = words[1:]
            words = [sys.executable, *words]
            for option, values in budget.items():
                if option in words:  # the README's own, with as many values
                    i = words.index(option)
                    del words[i : i + 1 + len(values)]
                words += [option, *values]
        return words, env

    def log(self, step: str) -> Path:
        """Where a step's command writes its stdout and stderr."""
        return self.folder / f"{step}.log"

    def start(self, step: str) -> subprocess.Popen:
        words, env = self.argv(step, self.command(step).text)
        with open(self.log(step), "w") as log:
            return subprocess.Popen(words, cwd=self.folder, env=env, stdout=log, stderr=subprocess.STDOUT)

    def finish(self, step: str, process: subprocess.Popen) -> str:
        """Waits for a step's command; asserts that it exited 0; its output."""
        process.wait(timeout=600)
        output = self.log(step).read_text()
        assert process.returncode == 0, f"{self.commands[step].text}\n{output[-4000:]}"
        return output

    def run(self, step: str, **names: str) -> str:
        """Runs a step's command to its end and returns its output; asserts that it exits 0 and writes the files of its
        row's ``output`` column, with ``<placeholder>`` as ``names`` gives."""
        output = self.finish(step, self.start(step))
        self.check_outputs(step, **names)
        return output

    def check_outputs(self, step: str, **names: str) -> None:
        for pattern in self.commands[step].outputs:
            for placeholder, value in names.items():
                pattern = pattern.replace(f"<{placeholder}>", value)
            paths = sorted(self.folder.glob(pattern))
            assert paths, f"{self.commands[step].text} wrote no {pattern}"
            for path in paths:
                check_file(path)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return Workspace(tmp_path_factory.mktemp("readme_workflow"))


def test_every_readme_command_is_one_step() -> None:
    commands = readme_commands(README.read_text())
    for command in commands:
        assert len(claimed(command)) == 1, f"README command {command.text!r} is claimed by {claimed(command)}"
    assert sorted(name for command in commands for name in claimed(command)) == sorted([*WORKFLOW, *NOT_RUN])


@slow
def test_train(work: Workspace) -> None:
    """The train command, stopped by SIGTERM after its first checkpoint: it saves and exits 0."""
    process = work.start("train")
    run_dir = work.folder / work.run_dir
    deadline = time.monotonic() + 600
    while not list(run_dir.glob("rl_model_*_steps.zip")) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert process.poll() is None, "the run ended before it could be stopped:\n" + work.log("train").read_text()[-4000:]
    process.send_signal(signal.SIGTERM)
    output = work.finish("train", process)
    stopped = saved_timesteps(run_dir / "Go2Biped-v0.zip")
    assert stopped is not None and 0 < stopped < TRAIN_STEPS, output[-4000:]
    assert json.loads((run_dir / "Go2Biped-v0" / "run.json").read_text())["total_timesteps"] == TRAIN_STEPS
    work.passed.add("train")


@slow
def test_resume(work: Workspace) -> None:
    output = work.run("resume")
    run_dir = work.folder / work.run_dir
    assert "Resuming" in output and saved_timesteps(run_dir / "Go2Biped-v0.zip") == TRAIN_STEPS
    assert sorted(path.name for path in run_dir.glob("*.monitor.csv")) == ["0.monitor.csv", "1.monitor.csv"]
    tensorboard = Path(json.loads((run_dir / "Go2Biped-v0" / "run.json").read_text())["tensorboard"])
    assert [path.name for path in (work.folder / tensorboard).parent.iterdir()] == [tensorboard.name]  # it went on
    work.passed.add("resume")


@slow
def test_enjoy(work: Workspace) -> None:
    output = work.run("enjoy")
    assert f"Loading {work.run_dir / 'Go2Biped-v0.zip'}" in output
    work.passed.add("enjoy")


@slow
def test_zoo_record_video(work: Workspace) -> None:
    """The zoo's recorder films a zoo-trained privileged-observation run (its env needs the run's settings)."""
    work.run("zoo_video")
    work.passed.add("zoo_video")


@slow
def test_record_video(work: Workspace) -> None:
    output = work.run("video")
    assert "wrote videos/go2_biped.mp4: 10 frames, 1 segments" in output
    work.passed.add("video")


@slow
def test_evaluate_tables(work: Workspace) -> None:
    output = work.run("tables")
    tables = (work.folder / "results" / "tables.md").read_text()
    assert "| Method | Success Rate ↑ | x_RMSE ↓ | y_RMSE ↓ |" in tables and "| DPPO_adaptive |" in tables
    assert tables in output  # printed too
    work.passed.add("tables")


@slow
def test_evaluate_scenario(work: Workspace) -> None:
    words = work.argv("scenario", work.command("scenario").text)[0]
    scenario = words[words.index("--scenario") + 1]
    output = work.run("scenario", name=scenario)
    table = (work.folder / "results" / f"scenario_{scenario}.md").read_text()
    assert "| DPPO_adaptive |" in table and table in output
    work.passed.add("scenario")


@slow
def test_plot_learning_curves(work: Workspace) -> None:
    work.run("learning_curves")
    work.passed.add("learning_curves")


@slow
def test_keep_a_run(work: Workspace) -> None:
    """The kept copy resumes where the run ended (nothing left: the run is done) and carries its whole curve."""
    last_step = int(re.search(r"bins of 50000 steps, to step (\d+)", work.run("keep_scalars")).group(1))
    assert TRAIN_STEPS - 96 <= last_step <= TRAIN_STEPS  # the resumed run's last rollout
    output = work.run("keep_run")
    assert f"at {TRAIN_STEPS} steps" in output
    curve = (work.folder / "kept/dppo_adaptive/Go2Biped-v0/scalars.csv").read_text().splitlines()
    assert {"step", "rollout/ep_rew_mean", "train/alpha"} <= set(curve[0].split(","))
    assert int(curve[-1].split(",")[0]) == last_step
    assert curve == (work.folder / "scalars.csv").read_text().splitlines()  # one folder: the same log both ways
    assert resume_arguments(work.folder / "kept/dppo_adaptive") is None  # the copy is the finished run
    work.passed.add("keep_run")


@slow
def test_check_run(work: Workspace) -> None:
    output = work.run("check_run")
    assert output.count(f"| {work.run_dir} |") == 4 and "| on vx=0.5 |" in output
    work.passed.add("check_run")


@slow
def test_plot_uncertainty(work: Workspace) -> None:
    work.run("uncertainty")
    assert len((work.folder / "fig7_uncertainty.csv").read_text().splitlines()) == 1 + 200  # 2 periods of 2 s at 50 Hz
    work.passed.add("uncertainty")


@slow
def test_export(work: Workspace) -> None:
    output = work.run("export")
    assert "input 'obs'" in output and "VecNormalize folded in" in output
    work.passed.add("export")


@slow
def test_deploy_sim(work: Workspace) -> None:
    output = work.run("deploy_sim")
    assert "50 control steps: policy latency median" in output
    work.passed.add("deploy_sim")


@slow
def test_risk_sensitivity(work: Workspace) -> None:
    output = work.run("risk_sensitivity")
    assert "20 steps x 2 envs (upright starts)" in output
    assert "alpha -0.20 against +0.00: values shift +" in output and "alpha +0.20 against +0.00: values shift -" in output
    work.passed.add("risk_sensitivity")


@slow
def test_stance_report(work: Workspace) -> None:
    output = work.run("stance")
    assert "episodes of 2.5 s at vx = 0.5 m/s" in output and "on the hind legs throughout" in output
    # a policy of a few thousand steps may crash every episode in the stand-up (task version 3 ends a fall back
    # onto the front legs); either way the report says what happened after it
    assert ("per upright step" in output) != ("every episode crashed within the first 2 s" in output)
    work.passed.add("stance")


def test_balance_reference(work: Workspace) -> None:
    output = work.run("balance_reference")
    assert "unstable modes per control step without feedback" in output
    assert "LQR, action noise 0.0: held 2 s in 2/2" in output  # the default joint noise: both held
    assert "PD targets held without feedback, action noise 0.0: held 2 s in 0/2" in output
    work.passed.add("balance_reference")


@slow
def test_benchmark(work: Workspace) -> None:
    output = work.run("benchmark")
    report = (work.folder / "BENCHMARKS.md").read_text()
    assert "| (f) DPPO learn() |" in report and report.strip() in output
    work.passed.add("benchmark")


@slow
def test_rsl_rl(work: Workspace) -> None:
    pytest.importorskip("rsl_rl")
    work.run("rsl_rl")
    run_dir = work.folder / "logs" / "rsl_rl" / "Go2Biped-v0_1"
    assert sorted(path.name for path in run_dir.glob("model_*.pt")) == ["model_0.pt", "model_1.pt"]  # 2 x 4 x 24 steps
    work.passed.add("rsl_rl")


@slow
def test_make_demo_train(work: Workspace) -> None:
    output = work.run("demo_train")
    assert "What the demo did" in output and "alpha: " in output
    assert saved_timesteps(work.folder / "runs/demo/dppo/Go2Biped-v0_1/Go2Biped-v0.zip") == 192
    work.passed.add("demo_train")


@slow
def test_make_demo(work: Workspace) -> None:
    output = work.run("demo")
    tables = (work.folder / "results" / "demo" / "tables.md").read_text()
    assert "| DPPO_adaptive (paper) |" in tables and tables in output
    check_file(work.folder / "videos" / "demo.mp4")
    work.passed.add("demo")


@slow
def test_make_tables(work: Workspace) -> None:
    output = work.run("shipped_tables")
    tables = (work.folder / "results" / "shipped" / "tables.md").read_text()
    for method in ("PPO", "DPPO_neutral", "DPPO_averse", "DPPO_adaptive"):  # every method that ships today
        assert f"| {method} |" in tables and f"| {method} (paper) |" in tables
    assert tables in output
    claim = tables.split("minus")[-1]
    assert "| DPPO_adaptive minus | ours [95 % interval] |" in tables and "| PPO | " in claim
    assert "| DPPO_neutral | " in claim and "| DPPO_averse | " in claim
