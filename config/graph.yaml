# The stabilisation graph: which nodes `dexrl launch config/graph.yaml` starts, with which
# parameter files (the same set launch/stabilize.launch.py starts on a full ROS 2 install).
# The graph ends when the learner exits with 0 (converged); any other node exiting is a failure.
graph:
  namespace: ""
  until: learner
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
