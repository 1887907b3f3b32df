"""The pipeline: one function per job, from an object to a grasp checked in physics.

    observe → reconstruct → plan / transfer → validate;  deform (Fig. 2);  explore (touch strategies)

Each returns a typed result (:mod:`graspmoduli.pipeline.results`) with ``to_json()`` and ``save(out)``; the
command line, the scripts and the tests call these functions. They are re-exported by :mod:`graspmoduli`.
"""

from graspmoduli.pipeline.checking import GraspObjectMismatchWarning, validate
from graspmoduli.pipeline.exploring import explore
from graspmoduli.pipeline.grasping import plan, transfer
from graspmoduli.pipeline.results import (
    Deformation,
    ExplorationReport,
    PlanResult,
    Reconstruction,
    TransferResult,
    ValidationReport,
)
from graspmoduli.pipeline.sensing import as_object, deform, observe, reconstruct

__all__ = [
    "Deformation",
    "ExplorationReport",
    "GraspObjectMismatchWarning",
    "PlanResult",
    "Reconstruction",
    "TransferResult",
    "ValidationReport",
    "as_object",
    "deform",
    "explore",
    "observe",
    "plan",
    "reconstruct",
    "transfer",
    "validate",
]
