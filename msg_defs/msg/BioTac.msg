# One frame of one SynTouch BioTac fingertip sensor, as the public BioTac ROS drivers carry it.
# All channels are raw 12-bit ADC counts (0..4095), like the real sensor; a receiver must reject
# values above 4095. One frame per control period (100 Hz).

string finger_name        # "index", "middle", "ring" or "thumb"
uint16 pdc                # static fluid pressure (DC), counts; rises with normal contact force
uint16 tdc                # static temperature (DC), counts
uint16 tac                # dynamic temperature (AC), counts
uint16[22] pac            # dynamic pressure (AC), 22 samples taken during this frame (2.2 kHz)
uint16[19] electrodes     # impedance of the 19 skin electrodes, counts (falls where the skin is pressed)
float64 contact_force     # simulator ground truth: contact normal force on this fingertip [N]; NaN on hardware
