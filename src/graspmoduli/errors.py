"""Exceptions and warnings raised by graspmoduli.

Every error raised at a public boundary derives from :class:`GraspModuliError`, so a caller (or the
command line) can catch the library's own failures without catching programming errors. Input errors
also derive from :class:`ValueError`, so code that already catches ``ValueError`` keeps working.

Messages quote what was expected and what was received, e.g.::

    InvalidPointsError: points must have shape (N, 3) with N >= 1; received shape (0, 3)
"""

from __future__ import annotations

__all__ = [
    "DegenerateInputError",
    "EmptyLevelSetError",
    "FrameMismatchError",
    "GraspModuliError",
    "HandModelError",
    "InputDataWarning",
    "InvalidArgumentError",
    "InvalidPointsError",
    "JointLimitError",
    "JointLimitWarning",
    "MeshError",
    "MeshQualityWarning",
    "MeshUnitsError",
    "NumericalError",
    "OutOfModelCubeError",
    "UnknownLinkError",
    "UnknownObjectError",
]


class GraspModuliError(Exception):
    """Base class of every exception the library raises on purpose."""


class InvalidArgumentError(GraspModuliError, ValueError):
    """An argument has a value outside its documented range (e.g. a negative size)."""


class InvalidPointsError(InvalidArgumentError):
    """A point cloud or tensor argument has the wrong shape, dtype, or non-finite values."""


class DegenerateInputError(GraspModuliError, ValueError):
    """The input is well formed but carries too little information (collinear, duplicated, too few)."""


class OutOfModelCubeError(GraspModuliError, ValueError):
    """Points fall outside the model cube of a fixed model frame."""


class FrameMismatchError(GraspModuliError, ValueError):
    """Two objects that must share a model frame do not."""


class MeshError(GraspModuliError, ValueError):
    """A mesh could not be loaded or is unusable (empty, no faces, non-finite vertices)."""


class MeshUnitsError(MeshError):
    """A mesh whose size says its units are probably not metres (e.g. millimetres)."""


class UnknownObjectError(GraspModuliError, KeyError):
    """A built-in object name that does not exist."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else ""


class EmptyLevelSetError(GraspModuliError, ValueError):
    """An implicit function has no zero crossing on the evaluation grid (no surface to extract)."""


class HandModelError(GraspModuliError, ValueError):
    """A hand description that cannot be used (joints neither actuated nor coupled, missing joints)."""


class JointLimitError(GraspModuliError, ValueError):
    """Joint values outside the hand's limits (with ``limits="raise"``)."""


class UnknownLinkError(GraspModuliError, KeyError):
    """A link name the hand does not have."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class NumericalError(GraspModuliError, RuntimeError):
    """A numerical routine failed (e.g. a Cholesky factorisation of a non-positive-definite matrix)."""


class MeshQualityWarning(UserWarning):
    """A mesh is usable but suspicious: not watertight, degenerate faces, inconsistent winding."""


class JointLimitWarning(UserWarning):
    """Joint targets outside the limits were clamped."""


class InputDataWarning(UserWarning):
    """Legal but suspicious input, e.g. float32 points given to a float64 computation."""
