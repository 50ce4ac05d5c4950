# Fingertip positions from forward kinematics of the measured joint positions.

std_msgs/Header header          # frame_id: "palm" (x: towards the fingertips, z: palm normal) [m]
uint64 seq                      # same counter as BioTacArray.seq of the same instant
string[] finger_names           # each of "index", "middle", "ring", "thumb" exactly once (any order)
geometry_msgs/Point[] positions # fingertip centre per finger, palm frame [m]; finite (receivers reject NaN/inf)
float64 dx                      # relative thumb-index fingertip distance in x (index minus thumb) [m]
float64 dz                      # relative thumb-index fingertip distance in z (index minus thumb) [m]
float64 object_width            # simulator ground truth: width of the held object [m]; NaN on hardware
