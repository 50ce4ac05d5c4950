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
    samples_topic: episode_samples  # each finished episode's transitions to the learner ("" = off)
    hand: ""                  # name in the fleet (part of every episode key); "" = namespace, or host name
    samples_history: 1000     # episodes kept for a late or restarted learner (~10 kB each)
    republish_on_start: 100  # restarted into an existing run folder: publish its newest N bags again
    hand_dynamics_topic: hand/dynamics   # the hand's dynamics per episode (drawn when randomised)
