"""Go2Biped-v0 with Stable-Baselines3 and rl_zoo3, for any algorithm: training callbacks (here) and the zoo's
experiment manager (:mod:`go2_biped_env.sb3.zoo`). The rest of go2_biped_env needs neither."""

from go2_biped_env.sb3.callbacks import (
    BalanceAssistCurriculum,
    CommandCurriculum,
    Go2TrainingCallback,
    HoldMilestone,
    RandomizationCurriculum,
)

__all__ = ["BalanceAssistCurriculum", "CommandCurriculum", "Go2TrainingCallback", "HoldMilestone", "RandomizationCurriculum"]
