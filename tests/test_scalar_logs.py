"""sb3_dppo.common.scalar_logs and scripts/export_scalars.py: a run's curves kept as binned means in a CSV, read back
wherever a TensorBoard folder is, and joined with a later session's folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_dppo.common.scalar_logs import bin_scalars, read_scalars, write_scalars_csv

ROOT = Path(__file__).parent.parent


def _log(folder: Path, points: dict[str, dict[int, float]]) -> None:
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(folder)) as writer:
        for tag, values in points.items():
            for step, value in values.items():
                writer.add_scalar(tag, value, step)


def test_bins_hold_each_tags_mean_and_the_last_step_logged(tmp_path: Path) -> None:
    # bins of 10 steps: (0, 10], (10, 20], (20, 30]; "sparse" is logged in the second bin only
    _log(tmp_path / "tb", {"r": {4: 1.0, 10: 3.0, 11: 5.0, 17: 7.0, 23: 9.0}, "sparse": {15: 2.0}})
    out = tmp_path / "scalars.csv"
    assert write_scalars_csv(out, read_scalars(str(tmp_path / "tb")), bin_steps=10) == 3
    assert out.read_text().splitlines() == ["step,r,sparse", "10,2,", "17,6,2", "23,9,"]
    kept = read_scalars(str(out))
    assert kept["r"][0].tolist() == [10, 17, 23] and kept["r"][1].tolist() == [2.0, 6.0, 9.0]
    assert kept["sparse"][0].tolist() == [17] and kept["sparse"][1].tolist() == [2.0]
    assert read_scalars(str(out), ["r"], max_steps=20).keys() == {"r"}
    # binning a kept log again at the same width changes nothing
    again = tmp_path / "again.csv"
    write_scalars_csv(again, kept, bin_steps=10)
    assert again.read_text() == out.read_text()


def test_a_resumed_seed_joins_its_kept_log_with_the_new_folder(tmp_path: Path, run_main) -> None:
    _log(tmp_path / "session1", {"r": {step: float(step) for step in range(1, 31)}})
    kept = tmp_path / "scalars.csv"
    write_scalars_csv(kept, read_scalars(str(tmp_path / "session1")), bin_steps=10)
    # the resumed run starts again at step 25 (its last checkpoint) and takes over from there
    _log(tmp_path / "session2", {"r": {25: 100.0, 35: 200.0}})
    steps, values = read_scalars(f"{kept}+{tmp_path / 'session2'}")["r"]
    assert steps.tolist() == [10, 20, 25, 35] and values.tolist() == [5.5, 15.5, 100.0, 200.0]
    printed = run_main("export_scalars", f"{kept}+{tmp_path / 'session2'}", "--out", str(kept), "--bin-steps", "10")
    assert "1 scalars, 4 bins of 10 steps, to step 35" in printed
    assert kept.read_text().splitlines() == ["step,r", "10,5.5", "20,15.5", "25,100", "35,200"]


def test_bad_sources_and_bins_are_named(tmp_path: Path, script_module, capsys) -> None:
    with pytest.raises(FileNotFoundError, match="no TensorBoard run folder 'nowhere'"):
        read_scalars("nowhere")
    with pytest.raises(FileNotFoundError, match="no scalar log"):
        read_scalars(str(tmp_path / "gone.csv"))
    with pytest.raises(ValueError, match="got 0"):
        bin_scalars({"r": (np.array([1]), np.array([1.0]))}, 0)
    with pytest.raises(SystemExit) as refused:
        script_module("export_scalars").main([str(tmp_path), "--out", str(tmp_path / "x.csv")])
    assert refused.value.code == 2 and "holds no scalars" in capsys.readouterr().err
