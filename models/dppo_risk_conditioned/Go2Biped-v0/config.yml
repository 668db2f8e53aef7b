!!python/object/apply:collections.OrderedDict
- - - alpha
    - 0.0
  - - alpha_range
    - - -0.3
      - 0.5
  - - batch_size
    - 384
  - - callback
    - - go2_biped_env.sb3.Go2TrainingCallback
      - sb3_dppo.StartFrom:
          model: models/dppo_adaptive
          verbose: 1
  - - clip_grad_separately
    - false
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
      randomization: {}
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
    - 8000000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': False}'
  - - policy
    - MultiInputPolicy
  - - policy_kwargs
    - dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]), activation_fn='sb3_dppo.common.activations.FastELU',
      log_std_init=-1.8, optimizer_kwargs=dict(eps=1e-5, fused=True))
  - - quantile_loss
    - quantile
  - - risk_measure
    - wang
  - - symmetry_augmentation
    - go2_biped_env.symmetry.mirror_batch
  - - target_kl
    - null
  - - target_mode
    - td_lambda
  - - vec_env_wrapper
    - - sb3_dppo.RiskConditionedVecEnv:
          alpha_range:
          - -0.3
          - 0.5
  - - vf_coef
    - 1.0
