# One finished episode's transitions (s, a, r, s', a', terminal), published by a hand's sample
# collector on the fleet-wide topic (/fleet/episode_samples in a fleet, episode_samples in a
# single graph) once the episode's bag is complete on the hand's host. The learner learns from
# these messages alone; the bag stays on the hand's host as the record. The transitions are
# those dexrl_ros.training.bag_episodes rebuilds from that bag, the same function `dexrl learn`
# uses offline, so the bags of all hosts, learned in the learner's episode order, give the same
# policy. Arrays are row-major; a receiver must check every length against n, state_dim and
# action_dim before using them.

std_msgs/Header header
string hand                  # the hand that ran it, unique in the fleet (default: its namespace, e.g. "hand1")
string key                   # fleet-unique episode key "<hand>/<run>/<bag folder>", e.g. "hand1/episodes/episode_000012";
                             # the bag carries it too (metadata custom_data dexrl.fleet_key); a learner uses each key once
uint32 episode_id            # the executor's episode id: unique per hand (not across the fleet; use key)
uint32 steps                 # task states recorded
float64 episode_return       # sum of rewards (as EpisodeSummary)
uint8 reason                 # TaskState.REASON_* of the end of the episode
string reason_text
string bag_path              # where the bag is on the hand's host (for people; the learner reads no files)
uint32 state_dim             # 3
uint32 action_dim            # 2
uint32 n                     # number of transitions (may be 0: an episode that ended at once)
float64[] s                  # n * state_dim
float64[] a                  # n * action_dim
float64[] r                  # n
float64[] s_next             # n * state_dim
float64[] a_next             # n * action_dim
bool[] terminal              # n: no bootstrapping from s_next
string[] policy_ids          # run-length coded policy of each transition's action: policy_ids[i] chose
uint32[] policy_counts       # the next policy_counts[i] transitions; the counts sum to n
