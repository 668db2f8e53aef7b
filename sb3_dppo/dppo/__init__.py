from sb3_dppo.dppo.dppo import DPPO
from sb3_dppo.dppo.policies import MlpPolicy, MultiInputPolicy

__all__ = ["DPPO", "MlpPolicy", "MultiInputPolicy"]
