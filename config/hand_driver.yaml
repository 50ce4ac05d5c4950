# hand_driver: the simulated Allegro hand with BioTac fingertips.
/**/hand_driver:  # any namespace: -r __ns:=/hand1 runs a second hand with the same file
  ros__parameters:
    backend: mujoco              # mujoco | kinematic (the thesis's Fig 4.4 pressure model)
    sim_config: ""               # path of a sim.yaml; "" = the package's config/sim.yaml defaults
    seed: 0
    object_width: 0.0            # [m]; 0 = the sim config's width / width_range
    timing_mode: lockstep        # lockstep (one control period per command) | realtime (100 Hz)
    rate: 100.0                  # [Hz], realtime mode
    publish_clock: true          # /clock with sim time in lockstep mode
    monitor_timeout: 0.5         # [s] without a fresh safety status -> the hand opens, no commands (read-only)
    require_monitor: true
    hard_pdc_limit: 2350.0       # the driver's own limit on the TRUE pdc [raw counts], above the monitor's 2280
    hard_workspace_margin: 0.01  # [m] beyond the task's workspace box
    idle_republish: 0.05         # [s] lockstep heartbeat: re-send the last frame when idle
    frame_id: palm
    command_log: ""              # path of a JSON-lines log of every control period ("" = off)
    publisher_check: enforce     # enforce | detect: a foreign publisher on safety/status or command blocks commands
    status_publishers: [safety_monitor]   # the only node that may publish safety/status
    command_publishers: [policy_executor] # the only node that may publish command
    test_hooks: false            # test-only fault injection (test/fault_pdc_offset); never on a real hand
    fault_pdc_offset: 0.0        # test hook (needs test_hooks): counts added to every published pdc reading
