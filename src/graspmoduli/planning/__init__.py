"""Planning: grasps from scratch and grasps carried along shape paths, one concept per module.

* :mod:`~graspmoduli.planning.objective` — the hand-grasp energy on an implicit surface;
* :mod:`~graspmoduli.planning.optimizers` — the optimisers behind one ``minimize``;
* :mod:`~graspmoduli.planning.planner` — simulated annealing + refinement from scratch (the baseline);
* :mod:`~graspmoduli.planning.transfer` — the hand-level continuation along γ(t);
* :mod:`~graspmoduli.planning.contact_transfer` — the contact-level transfer (no hand);
* :mod:`~graspmoduli.planning.criteria` — the success rule and the true-mesh score.
"""

from graspmoduli.planning.contact_transfer import ContactStep, transfer_contacts
from graspmoduli.planning.criteria import (
    SUCCESS_PENETRATION,
    SUCCESS_RESIDUAL,
    SUCCESS_RULE,
    GraspabilityWarning,
    TrueMeshScore,
    check_graspable,
    succeeded,
    true_mesh_score,
)
from graspmoduli.planning.objective import GraspTerms, HandGraspObjective, objective_on
from graspmoduli.planning.optimizers import METHODS, LBFGSMemory, minimize
from graspmoduli.planning.planner import plan_grasp, preshape_states
from graspmoduli.planning.transfer import HandStep, check_tracking, nearest_texels, transfer_hand
from graspmoduli.planning.verify import VERIFY_TOLERANCE, Verified, VerifyRound, close_along, verify_grasp

__all__ = [
    "VERIFY_TOLERANCE",
    "Verified",
    "VerifyRound",
    "close_along",
    "verify_grasp",
    "METHODS",
    "SUCCESS_PENETRATION",
    "SUCCESS_RESIDUAL",
    "SUCCESS_RULE",
    "ContactStep",
    "GraspTerms",
    "GraspabilityWarning",
    "HandGraspObjective",
    "HandStep",
    "LBFGSMemory",
    "TrueMeshScore",
    "check_graspable",
    "check_tracking",
    "minimize",
    "nearest_texels",
    "objective_on",
    "plan_grasp",
    "preshape_states",
    "succeeded",
    "transfer_contacts",
    "transfer_hand",
    "true_mesh_score",
]
