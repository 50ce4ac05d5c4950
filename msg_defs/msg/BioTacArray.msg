# The BioTac frames of all fingers of one hand, sampled at the same instant.
# finger_names[i] names fingers[i] (the same string as fingers[i].finger_name).
# Receivers (dexrl_ros.frames) reject a frame that lacks one of the hand's four fingers, names an
# unknown one, names one twice, or whose names disagree; the order of the fingers is free.

std_msgs/Header header    # stamp: sample time (sim time in lockstep mode); frame_id: "palm"
uint64 seq                # sensor frame counter of the driver, +1 per control period; lets the
                          # safety monitor and the executor say which frame they judged / acted on
string[] finger_names
BioTac[] fingers
