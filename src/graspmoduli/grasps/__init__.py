"""Grasps: the Grasp value type, friction cones and the exact L1 (Ferrari–Canny) quality."""

from graspmoduli.grasps.cones import cone_forces, contact_wrenches, default_tangents
from graspmoduli.grasps.grasp import Grasp
from graspmoduli.grasps.incremental import IncrementalQuality
from graspmoduli.grasps.lipschitz import (
    certified_radius,
    linearisation_error_bound,
    lipschitz_bound,
    quality_bounds,
    transport_tangents,
)
from graspmoduli.grasps.quality import active_facet, l1_quality, min_norm_point, quality_from_wrenches

__all__ = [
    "Grasp",
    "IncrementalQuality",
    "active_facet",
    "certified_radius",
    "cone_forces",
    "contact_wrenches",
    "default_tangents",
    "l1_quality",
    "linearisation_error_bound",
    "lipschitz_bound",
    "min_norm_point",
    "quality_bounds",
    "quality_from_wrenches",
    "transport_tangents",
]
