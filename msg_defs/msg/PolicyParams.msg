# Gaussian policy pi(a|s) = N(phi(s) theta_mu, Sigma) (thesis eq 2.17): everything a receiver
# needs to rebuild it without any other file.

std_msgs/Header header
string policy_id          # unique id of this policy (run + iteration)
uint32 iteration          # policy-iteration count that produced it (0: initial random policy)
FeatureSpec features      # state features phi(s), D state features
uint32 action_dim         # A
float64[] theta_mu        # D*A, row-major (D rows, A columns)
float64[] sigma           # A*A covariance, row-major, symmetric positive definite
float64[] action_lower    # A lower action bounds (samples are clipped)
float64[] action_upper    # A upper action bounds
