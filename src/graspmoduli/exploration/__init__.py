"""Where to touch next: object sets, an exploration episode (depth view + GP + candidate touches),
touch strategies (random, max-variance, learned), and the evaluation that compares them.

Strategies act on a :class:`TouchExplorer` (``choose(explorer, obs=None)``); :func:`start_episode`
draws an episode from an :class:`ObjectSet`. The Gymnasium environment built on these lives in
:mod:`graspmoduli.envs`, which imports this package (never the reverse).
"""

from graspmoduli.exploration.explorer import (
    Candidates,
    TouchExplorer,
    candidate_directions,
    observation_size,
    start_episode,
)
from graspmoduli.exploration.object_sets import ObjectSet, ObjectSetError, ObjectSpec, load_object_set
from graspmoduli.exploration.strategies import (
    GraspOracleStrategy,
    GraspVarianceStrategy,
    GreedyOracleStrategy,
    MaxVarianceStrategy,
    PolicyStrategy,
    RandomStrategy,
    TouchStrategy,
    make_strategy,
)

__all__ = ["Candidates", "GraspOracleStrategy", "GraspVarianceStrategy", "GreedyOracleStrategy", "MaxVarianceStrategy", "ObjectSet", "ObjectSetError", "ObjectSpec",
           "PolicyStrategy", "RandomStrategy", "TouchExplorer", "TouchStrategy", "candidate_directions",
           "load_object_set", "make_strategy", "observation_size", "start_episode"]
