"""graspmoduli: learning-augmented grasp transfer through Grasp Moduli Spaces.

Subpackages follow the data flow: ``objects`` → ``sensing`` → ``surfaces`` → ``grasps`` / ``hands`` →
``planning`` → ``sim`` (MuJoCo validation) and ``envs`` (touch exploration). See the README and
``graspmoduli --help``.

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

__all__ = ["__version__"]
