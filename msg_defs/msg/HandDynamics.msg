# The dynamics of the simulated hand in force for one episode, published by the hand driver after
# every reset on hand/dynamics (reliable + transient_local: the collector writes the latest one at
# the start of each episode's bag). One entry per parameter of dexrl_ros.sim.dynamics, in its
# order: names[i] has values[i] in units[i]. With domain randomisation (sim config
# randomise.enabled) the values were drawn for this episode; otherwise they are the config's.

std_msgs/Header header
uint32 episode_id          # the episode the reset was requested for (ResetEpisode.episode_id)
uint64 seq                 # the first sensor frame after the reset (FingertipState.seq)
string backend             # mujoco | kinematic (the kinematic hand has no friction, gains, mass)
bool randomised            # true: drawn from the randomise ranges
string[] names             # e.g. kp, joint_friction_static, command_latency, pdc_tau, object_mass
float64[] values
string[] units             # e.g. N m/rad, N m, s, counts, kg
