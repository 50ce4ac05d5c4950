# policy_executor: runs the Gaussian policy, computes task states and rewards, runs episodes.
/**/policy_executor:  # any namespace: -r __ns:=/hand1 runs a second hand with the same file
  ros__parameters:
    task_config: ""              # sim.yaml whose task/biotac sections define the task ("" = defaults)
    episode_steps: 100           # thesis ch. 4: 100 steps per episode
    episodes: 0                  # 0 = until shut down
    explore: true                # sample actions (training) or take the mean
    dx_desired: 0.0              # [m] context dx_d (thesis §4.5 trains with a fixed 0)
    sample_dx_desired: false
    seed: 0
    reset_seed: 0                # hand reset i gets seed reset_seed + i (-1 = free running)
    auto_reset_safety: true      # clear a latched e-stop after the episode reset (when it has cleared)
    require_policy_dims: [3, 2]
    reset_retry: 0.2             # [s]
    samples_per_policy: 2000     # = the learner's samples_per_iteration: collect, then wait for the new policy
    policy_wait_timeout: 60.0    # [s] then go on with the current policy
    episode_id_file: bags/policy_executor_episode_id.json  # last id started: a restart never repeats an id
    frame_timeout: 2.0           # [s] a running episode without a usable frame this long is ended and reset
    publisher_check: enforce     # enforce | detect: while a foreign publisher is on policy, no new policy is taken
    sensor_publishers: [hand_driver]      # expected publisher of tactile and fingertips (others are logged)
    status_publishers: [safety_monitor]   # expected publisher of safety/status
    policy_publishers: [learner]          # expected publisher of policy (absolute, e.g. /learner, across namespaces)
