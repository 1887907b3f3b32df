"""The registry of built-in objects, and resolution of a name-or-path to an :class:`ObjectModel`."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import trimesh

from graspmoduli.errors import InvalidArgumentError, UnknownObjectError
from graspmoduli.objects import builtin
from graspmoduli.objects.loading import MESH_SUFFIXES, load_mesh
from graspmoduli.objects.model import ObjectModel

__all__ = ["BUILTIN_OBJECTS", "default_params", "list_objects", "make_object", "resolve_object"]

#: name -> (factory, one-line description)
BUILTIN_OBJECTS: dict[str, tuple[Callable[..., trimesh.Trimesh], str]] = {
    "bottle": (builtin.bottle, "surface of revolution: body, shoulder, neck"),
    "box": (builtin.box, "rectangular box"),
    "cylinder": (builtin.cylinder, "upright circular cylinder"),
    "mug": (builtin.mug, "open cup with a toroidal handle (genus 1, not star-shaped)"),
    "sphere": (builtin.sphere, "sphere resting on the table"),
    "spray_bottle": (builtin.spray_bottle, "flat body, neck and trigger head (the seed's Fig. 2)"),
}


def list_objects() -> list[str]:
    """Sorted names of the built-in objects."""
    return sorted(BUILTIN_OBJECTS)


def default_params(name: str) -> dict[str, float]:
    """The default size parameters (metres) of a built-in family."""
    factory, _ = _lookup(name)
    sig = inspect.signature(factory)
    return {k: float(v.default) for k, v in sig.parameters.items()}


def _lookup(name: str) -> tuple[Callable[..., trimesh.Trimesh], str]:
    if name not in BUILTIN_OBJECTS:
        raise UnknownObjectError(f"unknown object {name!r}; built-in objects are: {', '.join(list_objects())}")
    return BUILTIN_OBJECTS[name]


def make_object(name: str, **params: float) -> ObjectModel:
    """Build a built-in object.

    Args:
        name: one of :func:`list_objects`.
        **params: size parameters of that family in metres (see :func:`default_params`); omitted ones
            take their defaults.

    Raises:
        UnknownObjectError: ``name`` is not built in.
        InvalidArgumentError: an unknown or invalid size parameter.
    """
    factory, _ = _lookup(name)
    allowed = default_params(name)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InvalidArgumentError(
            f"object {name!r} has no parameter(s) {unknown}; its parameters are {sorted(allowed)}"
        )
    mesh = factory(**params)
    return ObjectModel(name=name, mesh=mesh, params={**allowed, **{k: float(v) for k, v in params.items()}})


def resolve_object(spec: str | Path, *, scale: float = 1.0, pose: str = "table", table: bool = True,
                   **params: Any) -> ObjectModel:
    """Turn a built-in name or a mesh path into an :class:`ObjectModel`.

    Args:
        spec: a built-in name (``"box"``) or a path to an OBJ/STL/PLY/GLB/OFF file.
        scale: multiply a loaded mesh's coordinates by this (e.g. 0.001 for a mesh in millimetres).
            Ignored for built-in objects, whose sizes are set through ``params``.
        pose, table: how a loaded mesh is placed (:func:`~graspmoduli.objects.load_mesh`); a built-in object
            stands on the table (``table=False`` removes the table).
        **params: size parameters of a built-in family.

    Raises:
        UnknownObjectError: ``spec`` is neither a built-in name nor a mesh file path.
    """
    text = str(spec)
    if text in BUILTIN_OBJECTS:
        obj = make_object(text, **params)
        if not table:
            obj = dataclasses.replace(obj, placement={**obj.placement_json(), "table_height": None})
        return obj
    path = Path(text)
    if path.suffix.lower() in MESH_SUFFIXES or path.exists():
        return load_mesh(path, scale=scale, pose=pose, table=table)
    raise UnknownObjectError(
        f"{text!r} is neither a built-in object ({', '.join(list_objects())}) nor a mesh file "
        f"({', '.join(sorted(MESH_SUFFIXES))})"
    )
