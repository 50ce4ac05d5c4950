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

std_msgs/Header header
uint64 seq                 # counter of status messages
uint64 judged_seq          # last sensor frame (BioTacArray.seq) the monitor has judged
bool stopped
uint8 reason
string reason_text
string signal              # what tripped it, e.g. "index.pdc", "thumb.position.x", "tactile.age"
float64 value              # the offending value
float64 threshold          # the limit it crossed
builtin_interfaces/Time tripped_at   # when the stop latched (zero when not stopped)
