"""The hind-leg stance can be balanced through the PD targets by full-state feedback, in a small region only."""

from __future__ import annotations

import numpy as np
import pytest

from go2_biped_env.balance_lqr import hold_time, loaded_stance, stance_lqr
from go2_biped_env.core import TaskSettings

SETTINGS = TaskSettings.from_kwargs()


@pytest.fixture(scope="module")
def model():
    return SETTINGS.compile_robot()


@pytest.fixture(scope="module")
def controller(model):
    return stance_lqr(model, SETTINGS)


def test_the_loaded_stance_sits_a_few_millimetres_into_the_floor(model) -> None:
    qpos = loaded_stance(model, SETTINGS.kp, base_height=0.5)
    assert 0.490 < qpos[2] < 0.4995  # the soft contacts and the PD joints give under 15 kg
    w, x, y, z = qpos[3:7]
    assert 2.0 * (x * z - w * y) > 0.99  # still vertical


def test_two_modes_topple_without_feedback(controller) -> None:
    # forward-back and sideways on the two point feet; e-folding in 0.2-0.4 s at 50 Hz
    assert len(controller.unstable_eigenvalues) == 2
    for eigenvalue in controller.unstable_eigenvalues:
        assert 0.2 < SETTINGS.control_dt / np.log(eigenvalue) < 0.4


def test_lqr_holds_the_stance_where_holding_the_targets_falls(model, controller) -> None:
    lqr = [hold_time(model, SETTINGS, controller, seed=seed) for seed in range(8)]
    open_loop = [hold_time(model, SETTINGS, controller, feedback=False, seed=seed) for seed in range(8)]
    assert sum(t == 10.0 for t in lqr) >= 6
    assert max(open_loop) < 2.0


def test_the_training_policies_exploration_noise_crashes_even_the_lqr(model, controller) -> None:
    # std 0.165 in action units is the YAML's initial policy std; the trained policies keep 0.09-0.12
    noisy = [hold_time(model, SETTINGS, controller, action_noise=0.165, seed=seed) for seed in range(4)]
    gentle = [hold_time(model, SETTINGS, controller, action_noise=0.02, seed=seed) for seed in range(4)]
    assert max(noisy) < 1.0 and sum(t == 10.0 for t in gentle) >= 3


def test_bad_weights_are_named(model) -> None:
    with pytest.raises(ValueError, match="control_weight=0"):
        stance_lqr(model, SETTINGS, control_weight=0)
