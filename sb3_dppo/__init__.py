"""Risk-aware distributional PPO (DPPO) for Stable-Baselines3."""

from sb3_dppo.common.branching import StartFrom
from sb3_dppo.common.callbacks import RiskAdaptiveCallback
from sb3_dppo.common.risk_conditioning import RiskConditionedVecEnv
from sb3_dppo.common.risk_measures import (
    RISK_MEASURES,
    CPWRiskMeasure,
    CVaRRiskMeasure,
    DistortionRiskMeasure,
    NeutralRiskMeasure,
    PowerRiskMeasure,
    WangRiskMeasure,
    distorted_expectation,
    get_risk_measure,
)
from sb3_dppo.common.stages import EnvStages
from sb3_dppo.dppo import DPPO
from sb3_dppo.dppo.policies import AsymmetricActorCriticPolicy
from sb3_dppo.ppo import PPO

__version__ = "0.1.0"

__all__ = [
    "DPPO",
    "PPO",
    "RISK_MEASURES",
    "AsymmetricActorCriticPolicy",
    "CPWRiskMeasure",
    "CVaRRiskMeasure",
    "DistortionRiskMeasure",
    "EnvStages",
    "NeutralRiskMeasure",
    "PowerRiskMeasure",
    "RiskAdaptiveCallback",
    "RiskConditionedVecEnv",
    "StartFrom",
    "WangRiskMeasure",
    "__version__",
    "distorted_expectation",
    "get_risk_measure",
]
