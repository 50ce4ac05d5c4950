# learner: LSTD + AC-REPS policy iteration on the collector's episodes.
/**/learner:  # any namespace: the graph's learner at the root, the fleet's in /fleet (config/fleet.yaml)
  ros__parameters:
    learning_config: ""          # learning.yaml ("" = the package's config/learning.yaml)
    section: stabilisation       # thesis ch. 4 settings: 5x5x3 x 3x3 grid, b = 3, gamma 0.7, eps 0.1
    samples_per_iteration: 0     # 0 = the section's 2000
    max_iterations: 0            # 0 = the section's cap
    seed: 0
    checkpoint: bags/learner_checkpoint.npz
    resume: true
    run_id: run                  # a fresh session names its policies run-<time+random>/it<k> (resume keeps the checkpoint's)
    offline_bags: [""]
    stop_when_converged: true
    policy_out: bags/policy.json
    progress_csv: bags/progress.csv
    episodes_csv: ""             # one CSV line per episode used (key, hand, samples, current ones) ("" = off)
    samples_topic: episode_samples  # EpisodeSamples from the collectors (a fleet: /fleet/episode_samples)
    samples_publishers: ["/*/sample_collector", "/sample_collector"]  # who may publish samples (patterns);
                                 # another publisher there: no samples taken until it is gone
    samples_history: 0           # reader depth: the histories of all hands at once on a (re)start; 0 = 5000,
                                 # in a fleet launch hands x the collectors' samples_history (at most 100000)
    max_episode_bytes: 16000000  # larger samples messages are rejected before decoding
    blas_threads: 1              # BLAS threads while adding episodes (more only spin between episodes)
    iterate_threads: 0           # BLAS threads for an iteration's solves (0 = one per core)
    reps_samples: current        # AC-REPS on samples of the current policy only (older: LSTD only) | all
