!!python/object/apply:collections.OrderedDict
- - - algo
    - dppo
  - - conf_file
    - zoo_hyperparams/dppo_adaptive.yml
  - - device
    - auto
  - - env
    - Go2Biped-v0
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
  - - eval_env_kwargs
    - null
  - - eval_episodes
    - 5
  - - eval_freq
    - -1
  - - gym_packages
    - []
  - - hyperparams
    - callback:
      - sb3_dppo.RiskAdaptiveCallback:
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
  - - log_folder
    - runs/fc
  - - log_interval
    - -1
  - - max_total_trials
    - null
  - - n_eval_envs
    - 1
  - - n_evaluations
    - null
  - - n_jobs
    - 1
  - - n_startup_trials
    - 10
  - - n_timesteps
    - 12000000
  - - n_trials
    - 500
  - - no_optim_plots
    - false
  - - num_threads
    - 1
  - - optimization_log_path
    - null
  - - optimize_hyperparameters
    - false
  - - progress
    - false
  - - pruner
    - median
  - - sampler
    - tpe
  - - save_freq
    - 500000
  - - save_replay_buffer
    - false
  - - seed
    - 1
  - - storage
    - null
  - - study_name
    - null
  - - tensorboard_log
    - runs/fc/tb
  - - track
    - false
  - - trained_agent
    - runs/fc_src/rl_model_5297664_steps.zip
  - - trial_id
    - null
  - - truncate_last_trajectory
    - true
  - - uuid
    - false
  - - vec_env
    - dummy
  - - verbose
    - 1
  - - wandb_entity
    - null
  - - wandb_group
    - null
  - - wandb_project_name
    - sb3
  - - wandb_tags
    - []
