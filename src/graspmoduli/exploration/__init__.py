"""Where to touch next: object sets, an exploration episode (depth view + GP + candidate touches),
touch strategies (random, max-variance, learned), and the evaluation that compares them.

The Gymnasium environment built on these lives in :mod:`graspmoduli.envs`.
"""

from graspmoduli.exploration.explorer import Candidates, TouchExplorer, candidate_directions
from graspmoduli.exploration.object_sets import ObjectSet, ObjectSetError, ObjectSpec, load_object_set
from graspmoduli.exploration.strategies import (
    GreedyOracleStrategy,
    MaxVarianceStrategy,
    PolicyStrategy,
    RandomStrategy,
    TouchStrategy,
    make_strategy,
)

__all__ = ["Candidates", "GreedyOracleStrategy", "MaxVarianceStrategy", "ObjectSet", "ObjectSetError", "ObjectSpec", "PolicyStrategy",
           "RandomStrategy", "TouchExplorer", "TouchStrategy", "candidate_directions", "load_object_set",
           "make_strategy"]
