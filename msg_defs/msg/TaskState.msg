# One sample of the pinch-stabilisation task (thesis eq 4.1, 4.2), published by the policy
# executor for every step: the state it observed, the action it took there and the reward
# r(s, a). Consecutive messages of an episode form the transitions (s, a, r, s', a').

uint8 REASON_NONE = 0
uint8 REASON_OVER_PRESSURE = 1   # emergency stop: pressure above the emergency threshold
uint8 REASON_WORKSPACE_EXIT = 2  # fingertips left the workspace
uint8 REASON_CONTACT_LOST = 3    # the object is no longer held
uint8 REASON_TIMEOUT = 4         # episode length reached (truncation, not a terminal state)
uint8 REASON_SAFETY_STOP = 5     # the safety monitor stopped the hand for another reason
uint8 REASON_ABORTED = 6         # episode abandoned (node shutdown, reset failure)

std_msgs/Header header
uint64 seq                 # sensor frame this state was computed from
uint32 episode_id
uint32 step                # step index within the episode, from 0
float64[3] state_raw       # (dx [m], avg(p) [pdc counts above baseline], dx_desired [m])
float64[3] state           # normalised state s = (dx, p~, dx_desired) fed to the features
float64 dx_desired         # context dx_d [m]
float64[2] action          # action taken in this state, normalised units (zero when terminal)
float64 reward             # r(s, a), eq 4.2; the terminal cost when terminal is true
bool terminal              # s is a terminal state: no action follows, no bootstrapping
bool truncated             # the episode ended here because of its length (not terminal)
uint8 reason               # REASON_* of the episode end when terminal or truncated
string reason_text
string policy_id           # policy that chose the action
