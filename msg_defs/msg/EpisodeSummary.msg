# Announced by the sample collector when an episode's bag is complete on disk.

std_msgs/Header header
uint32 episode_id
uint32 steps               # samples (task states) recorded
float64 episode_return     # sum of rewards
uint8 reason               # TaskState.REASON_* of the end of the episode
string reason_text
string policy_id
string bag_path            # path of the finished bag folder
