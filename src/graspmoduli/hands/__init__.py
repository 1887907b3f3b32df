"""Hands: differentiable kinematic chains from URDF (pytorch-kinematics), the Schunk SDH-2, and the
:class:`HandGrasp` value type (palm pose, joints, contacts, Q) with its ``grasp.json`` format."""

from graspmoduli.hands.grasp import GRASP_FORMAT, GRASP_FORMAT_VERSION, HandGrasp
from graspmoduli.hands.hand import GraspType, Hand, matrix_to_palm_pose, palm_pose_to_matrix
from graspmoduli.hands.registry import DEFAULT_HAND, HANDS, load_hand
from graspmoduli.hands.sdh import FINGERS, PADS, SDH, Pad, load_sdh

__all__ = [
    "DEFAULT_HAND",
    "FINGERS",
    "GRASP_FORMAT",
    "GRASP_FORMAT_VERSION",
    "HANDS",
    "GraspType",
    "PADS",
    "SDH",
    "Hand",
    "HandGrasp",
    "Pad",
    "load_hand",
    "load_sdh",
    "matrix_to_palm_pose",
    "palm_pose_to_matrix",
]
