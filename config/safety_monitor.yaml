# safety_monitor: latched emergency stop for the Allegro + BioTac hand.
# The numbers match the task's terminations in config/sim.yaml (test/test_node_params.py checks it):
# pdc baseline 2000 + emergency pressure 280 counts; the task's workspace box. Live changes may
# tighten these limits, never loosen them below these start-up values (docs/graph.md).
/**/safety_monitor:  # any namespace: -r __ns:=/hand1 runs a second hand with the same file
  ros__parameters:
    pdc_emergency: 2280.0            # raw pdc counts on any finger in pressure_fingers (live: only lower)
    pdc_ceiling: 2350.0              # = hand_driver hard_pdc_limit: pdc_emergency may never exceed it
    pressure_fingers: [index, middle, ring, thumb]
    workspace_lower: [0.03, -0.03, -0.06]   # palm frame [m]
    workspace_upper: [0.17, 0.09, 0.13]
    workspace_fingers: [index, middle, thumb]
    action_lower: [-0.1, -0.1]       # normalised action units
    action_upper: [0.1, 0.1]
    stale_timeout: 0.5               # [s] wall clock without a tactile frame
    check_joint_limits: true
    joint_margin: 0.05               # [rad]
    require_fingertips: true
    start_stopped: true              # a (re)started monitor stays stopped until the first reset
    heartbeat_rate: 20.0             # [Hz]
    max_input_rate: 2500.0           # [msg/s] on any one input topic, above it: INPUT_FLOOD (live: only lower)
    input_check: enforce             # enforce | detect: an input flood or lost input messages are a stop
    publisher_check: enforce         # enforce | detect: a foreign publisher on an input topic is a stop
    sensor_publishers: [hand_driver]      # the only node that may publish tactile, fingertips, joint_states
    command_publishers: [policy_executor] # the only node that may publish command
