# One sample of the pinch-stabilisation task (thesis eq 4.1, 4.2), published by the policy
# executor for every step: the state s it observed, the action a it took there and the reward
# that action earned: eq 4.2 on the state a led to, with a's cost (the Gymnasium environment's
# convention), so the message of step k is sent once frame k+1 is in. Consecutive messages of an
# episode form the transitions (s, a, r, s', a'). An early end (over-pressure, workspace exit,
# contact lost, safety stop) is one more message, terminal, with no action and the reward of the
# last transition minus the high terminal cost (thesis §4.3): learners use that reward for the
# last transition and do not bootstrap. A truncated last message carries the action the policy
# would take (a' of the last transition) and reward 0; it is no transition of its own.

uint8 REASON_NONE = 0
uint8 REASON_OVER_PRESSURE = 1   # emergency stop: pressure above the emergency threshold
uint8 REASON_WORKSPACE_EXIT = 2  # fingertips left the workspace
uint8 REASON_CONTACT_LOST = 3    # the object is no longer held
uint8 REASON_TIMEOUT = 4         # episode length reached (truncation, not a terminal state)
uint8 REASON_SAFETY_STOP = 5     # the safety monitor stopped the hand for another reason
uint8 REASON_ABORTED = 6         # episode abandoned (node shutdown, reset failure)
uint8 REASON_BAD_FRAME = 7       # a sensor frame failed the fail-closed checks (dexrl_ros.frames): episode abandoned

std_msgs/Header header
uint64 seq                 # sensor frame this state was computed from
uint32 episode_id
uint32 step                # step index within the episode, from 0
float64[3] state_raw       # (dx [m], avg(p) [pdc counts above baseline], dx_desired [m])
float64[3] state           # normalised state s = (dx, p~, dx_desired) fed to the features
float64 dx_desired         # context dx_d [m]
float64[2] action          # action taken in this state, normalised units (zero when terminal)
float64 reward             # reward of (s, a), see above; terminal: last reward - terminal cost
bool terminal              # s is a terminal state: no action follows, no bootstrapping
bool truncated             # the episode ended here because of its length (not terminal)
uint8 reason               # REASON_* of the episode end when terminal or truncated
string reason_text
string policy_id           # policy that chose the action
