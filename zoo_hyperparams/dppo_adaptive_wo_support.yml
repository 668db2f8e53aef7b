# DPPO_adaptive_w/o_support: the Support Polygon reward removed (paper Fig. 4)
# rl_zoo3 hyperparameters for Go2Biped-v0: python scripts/train.py --algo dppo --env Go2Biped-v0 --conf-file zoo_hyperparams/dppo_adaptive_wo_support.yml
# Every method of the paper's Table I shares every hyperparameter that applies (paper, section V);
# tests/test_experiments.py checks it. Sources: [paper] arXiv 2507.20382, [wtw] walk-these-ways, [ours] CPU tuning.
Go2Biped-v0:
  n_envs: 64                      # [ours] one batched Go2BipedVecEnv (the paper: 4000 envs on a GPU)
  n_timesteps: !!float 2.3e7      # [ours] CPU budget: 20 M steps and stage 3's 3 M; the paper uses 4000 x 24 x 20k = 1.9e9
  env_kwargs:
    task_version: 3               # [ours] the task's revision (go2_biped_env.core.TASK_REVISIONS); recorded so that the run evaluates as trained
    privileged_obs: true          # [paper] asymmetric actor-critic: the critic also reads the privileged "critic" key
    upright_start_fraction: 0.5   # [ours] curriculum: about half the training envs start every episode on the hind legs (evaluation: none)
    upright_start_pose: loaded_stance  # [ours] upright starts at the balanced stance at rest under load
    init_joint_noise: 0.02        # [ours] small joint noise at the starts, so that the loaded stance stays balanced
    reward_scales:
      support_polygon: 0.0        # [paper] ablation
  normalize: "{'norm_obs': True, 'norm_reward': False}"  # [ours] raw rewards keep the CV in return units
  n_steps: 24                     # [wtw] steps per env per iteration
  batch_size: 384                 # [wtw] 4 minibatches of 64 x 24
  n_epochs: 5                     # [wtw]
  learning_rate: !!float 1e-3     # [wtw] the KL-adaptive rate's start; the rule then sets the actor's rate in [1e-5, 1e-2]
  desired_kl: 0.01                # [wtw] x1.5 / /1.5 when the KL is below half / above twice this (RESULTS.md: issue 13)
  critic_learning_rate: !!float 1e-3  # [ours] the critic's own fixed rate: the KL rule pins the actor's at our std 0.165
  target_kl: null                 # [wtw] no early stop: all 5 epochs (0.02 stopped 99 % of the updates after about one)
  symmetry_augmentation: go2_biped_env.symmetry.mirror_batch  # [rsl_rl] each minibatch trains with its left-right mirror
  gamma: 0.99                     # [wtw]
  gae_lambda: 0.95                # [wtw]
  clip_range: 0.2                 # [wtw]
  ent_coef: 0.0                   # [ours] SB3 default; wtw's 0.01 drove the policy std from 0.17 to 0.81 in 2.5M steps here
  vf_coef: 1.0                    # [wtw]
  max_grad_norm: 1.0              # [wtw]
  clip_grad_separately: false     # [ours] one norm over both nets, session 10's; issue 36's two norms: see target_mode (RESULTS.md, session 15)
  policy_kwargs: "dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]), activation_fn='sb3_dppo.common.activations.FastELU', log_std_init=-1.8, optimizer_kwargs=dict(eps=1e-5, fused=True))"
                                  # [paper] nets, [wtw] ELU (torch's, in half its CPU time), [ours] Adam with SB3's eps in one fused kernel
                                  # (issue 32; sessions 1-16 ran nn.ELU and the unfused Adam, the same maths); [ours] std 0.165 x action scale 1.5 rad = 0.25 rad, wtw's effective exploration
  policy: MultiInputPolicy        # sb3_dppo's asymmetric quantile actor-critic
  n_quantiles: 64                 # [paper]
  risk_measure: wang              # [paper] Wang's distortion
  quantile_loss: quantile         # [paper] eq. (3), plain quantile regression
  target_mode: td_lambda          # [ours] session 10's, with its mean CV and one norm: stage 1's assist reached 0 in 3 of 4 seeds by
                                  # 2.5 M; with issue 36's SR(lambda), median CV and two norms in 0 of 1 by 5.3 M (RESULTS.md,
                                  # session 15). SR(lambda)'s spread is calibrated, TD(lambda)'s 27 % narrow (issue 36)
  alpha: 0.0                      # [paper] alpha_0; the callback schedules it
  callback:
    - sb3_dppo.RiskAdaptiveCallback:
        alpha_0: 0.0              # [paper]
        alpha_T: -0.2             # [paper]
        cv_reduction: mean        # [paper] "average over batch" of CV, session 10's (the median, robust to mu near 0: issue 36)
    - go2_biped_env.sb3.Go2TrainingCallback
    - sb3_dppo.EnvStages:         # [ours] the recipe's three stages (RESULTS.md, sessions 10 and 15), on top of env_kwargs
        stages:
          - until: 5300000        # stage 1, pure balance: upright starts at zero command, randomization off
            env:
              upright_start_fraction: 1.0
              command: [0.0, 0.0, 0.0]
              randomization: {enabled: false}
            callbacks:
              - go2_biped_env.sb3.BalanceAssistCurriculum: {start_stiffness: 1000.0, target_episode_s: 2.0}
              - go2_biped_env.sb3.HoldMilestone:  # every 0.5 M, 32 upright starts for 20 s; none held by 4 M:
                  give_up_steps: 4000000          # the seed gives up (stage 1's lottery, RESULTS.md, session 16),
                  give_up_steps_unassisted: 5000000  # or by 5 M once it needs no assist (late, not stuck: session 22)
          - until: 20000000       # stage 2, the full task: the gravity offset off, the added base mass narrowed
            env:
              randomization: {gravity_offset: [0.0, 0.0], added_base_mass: [-0.5, 0.5]}
            callbacks:            # the command ranges from 0 (0.35 of them at the switch) to all of them at 15 M
              - go2_biped_env.sb3.CommandCurriculum: {start_scale: 0.0, ramp_fraction: 0.5, total_timesteps: 30000000}
              - go2_biped_env.sb3.BalanceAssistCurriculum: {start_stiffness: 300.0, target_episode_s: 2.0}
          - env:                  # stage 3, the task's whole randomization (the judge's): every range from 0.25 of its
              randomization: {}   # width at 20 M to all of it at 22 M; PPO seed 1 went from 0.16 / 0.00 to 0.69 / 0.72
            callbacks:            # under the judge at 0 / 0.5 m/s (randomization off: 1.00 / 1.00; RESULTS.md, session 15)
              - go2_biped_env.sb3.RandomizationCurriculum: {start_scale: 0.25, ramp_fraction: 1.0, total_timesteps: 22000000, ramp_start: 20000000}
              - go2_biped_env.sb3.BalanceAssistCurriculum: {start_stiffness: 300.0, target_episode_s: 2.0}
