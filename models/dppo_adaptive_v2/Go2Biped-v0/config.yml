!!python/object/apply:collections.OrderedDict
- - - alpha
    - 0.0
  - - batch_size
    - 384
  - - callback
    - - sb3_dppo.RiskAdaptiveCallback:
          alpha_0: 0.0
          alpha_T: -0.2
      - go2_biped_env.sb3.Go2TrainingCallback
      - go2_biped_env.sb3.CommandCurriculum:
          ramp_fraction: 0.5
          start_scale: 0.0
          total_timesteps: 30000000
      - go2_biped_env.sb3.BalanceAssistCurriculum:
          start_stiffness: 300.0
          target_episode_s: 2.0
  - - clip_range
    - 0.2
  - - critic_learning_rate
    - 0.001
  - - desired_kl
    - 0.01
  - - ent_coef
    - 0.0
  - - env_kwargs
    - init_joint_noise: 0.02
      privileged_obs: true
      randomization:
        added_base_mass: !!python/tuple
        - -0.5
        - 0.5
        gravity_offset: !!python/tuple
        - 0.0
        - 0.0
      task_version: 3
      upright_start_fraction: 0.5
      upright_start_pose: loaded_stance
  - - gae_lambda
    - 0.95
  - - gamma
    - 0.99
  - - learning_rate
    - 0.001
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
  - - symmetry_augmentation
    - go2_biped_env.symmetry.mirror_batch
  - - target_kl
    - null
  - - vf_coef
    - 1.0
