# PROBE M (session 16): PPO seed 2's stuck stage 1 (70 N/m at 5.30 M) without the symmetry augmentation
# PPO: SB3's PPO with the same asymmetric actor-critic split
# rl_zoo3 hyperparameters for Go2Biped-v0: python scripts/train.py --algo ppo --env Go2Biped-v0 --conf-file zoo_hyperparams/ppo.yml
# Every method of the paper's Table I shares every hyperparameter that applies (paper, section V);
# tests/test_experiments.py checks it. Sources: [paper] arXiv 2507.20382, [wtw] walk-these-ways, [ours] CPU tuning.
Go2Biped-v0:
  n_envs: 64                      # [ours] one batched Go2BipedVecEnv (the paper: 4000 envs on a GPU)
  n_timesteps: !!float 1e6      # [ours] CPU budget: 20 M steps and stage 3's 3 M; the paper uses 4000 x 24 x 20k = 1.9e9
  env_kwargs:
    upright_start_fraction: 1.0   # PROBE: stage 1's env
    command: [0.0, 0.0, 0.0]
    randomization: {enabled: false}
    task_version: 3               # [ours] the task's revision (go2_biped_env.core.TASK_REVISIONS); recorded so that the run evaluates as trained
    privileged_obs: true          # [paper] asymmetric actor-critic: the critic also reads the privileged "critic" key
    # upright_start_fraction: 0.5   # [ours] curriculum: about half the training envs start every episode on the hind legs (evaluation: none)
    upright_start_pose: loaded_stance  # [ours] upright starts at the balanced stance at rest under load
    init_joint_noise: 0.02        # [ours] small joint noise at the starts, so that the loaded stance stays balanced
  normalize: "{'norm_obs': True, 'norm_reward': False}"  # [ours] raw rewards keep the CV in return units
  n_steps: 24                     # [wtw] steps per env per iteration
  batch_size: 384                 # [wtw] 4 minibatches of 64 x 24
  n_epochs: 5                     # [wtw]
  learning_rate: !!float 1e-3     # [wtw] the KL-adaptive rate's start; the rule then sets the actor's rate in [1e-5, 1e-2]
  desired_kl: 0.01                # [wtw] x1.5 / /1.5 when the KL is below half / above twice this (RESULTS.md: issue 13)
  critic_learning_rate: !!float 1e-3  # [ours] the critic's own fixed rate: the KL rule pins the actor's at our std 0.165
  target_kl: null                 # [wtw] no early stop: all 5 epochs (0.02 stopped 99 % of the updates after about one)
  symmetry_augmentation: null     # PROBE: no mirror
  gamma: 0.99                     # [wtw]
  gae_lambda: 0.95                # [wtw]
  clip_range: 0.2                 # [wtw]
  ent_coef: 0.0                   # [ours] SB3 default; wtw's 0.01 drove the policy std from 0.17 to 0.81 in 2.5M steps here
  vf_coef: 1.0                    # [wtw]
  max_grad_norm: 1.0              # [wtw]
  clip_grad_separately: true      # PROBE: as PPO seed 2 stage 1 ran (the library default then)
  policy_kwargs: "dict(net_arch=dict(pi=[512, 256, 128], vf=[512, 256, 128]), activation_fn=nn.ELU, log_std_init=-1.8)"  # [paper] nets, [wtw] ELU; [ours] std 0.165 x action scale 1.5 rad = 0.25 rad, wtw's effective exploration
  policy: sb3_dppo.AsymmetricActorCriticPolicy  # SB3 PPO, actor on "policy" only, critic on all keys
  callback:
    - go2_biped_env.sb3.Go2TrainingCallback
    - go2_biped_env.sb3.BalanceAssistCurriculum: {start_stiffness: 1000.0, target_episode_s: 2.0}
