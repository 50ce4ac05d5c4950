"""Learning core of the thesis (ch. 2-3): RBF features, LSTD-Q, AC-REPS, policies, policy iteration,
and the toy system of eq 3.1. Plain numpy/scipy, no ROS import.

Main entry points:

- :mod:`.features` -- ``RBFFeatures``, ``ProductFeatures``, ``features_from_dict``, ``reduce_grid``
- :mod:`.lstd` -- ``lstd_statistics``, ``lstd_solve``, ``search_lambda``, ``mstde``, ``td_errors``,
  ``LSTDAccumulator``
- :mod:`.acreps` -- ``reps_dual``, ``acreps_weights``, ``weighted_mean_fit``, ``weighted_covariance``
- :mod:`.policy` -- ``GaussianPolicy``, ``GreedyPolicy``, ``policy_from_dict``
- :mod:`.improvement` -- ``ACREPS``, ``EpsilonGreedy``, ``Greedy`` (improvement steps)
- :mod:`.samples` -- ``check_transitions``, ``RecentSamples``
- :mod:`.iteration` -- ``PolicyIteration``, ``run_policy_iteration``
- :mod:`.config` -- ``load_config``, ``learner_config``
- :mod:`.toy` -- ``ToySystem``
"""

from .acreps import acreps_weights, kl_to_sampling, reps_dual, weighted_covariance, weighted_mean_fit
from .config import learner_config, load_config
from .features import ProductFeatures, RBFFeatures, features_from_dict, grid_bandwidth, reduce_grid
from .improvement import ACREPS, EpsilonGreedy, Greedy, improvement_from_config, improvement_from_dict
from .iteration import PolicyIteration, run_policy_iteration
from .lstd import LSTDAccumulator, lstd_solve, lstd_statistics, mse, mstde, search_lambda, td_errors
from .policy import GaussianPolicy, GreedyPolicy, policy_from_dict
from .toy import ToySystem

__all__ = [
    "acreps_weights", "kl_to_sampling", "reps_dual", "weighted_covariance", "weighted_mean_fit",
    "learner_config", "load_config", "ProductFeatures", "RBFFeatures", "features_from_dict",
    "grid_bandwidth", "reduce_grid", "PolicyIteration", "run_policy_iteration", "LSTDAccumulator",
    "lstd_solve", "lstd_statistics", "mstde", "search_lambda", "GaussianPolicy", "GreedyPolicy",
    "policy_from_dict", "ToySystem", "ACREPS", "EpsilonGreedy", "Greedy", "improvement_from_config",
    "improvement_from_dict", "mse", "td_errors",
]
