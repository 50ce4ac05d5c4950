# Gaussian RBF features (thesis eq 2.5) with diagonal covariances, complete enough to rebuild
# the feature map: either an equally spaced grid (eq 2.6) or explicit centres.

uint8 KIND_GRID = 0       # centres on the grid given by lower, upper, counts
uint8 KIND_CENTRES = 1    # centres listed explicitly in centres

uint8 kind
uint32 dim                # K, input dimension
float64[] lower           # K lower bounds of the grid (also used for KIND_CENTRES as the data range)
float64[] upper           # K upper bounds
uint32[] counts           # K features per dimension (KIND_GRID)
float64[] variances       # K diagonal entries sigma_k^2 of the RBF covariance
float64[] centres         # n*K, row-major (KIND_CENTRES; also the reduced grid's kept centres)
