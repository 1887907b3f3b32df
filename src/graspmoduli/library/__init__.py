"""Grasp libraries: prototype shapes with grasps that held in MuJoCo, found automatically from an object set.

:func:`build_library` builds one on Ray (or serially); :class:`GraspLibrary` loads it (the shipped
``models/grasp_library`` by default) and ranks its prototypes for a new object's estimate;
:func:`graspmoduli.grasp` carries the nearest prototypes' grasps to the new object.
"""

from graspmoduli.library.build import BuildSettings, build_library, coverage_curve
from graspmoduli.library.embedding import Embedding, distances, embed
from graspmoduli.library.matching import (
    CARRY_TEXELS,
    TRANSFER_SETTINGS,
    Carried,
    aim_at_first_grasp,
    built_steps,
    carry,
    carry_nearest,
    grasp_points,
)
from graspmoduli.library.store import FORMAT_VERSION, GraspLibrary, LibraryError, Prototype

__all__ = ["CARRY_TEXELS", "FORMAT_VERSION", "TRANSFER_SETTINGS", "BuildSettings", "Carried", "Embedding", "GraspLibrary",
           "LibraryError", "Prototype", "aim_at_first_grasp", "build_library", "built_steps", "carry", "carry_nearest",
           "coverage_curve", "distances", "embed", "grasp_points"]
