"""Hands: differentiable kinematic chains from URDF (pytorch-kinematics) and the Schunk SDH-2."""

from graspmoduli.hands.hand import Hand, matrix_to_palm_pose, palm_pose_to_matrix
from graspmoduli.hands.sdh import FINGERS, PADS, SDH, Pad, load_sdh

__all__ = ["FINGERS", "PADS", "SDH", "Hand", "Pad", "load_sdh", "matrix_to_palm_pose", "palm_pose_to_matrix"]
