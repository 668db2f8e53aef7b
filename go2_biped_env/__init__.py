"""Go2Biped-v0: a Gymnasium MuJoCo environment of a Unitree Go2 walking on its hind legs.

Also registers the loco-manipulation scenarios of :mod:`go2_biped_env.scenarios`, with Go2Biped-v0's
spaces: Go2BipedCart-v0 (cart pushing), Go2BipedProbe-v0 (obstacle probing) and Go2BipedPayload-v0.
"""

from gymnasium.envs.registration import register

from go2_biped_env.config import CommandConfig, NoiseConfig, PerturbationConfig, RandomizationConfig, RewardConfig
from go2_biped_env.go2_biped import Go2BipedEnv

__all__ = ["CommandConfig", "Go2BipedEnv", "NoiseConfig", "PerturbationConfig", "RandomizationConfig", "RewardConfig"]

register(
    id="Go2Biped-v0",
    entry_point="go2_biped_env.go2_biped:Go2BipedEnv",
    vector_entry_point="go2_biped_env.gym_vector:Go2BipedVectorEnv",
    max_episode_steps=1000,
)
register(id="Go2BipedCart-v0", entry_point="go2_biped_env.scenarios:CartPushEnv", max_episode_steps=1000)
register(id="Go2BipedProbe-v0", entry_point="go2_biped_env.scenarios:ObstacleProbeEnv", max_episode_steps=1000)
register(id="Go2BipedPayload-v0", entry_point="go2_biped_env.scenarios:PayloadEnv", max_episode_steps=1000)
