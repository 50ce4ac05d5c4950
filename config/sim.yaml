# Defaults of the simulated hand and the pinch-stabilisation task (thesis ch. 4).
# Read by dexrl_ros.sim.config.load_config(); every key is optional (missing keys take the
# built-in defaults, which equal this file), unknown keys are rejected. Units: SI (m, N, s, rad);
# pressures in BioTac pdc counts above the baseline. See docs/sim.md.
backend: mujoco            # mujoco | kinematic
seed: 0
control_dt: 0.01           # s, 100 Hz (rate of the Allegro ROS 2 driver)
command_latency: 0.0       # s between a command and its actuation: whole control periods, 0-5 (0-0.05 s)

task:
  episode_steps: 100
  p_desired: 100.0         # p_d: desired average pressure of index+thumb (counts above baseline)
  emergency_pressure: 280.0  # any finger above this -> over_pressure (emergency stop)
  contact_lost_pressure: 5.0 # index or thumb below this -> contact_lost
  terminal_cost: 10.0      # extra cost added to the last sample of an early-terminated episode
  w_state: [1.0, 1.0]      # W_s diagonal: (dx - dx_d), p_tilde
  w_action: [100.0, 100.0] # W_a diagonal
  action_bound: 0.1        # actions in [-0.1, 0.1] (normalised)
  action_scale: 0.005      # m of relative fingertip motion per normalised action unit (0.1 -> 0.5 mm/step)
  dx_range: [-0.02, 0.02]  # m; raw dx = x_index - x_thumb mapped linearly to [0, 1]
  dx_desired: 0.0          # m; fixed context dx_d (thesis §4.5: fixed 0)
  sample_dx_desired: false # true: dx_d ~ U(dx_desired_range) per episode
  dx_desired_range: [-0.008, 0.008]
  workspace_min: [0.03, -0.03, -0.06]  # m, palm frame; box for the index, middle and thumb tips
  workspace_max: [0.17, 0.09, 0.13]
  reset_dx_range: [-0.008, 0.008]      # m; random initial dx
  reset_pressure_range: [40.0, 160.0]  # initial grip pressure (avg index+thumb), counts

object:
  shape: box               # box | cylinder (cylinder axis along palm y)
  width: 0.03              # m, extent between thumb and index (palm z); valid 0.01-0.05, reachable 0.015-0.045
  width_range: null        # [min, max] m: width ~ U per episode; null = fixed width
  depth: 0.024             # m, extent along the palm normal (box only)
  length: 0.07             # m, extent along palm y (spans index and middle)
  mass: 0.03               # kg
  friction: 1.0
  gravity: [9.81, 0.0, 0.0]  # m/s^2 in the palm frame: palm facing down, object pulled away from it

biotac:
  pdc_baseline: 2000.0     # counts at no contact
  pdc_gain: 100.0          # counts per N of normal force (small-force slope)
  pdc_saturation: 2000.0   # counts above baseline approached asymptotically (tanh)
  pdc_noise: 1.5           # counts, std
  pac_baseline: 2048.0
  pac_gain: 600.0          # counts per N change of force per frame
  pac_tau: 0.002           # s, high-pass time constant of the AC channel
  pac_noise: 2.0
  tdc_baseline: 2500.0
  tdc_noise: 1.0
  tac_baseline: 2048.0
  tac_noise: 1.0
  electrode_baseline: 3000.0
  electrode_gain: 120.0    # counts per N at an electrode right under the contact
  electrode_spread: 0.6    # rad, angular width of an electrode's response
  electrode_noise: 3.0
  pdc_tau: 0.0             # s, first-order lag of pdc (0: none; range 0-0.1)

kinematic:                 # the thesis's own simulation (Fig 4.4, 4.5)
  compression_opt: 0.003   # m; optimum p_d reached at this compression (border II/III)
  compression_max: 0.005   # m; p_max reached here (border I/II)
  p_max: 300.0             # counts; segment I (over-pressure) level
  motion_gain: [0.9, 1.0]  # executed/commanded relative motion (x, z): biased transitions
  motion_bias: [0.0, 0.00002]  # m per step (z: slow opening drift, like slip)
  motion_noise: 0.00005    # m per step, std of the executed relative motion
  ik_iterations: 1
  ik_every: 1              # joints follow the tips every N-th step (N > 1: faster, joints lag)

mujoco:
  timestep: 0.002          # s; control_dt / timestep physics sub-steps per control period
  kp: 10.0                 # N m / rad, position actuator gain
  kv: 0.15                 # N m s / rad, actuator damping
  force_limit: 0.7         # N m, actuator torque limit (Allegro: ~0.7 N m)
  joint_damping: 0.02      # N m s / rad
  armature: 0.0005         # kg m^2, reflected rotor inertia
  ik_iterations: 1
  settle_steps: 60         # max control periods to close the grip at reset
  # dynamics options (docs/sim.md, "Dynamics"); the defaults are the ideal hand
  joint_friction: 0.0      # N m, dry friction of every hand joint while it slides (0-0.2)
  joint_friction_static: 0.0  # N m, breakaway friction at rest; above joint_friction: stick-slip (0 or >= joint_friction, <= 0.3)
  stribeck_velocity: 0.01  # rad/s, joint speed over which static falls to sliding friction (exp(-(v/v_s)^2))
  contact_timeconst: 0.01  # s, BioTac contact softness (solref time constant, damping ratio 1; 0.004-0.1)
  noslip_iterations: 0     # MuJoCo noslip solver iterations (0: off; > 0: no creep of sticking contacts)

# Per-episode domain randomisation (dexrl_ros.sim.dynamics): with enabled: true, every range that
# is not null is drawn uniformly at each reset (seeded by the reset's seed), applied, recorded in
# the episode's bag (hand/dynamics) and shown by `dexrl bag info`. The object width has its own
# object.width_range. These ranges are the ones the randomised policy of docs/results.md trained on.
randomise:
  enabled: false
  joint_friction: [0.0, 0.02]         # N m
  joint_friction_static: [0.0, 0.04]  # N m (raised to joint_friction when drawn below it)
  gain_scale: [0.7, 1.6]              # x mujoco.kp and mujoco.kv together
  command_latency: [0.0, 0.02]        # s, drawn as a whole number of control periods
  pdc_tau: [0.0, 0.02]                # s
  pdc_noise: [1.0, 3.0]               # counts
  object_mass: [0.02, 0.04]           # kg
  object_friction: [0.8, 1.5]
  contact_timeconst: null             # s
