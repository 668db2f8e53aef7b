# DPPO_risk_conditioned started from a DPPO_adaptive that walks (issue 33, beyond the paper): dppo_risk_conditioned.yml's
# policy over alpha in [-0.3, 0.5], trained on in the recipe's last stage from models/dppo_adaptive_v3 (DPPO_adaptive seed 6
# at 23 M, shipped in sessions 24-27) instead of from scratch, whose stage 1 passed in 0 of 2 seeds (RESULTS.md, session 28).
# alpha's input weights start at 0, so the start acts at every alpha as seed 6 does (sb3_dppo.common.branching).
# rl_zoo3 hyperparameters for Go2Biped-v0: python scripts/train.py --algo dppo --env Go2Biped-v0 --conf-file zoo_hyperparams/dppo_risk_conditioned_from_adaptive.yml
# Every method of the paper's Table I shares every hyperparameter that applies (paper, section V);
# tests/test_experiments.py checks it. Sources: [paper] arXiv 2507.20382, [wtw] walk-these-ways, [ours] CPU tuning.
Go2Biped-v0:
  n_envs: 64                      # [ours] one batched Go2BipedVecEnv (the paper: 4000 envs on a GPU)
  n_timesteps: !!float 8e6        # [ours] issue 33's budget, 25 M steps: 8 M spent on two seeds from scratch, 8 M for each of two seeds from here
  env_kwargs:
    task_version: 3               # [ours] the task's revision (go2_biped_env.core.TASK_REVISIONS); recorded so that the run evaluates as trained
    privileged_obs: true          # [paper] asymmetric actor-critic: the critic also reads the privileged "critic" key
    upright_start_fraction: 0.5   # [ours] curriculum: about half the training envs start every episode on the hind legs (evaluation: none)
    upright_start_pose: loaded_stance  # [ours] upright starts at the balanced stance at rest under load
    init_joint_noise: 0.02        # [ours] small joint noise at the starts, so that the loaded stance stays balanced
    randomization: {}             # the recipe's last stage at its end: the task's whole randomization, every command range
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
  alpha: 0.0                      # unused: each env's alpha distorts its own values
  alpha_range: [-0.3, 0.5]        # [ours] from risk-seeking past the paper's -0.2 to averse past its 0.2 (Schneider et al.: a range per input)
  vec_env_wrapper:                # each env draws its alpha at every episode start and shows it to actor and critic
    - sb3_dppo.RiskConditionedVecEnv:
        alpha_range: [-0.3, 0.5]
  callback:
    - go2_biped_env.sb3.Go2TrainingCallback
    - sb3_dppo.StartFrom:         # the weights, optimizer state, KL-rule rate and observation statistics of a policy that walks
        model: models/dppo_adaptive_v3
        verbose: 1
