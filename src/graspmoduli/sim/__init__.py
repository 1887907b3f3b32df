"""MuJoCo validation of grasps: the SDH and the true object mesh, lift-and-disturb protocol.

* :func:`build_scene` — the SDH MJCF welded to a mocap body, the object as a free body (convex parts).
* :class:`Protocol`, :func:`validate_grasp` — the protocol, every number explicit (see
  :mod:`graspmoduli.sim.protocol`).
* :func:`validate_many` — many grasps in several processes.
* :func:`render_keyframes` — offscreen frames where OpenGL works.
"""

from graspmoduli.sim.batch import ValidationJob, validate_many
from graspmoduli.sim.protocol import DIRECTIONS, Protocol, ValidationResult, validate_grasp
from graspmoduli.sim.render import RenderUnavailableError, render_keyframes
from graspmoduli.sim.scene import CONTACT_GROUPS, HAND_ACTUATED, SIM_HANDS, SimScene, build_scene, convex_parts

__all__ = [
           "CONTACT_GROUPS",
           "DIRECTIONS",
           "HAND_ACTUATED",
           "SIM_HANDS",
           "Protocol",
           "RenderUnavailableError",
           "SimScene",
           "ValidationJob",
           "ValidationResult",
           "build_scene",
           "convex_parts",
           "render_keyframes",
           "validate_grasp",
           "validate_many",
]
