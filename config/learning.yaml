# Hyper-parameter defaults of the learning core (dexrl_ros.learning), from the thesis tables.
# Loaded and validated by dexrl_ros.learning.config.load_config (bad key/type/range -> ValueError).
# Values the thesis does not give are marked "(our choice)"; see docs/learning.md.

# Fig 3.2 / 3.3 (thesis §3.2.1): impact of the training-set size on LSTD.
toy_lstd_data_size:
  state_lower: [0.0, 0.0]          # states (x, x_d) in [0, 1] x [0, 1]
  state_upper: [1.0, 1.0]
  action_lower: [-0.2]
  action_upper: [0.2]
  state_grid: [5, 5]               # feature grid 5 x 5 x 5 (x, x_d, a) -> D = 125
  action_grid: [5]
  bandwidth: 1.0                   # relative bandwidth b: not in the thesis (our choice: sigma = 1 spacing)
  bandwidth_reading: std           # eq 2.6 read as sigma = spacing * b (reproduces better, docs/learning.md)
  gamma: 0.7
  steps_per_episode: 10
  validation_size: 100000          # |D_val| = 10^5
  W_s: 1.0
  W_a: 1.0
  noise_variances: [0.0, 0.016]    # Fig 3.2 (0) and Fig 3.3 (0.016)
  train_sizes: [50, 100, 150, 200, 300, 400, 500, 750, 1000, 1500, 2000, 3000, 5000]
  lambda_fixed: 1.0e-6             # "small fixed regularisation constant" (our choice)
  lambda_log10_bounds: [-8.0, 4.0]
  eval_episodes: 100               # greedy-policy episodes per average-reward estimate (our choice)
  repetitions: 20                  # (our choice; the thesis does not say)

# Fig 3.4 (thesis §3.2.2): policy iteration, AC-REPS vs epsilon-greedy.
toy_policy_iteration:
  learner:
    state_lower: [0.0, 0.0]
    state_upper: [1.0, 1.0]
    action_lower: [-0.2]
    action_upper: [0.2]
    state_grid: [3, 3]             # feature grid 3 x 3 x 3 -> D = 27
    action_grid: [3]
    bandwidth: 3.0
    bandwidth_reading: std         # eq 2.6 as sigma (see docs/learning.md); "variance" = as written
    gamma: 0.7
    kl_bound: 0.1                  # epsilon (REPS)
    regularisation: fixed          # "LSTD is used without regularisation"
    lambda_fixed: 1.0e-6
    ridge: 1.0e-6                  # ridge of the eq 2.20 mean fit (our choice; the thesis has none). It
                                   # sets most of the AC-REPS level of Fig 3.4 (docs/results.md)
    epsilon_greedy: 0.1            # exploration probability (our choice; the thesis does not say)
    max_iterations: 30             # (our choice)
    sigma_trace_tol: 1.0e-6        # (our choice)
  steps_per_episode: 5
  samples_per_iteration: 30        # |D_train| = 30 per iteration
  eval_steps: 50                   # evaluation episodes of 50 steps
  eval_episodes: 20                # (our choice)
  noise_variance: 0.0
  W_s: 1.0
  W_a: 1.0
  repetitions: 50

# Thesis ch. 4 (pinch stabilisation) experiment setup table.
stabilisation:
  learner:
    state_lower: [0.0, 0.0, 0.0]   # range of states [0, 1]^3 (s = dx, p~, dx_d), rescaled
    state_upper: [1.0, 1.0, 1.0]
    action_lower: [-0.1, -0.1]
    action_upper: [0.1, 0.1]
    state_grid: [5, 5, 3]          # 75 state features
    action_grid: [3, 3]            # x 9 action features -> D = 675
    bandwidth: 3.0
    bandwidth_reading: std         # eq 2.6 as sigma (see docs/learning.md); "variance" = as written
    gamma: 0.7
    kl_bound: 0.1
    ridge: 1.0e-6                  # ridge of the eq 2.20 mean fit (our choice; the thesis has none)
    regularisation: search
    lambda_log10_bounds: [-6.0, 4.0]
    test_fraction: 0.5
    lambda_heldout: newest         # eq 2.16's test set: the newest batch's held-out half (our choice;
                                   # "all" batches let the search pick lambda 25..560 and stall
                                   # learning in some runs, docs/results.md)
    max_iterations: 15             # cap (our choice; the thesis converges after ≈10)
    sigma_trace_tol: 1.0e-4        # "tr(Σ) ≈ 0": 0.5% of tr(Σ0) = 0.02 (our choice; reached after ≈10
                                   # iterations on the kinematic hand, in-process measurement)
    reps_max_samples: 20000
  steps_per_episode: 100           # the thesis's table; not read by the graph: the executor's episode
                                   # length is its own episode_steps (config/policy_executor.yaml);
                                   # sim.yaml's task.episode_steps is the Gym env's (in-process)
  samples_per_iteration: 2000      # |D_train| = 2000
  # The reward of this task (eq 4.2: W_s = diag(1, 1), W_a = diag(100, 100)) is computed by the
  # executor from sim.yaml's task.w_state / task.w_action -- one place; W_s / W_a are not set here.
