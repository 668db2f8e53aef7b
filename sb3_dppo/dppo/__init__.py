from sb3_dppo.dppo.dppo import DPPO
from sb3_dppo.dppo.policies import CnnPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["DPPO", "CnnPolicy", "MlpPolicy", "MultiInputPolicy"]
