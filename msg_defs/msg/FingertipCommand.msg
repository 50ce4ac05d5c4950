# A command for the pinch task: change of the relative fingertip position of thumb and index
# in x and z (thesis Fig 4.2), or absolute relative-position targets.

uint8 MODE_RELATIVE = 0   # apply delta (normalised action units) to the current relative position
uint8 MODE_ABSOLUTE = 1   # move to target_dx / target_dz [m]

std_msgs/Header header
uint64 seq                # the sensor frame (BioTacArray.seq) this action was computed from
uint32 episode_id
uint32 step               # step index within the episode, from 0
uint8 mode
float64[2] delta          # (d(dx), d(dz)) in normalised action units, bounds [-0.1, 0.1] each
float64 target_dx         # [m], MODE_ABSOLUTE only
float64 target_dz         # [m], MODE_ABSOLUTE only
