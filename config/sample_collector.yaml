# sample_collector: records the graph's topics, one rosbag2 (MCAP) bag per episode.
/**/sample_collector:  # any namespace: -r __ns:=/hand1 runs a second hand with the same file
  ros__parameters:
    output_dir: bags          # bags/<run_name>/episode_<id>/
    run_name: ""              # empty: run_<UTC timestamp>
    compression: true         # zstd chunk compression (still a plain .mcap)
    preroll_max_messages: 5000
    episodes_topic: episodes
    tactile_topic: tactile
    fingertips_topic: fingertips
    joint_states_topic: joint_states
    command_topic: command
    task_state_topic: task_state
    safety_topic: safety/status
    policy_topic: policy
    hand_dynamics_topic: hand/dynamics   # the hand's dynamics per episode (drawn when randomised)
