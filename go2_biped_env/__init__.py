"""Go2Biped-v0: a Gymnasium MuJoCo environment of a Unitree Go2 walking on its hind legs."""

from gymnasium.envs.registration import register

from go2_biped_env.config import (CommandConfig, NoiseConfig, PerturbationConfig, RandomizationConfig,
                                  RewardConfig)
from go2_biped_env.go2_biped import Go2BipedEnv

__all__ = ["Go2BipedEnv", "CommandConfig", "NoiseConfig", "PerturbationConfig", "RandomizationConfig", "RewardConfig"]

register(id="Go2Biped-v0", entry_point="go2_biped_env.go2_biped:Go2BipedEnv", max_episode_steps=1000)
