!!python/object/apply:collections.OrderedDict
- - - alpha
    - 0.0
  - - batch_size
    - 384
  - - callback
    - - sb3_dppo.RiskAdaptiveCallback:
          alpha_0: 0.0
          alpha_T: -0.2
          cv_reduction: mean
      - go2_biped_env.sb3.Go2TrainingCallback
      - sb3_dppo.EnvStages:
          stages:
          - callbacks:
            - go2_biped_env.sb3.BalanceAssistCurriculum:
                start_stiffness: 1000.0
                target_episode_s: 2.0
            - go2_biped_env.sb3.HoldMilestone:
                give_up_steps: 4000000
                give_up_steps_unassisted: 5000000
            env:
              command:
              - 0.0
              - 0.0
              - 0.0
              randomization:
                enabled: false
              upright_start_fraction: 1.0
            until: 5300000
          - callbacks:
            - go2_biped_env.sb3.CommandCurriculum:
                ramp_fraction: 0.5
                start_scale: 0.0
                total_timesteps: 30000000
            - go2_biped_env.sb3.BalanceAssistCurriculum:
                start_stiffness: 300.0
                target_episode_s: 2.0
            env:
              randomization:
                added_base_mass:
                - -0.5
                - 0.5
                gravity_offset:
                - 0.0
                - 0.0
            until: 20000000
          - callbacks:
            - go2_biped_env.sb3.RandomizationCurriculum:
                ramp_fraction: 1.0
                ramp_start: 20000000
                start_scale: 0.25
                total_timesteps: 22000000
            - go2_biped_env.sb3.BalanceAssistCurriculum:
                start_stiffness: 300.0
                target_episode_s: 2.0
            env:
              randomization: {}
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
    - 23000000.0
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
  - - vf_coef
    - 1.0
