"""graspmoduli: learning-augmented grasp transfer through Grasp Moduli Spaces.

The top level holds the pipeline's verbs and the values that cross it::

    import graspmoduli as gm
    box, bottle = gm.make_object("box"), gm.make_object("spray_bottle")
    src = gm.plan(gm.reconstruct(box, touches=5, seed=0))
    res = gm.transfer(src, target=gm.reconstruct(bottle, touches=5, seed=1))
    report = gm.validate(res.grasp, bottle)

Subpackages follow the data flow: ``objects`` → ``sensing`` → ``surfaces`` → ``grasps`` / ``hands`` →
``planning`` → ``library`` (prototype grasps) → ``sim`` (MuJoCo validation), ``exploration`` and ``envs`` (touch exploration), and
``pipeline`` (one function per job, re-exported here). The names below are imported on first use, so
``import graspmoduli`` stays cheap for the command line.

MuJoCo chooses its OpenGL backend once, when it is first imported (pytorch-kinematics imports it
with the hand models). On a headless machine (no ``DISPLAY``) with ``MUJOCO_GL`` unset and an EGL
library present, this package sets ``MUJOCO_GL=egl`` before that happens, so offscreen rendering
works; set ``MUJOCO_GL`` yourself (``osmesa``, ``glfw``) to override. Without EGL nothing is set and
rendering is reported as unavailable (the rest does not need OpenGL).

From torch 2.14 on, importing GPyTorch's ``linear_operator`` (which decorates functions with
``torch.jit.script``) emits a FutureWarning that users of this package cannot act on and that broke the
command line's one-line errors; that one message is filtered here, nothing else.
"""

import ctypes.util as _ctypes_util
import os as _os
import warnings as _warnings

_warnings.filterwarnings("ignore", message=r"`torch\.jit\.script` is deprecated", category=FutureWarning)

if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY") and _ctypes_util.find_library("EGL"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

_EXPORTS = {
    "Deformation": "graspmoduli.pipeline",
    "ExplorationReport": "graspmoduli.pipeline",
    "GraspLibrary": "graspmoduli.library",
    "HandGrasp": "graspmoduli.hands",
    "LibraryGraspResult": "graspmoduli.pipeline",
    "ObjectModel": "graspmoduli.objects",
    "PlanResult": "graspmoduli.pipeline",
    "Reconstruction": "graspmoduli.pipeline",
    "TransferResult": "graspmoduli.pipeline",
    "ValidationReport": "graspmoduli.pipeline",
    "deform": "graspmoduli.pipeline",
    "explore": "graspmoduli.pipeline",
    "grasp": "graspmoduli.pipeline",
    "list_objects": "graspmoduli.objects",
    "load_hand": "graspmoduli.hands",
    "load_mesh": "graspmoduli.objects",
    "make_object": "graspmoduli.objects",
    "observe": "graspmoduli.pipeline",
    "plan": "graspmoduli.pipeline",
    "reconstruct": "graspmoduli.pipeline",
    "transfer": "graspmoduli.pipeline",
    "validate": "graspmoduli.pipeline",
}

__all__ = [
    "Deformation",
    "ExplorationReport",
    "GraspLibrary",
    "HandGrasp",
    "LibraryGraspResult",
    "ObjectModel",
    "PlanResult",
    "Reconstruction",
    "TransferResult",
    "ValidationReport",
    "__version__",
    "deform",
    "explore",
    "grasp",
    "list_objects",
    "load_hand",
    "load_mesh",
    "make_object",
    "observe",
    "plan",
    "reconstruct",
    "transfer",
    "validate",
]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'graspmoduli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
