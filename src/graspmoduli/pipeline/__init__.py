"""The pipeline: one function per job, from an object to a grasp checked in physics.

    observe → reconstruct → plan / transfer / grasp (from a grasp library) → validate;  deform (Fig. 2);  explore (touch strategies)

Each returns a typed result (:mod:`graspmoduli.pipeline.results`) with ``to_json()`` and ``save(out)``; the
command line, the scripts and the tests call these functions. They are re-exported by :mod:`graspmoduli`.
"""

from graspmoduli.pipeline.checking import GraspObjectMismatchWarning, validate
from graspmoduli.pipeline.exploring import explore
from graspmoduli.pipeline.grasping import plan, transfer
from graspmoduli.pipeline.library import NoLibraryGraspError, grasp
from graspmoduli.pipeline.results import (
    Deformation,
    ExplorationReport,
    LibraryGraspResult,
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
    "LibraryGraspResult",
    "NoLibraryGraspError",
    "PlanResult",
    "Reconstruction",
    "TransferResult",
    "ValidationReport",
    "as_object",
    "deform",
    "explore",
    "grasp",
    "observe",
    "plan",
    "reconstruct",
    "transfer",
    "validate",
]
