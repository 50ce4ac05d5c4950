# One line of policy-iteration progress, published by the learner after every iteration.

std_msgs/Header header
uint32 iteration
uint64 samples             # samples used so far
float64 average_reward     # of the samples of this iteration
float64 regularization     # lambda chosen for LSTD (eq 2.15, 2.16)
float64 kl                 # KL divergence achieved by AC-REPS
float64 trace_sigma        # tr(Sigma) of the new policy
float64 duration_s         # wall time of the iteration
bool converged             # tr(Sigma) below the tolerance, or the iteration cap reached
string policy_id
