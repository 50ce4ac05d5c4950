# The stabilisation graph: which nodes `dexrl launch config/graph.yaml` starts, with which
# parameter files: the one node list of the graph, read by launch/stabilize.launch.py too.
# The graph ends when the learner exits with 0 (converged); any other node exiting is a failure.
graph:
  namespace: ""
  until: learner
  # s from SIGINT to SIGTERM at shutdown, for every node (dexrl launch and ros2 launch alike).
  # Measured worst SIGINT -> exit, 2 cores shared with other work: under dexrl launch 6.6 s (the
  # learner interrupted mid-iteration finishes it first; load ~9; other nodes <= 1.6 s); under
  # upstream ros2 launch 9.8 s (load ~19: all five nodes took 6-10 s). launch's default, 5 s,
  # escalated them to SIGTERM.
  sigterm_timeout: 20.0
  nodes:
    - executable: hand_driver
      params_file: config/hand_driver.yaml
    - executable: safety_monitor
      params_file: config/safety_monitor.yaml
    - executable: sample_collector
      params_file: config/sample_collector.yaml
    - executable: learner
      params_file: config/learner.yaml
    - executable: policy_executor
      params_file: config/policy_executor.yaml
