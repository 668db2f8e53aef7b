from sb3_dppo.ppo.ppo import PPO

__all__ = ["PPO"]
