"""Sensing: a single-view depth camera, haptic touches and the :class:`Observation` they produce."""

from graspmoduli.sensing.camera import CameraIntrinsics, DepthCamera, DepthScan, kinect_depth_sigma, look_at
from graspmoduli.sensing.observation import Observation, observe
from graspmoduli.sensing.touch import ProbeTouch, TouchResult, TouchSensor, random_approach_rays

__all__ = [
    "CameraIntrinsics",
    "DepthCamera",
    "DepthScan",
    "Observation",
    "ProbeTouch",
    "TouchResult",
    "TouchSensor",
    "kinect_depth_sigma",
    "look_at",
    "observe",
    "random_approach_rays",
]
