!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 384
  - - callback
    - - go2_biped_env.sb3.Go2TrainingCallback
      - go2_biped_env.sb3.RandomizationCurriculum:
          ramp_fraction: 1.0
          ramp_start: 20000000
          start_scale: 0.25
          total_timesteps: 22000000
      - go2_biped_env.sb3.BalanceAssistCurriculum:
          start_stiffness: 300.0
          target_episode_s: 2.0
  - - clip_grad_separately
    - true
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
  - - n_steps
    - 24
  - - n_timesteps
    - 3000000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': False}'
  - - policy
    - sb3_dppo.AsymmetricActorCriticPolicy
  - - policy_kwargs
    - dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]), activation_fn=nn.ELU,
      log_std_init=-1.8)
  - - symmetry_augmentation
    - go2_biped_env.symmetry.mirror_batch
  - - target_kl
    - null
  - - vf_coef
    - 1.0
