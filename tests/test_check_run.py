"""scripts/check_run.py, the quick check that RESULTS.md's status table quotes: on the shipped PPO it reads what the
judge's env makes of the policy, and two checks from one seed meet the same episodes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent


def test_the_check_scores_the_shipped_ppo_like_the_judge(tmp_path: Path, capsys: pytest.CaptureFixture, script_module) -> None:
    """The shipped PPO stands up in about 0.2 s and holds every episode with the randomization off (RESULTS.md:
    1.00 / 1.00 at 32 x 1000 steps); a check that judged another env, or scored four legs, would miss that."""
    out = tmp_path / "checks.json"
    script_module("check_run").main(["models/ppo", "--n-envs", "4", "--n-steps", "150", "--json", str(out)])
    checks = json.loads(out.read_text())
    cells = checks["models/ppo"]
    assert list(cells) == ["off vx=0", "off vx=0.5", "on vx=0", "on vx=0.5"]
    for name in ("off vx=0", "off vx=0.5"):
        assert cells[name]["success_rate"] == 1.0, name
        assert cells[name]["stand_up_time_s"] < 0.5, name
        assert cells[name]["n_envs"] == 4 and cells[name]["n_steps"] == 150
    assert cells["on vx=0.5"]["target_vx"] == 0.5
    assert "| models/ppo | on vx=0.5 |" in capsys.readouterr().out


def test_checks_from_one_seed_meet_the_same_episodes(script_module) -> None:
    """Unlike scripts/evaluate.py's per-run seeds, the check's episodes depend on --seed alone, so that two checkpoints
    of one run are compared on the same draws: the same model checked twice scores the same to the last digit."""
    check = script_module("check_run").check_model
    first, again = (check("models/ppo", n_envs=3, n_steps=60, seed=11) for _ in range(2))
    assert first == again
    assert first != check("models/ppo", n_envs=3, n_steps=60, seed=12)


def test_the_check_refuses_an_empty_cell_count(script_module) -> None:
    with pytest.raises(SystemExit):
        script_module("check_run").main(["models/ppo", "--n-envs", "0"])
