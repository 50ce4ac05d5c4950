# The safety monitor's verdict. Published with reliable + transient_local QoS: late joiners
# see the latest status. A stop is latched until reset by the monitor's reset service, and the
# reset is refused while the condition holds.

uint8 REASON_NONE = 0
uint8 REASON_OVER_PRESSURE = 1   # a finger's pdc above the emergency threshold
uint8 REASON_WORKSPACE = 2       # a fingertip outside the workspace box
uint8 REASON_NON_FINITE = 3      # NaN or inf in a sensor value
uint8 REASON_OUT_OF_RANGE = 4    # sensor value outside its physical/ADC range, wrong array length
uint8 REASON_STALE = 5           # sensor data older than the watchdog timeout
uint8 REASON_COMMAND_BOUNDS = 6  # a command outside the action bounds
uint8 REASON_MANUAL = 7          # stop requested by a user
uint8 REASON_MONITOR_LOST = 8    # used by the hand driver: no status from the monitor in time
uint8 REASON_STARTUP = 9         # the monitor (re)started (start_stopped): stopped until the first reset
uint8 REASON_UNKNOWN_FINGER = 10   # a frame names a finger the hand does not have (or names disagree)
uint8 REASON_MISSING_FINGER = 11   # a frame lacks one of the hand's fingers
uint8 REASON_DUPLICATE_FINGER = 12 # a frame names a finger twice
uint8 REASON_FOREIGN_PUBLISHER = 13  # a publisher on a safety topic that is not the expected node
uint8 REASON_BAD_STAMP = 14        # used by the hand driver: a status stamp that is zero, old or in the future
uint8 REASON_BAD_COUNTER = 15      # a frame counter (seq / judged_seq) that cannot be right
uint8 REASON_DRIVER_LIMIT = 16     # used by the hand driver: its own hard limit (true pressure, workspace)
uint8 REASON_INPUT_FLOOD = 17      # an input topic arrives far faster than any hand publishes it (max_input_rate)
uint8 REASON_INPUT_OVERRUN = 18    # the monitor does not keep up with an input: its queue stays full (messages dropped unjudged)

std_msgs/Header header     # stamp: the monitor's wall clock (always, also with use_sim_time)
uint64 seq                 # counter of status messages (counts up within one incarnation)
uint64 incarnation         # random non-zero number drawn when the monitor started: receivers tell
                           # two live monitors (or a restart) apart by it (dexrl_ros.lockstep)
uint64 judged_seq          # last sensor frame (BioTacArray.seq) the monitor has judged
bool stopped
uint8 reason
string reason_text
string signal              # what tripped it, e.g. "index.pdc", "thumb.position.x", "tactile.age"
float64 value              # the offending value
float64 threshold          # the limit it crossed
builtin_interfaces/Time tripped_at   # when the stop latched (zero when not stopped)
