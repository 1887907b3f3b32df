"""Locating the data shipped with the package (``envs/``, ``models/``).

A wheel carries them as ``graspmoduli/_data/{envs,models}`` (hatch ``force-include``); an editable
install reads them from the repository root. :func:`data_path` tries both.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from graspmoduli.errors import GraspModuliError

__all__ = ["data_path"]


def data_path(relative: str) -> Path:
    """Path of a shipped data file, e.g. ``data_path("models/sdh/sdh.urdf")``.

    Raises:
        GraspModuliError: the file is in neither place.
    """
    packaged = Path(str(resources.files("graspmoduli"))) / "_data" / relative
    if packaged.exists():
        return packaged
    repo = Path(__file__).resolve().parents[2] / relative
    if repo.exists():
        return repo
    raise GraspModuliError(f"data file {relative!r} not found in {packaged} or {repo}; reinstall graspmoduli")
