"""Planning: grasp transfer along shape paths (contact level and SDH hand level) and a sampling planner."""

from graspmoduli.planning.contact_transfer import ContactStep, project_to_surface, transfer_contacts, volume_centroid
from graspmoduli.planning.hand_transfer import DEFAULT_TEXELS, HandStep, grasp_record, plan_grasp, transfer_hand
from graspmoduli.planning.objective import GraspTerms, HandGraspObjective, SurfaceDistance, surface_functions
from graspmoduli.planning.optimizers import METHODS, LBFGSMemory, minimize

__all__ = [
    "DEFAULT_TEXELS",
    "METHODS",
    "ContactStep",
    "GraspTerms",
    "HandGraspObjective",
    "HandStep",
    "LBFGSMemory",
    "SurfaceDistance",
    "grasp_record",
    "minimize",
    "plan_grasp",
    "project_to_surface",
    "surface_functions",
    "transfer_contacts",
    "transfer_hand",
    "volume_centroid",
]
