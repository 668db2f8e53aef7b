!!python/object/apply:collections.OrderedDict
- - - alpha
    - 0.0
  - - batch_size
    - 384
  - - callback
    - - sb3_dppo.RiskAdaptiveCallback:
          alpha_0: 0.0
          alpha_T: -0.2
      - go2_zoo.Go2TrainingCallback
  - - clip_range
    - 0.2
  - - ent_coef
    - 0.0
  - - env_kwargs
    - privileged_obs: true
      task_version: 1
      upright_start_fraction: 0.5
  - - gae_lambda
    - 0.95
  - - gamma
    - 0.99
  - - learning_rate
    - 0.0001
  - - max_grad_norm
    - 1.0
  - - n_envs
    - 64
  - - n_epochs
    - 5
  - - n_quantiles
    - 64
  - - n_steps
    - 24
  - - n_timesteps
    - 20000000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': False}'
  - - policy
    - MultiInputPolicy
  - - policy_kwargs
    - dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]), activation_fn=nn.ELU,
      log_std_init=-1.8)
  - - quantile_loss
    - quantile
  - - risk_measure
    - wang
  - - target_kl
    - 0.02
  - - vf_coef
    - 1.0
