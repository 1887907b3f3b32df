"""Built-in object families, mesh loading and the model-frame similarity transform."""

from graspmoduli.objects.frame import ModelFrame
from graspmoduli.objects.loading import MESH_SUFFIXES, check_mesh, load_mesh
from graspmoduli.objects.model import ObjectModel
from graspmoduli.objects.registry import (
    BUILTIN_OBJECTS,
    default_params,
    list_objects,
    make_object,
    resolve_object,
)

__all__ = [
    "BUILTIN_OBJECTS",
    "MESH_SUFFIXES",
    "ModelFrame",
    "ObjectModel",
    "check_mesh",
    "default_params",
    "list_objects",
    "load_mesh",
    "make_object",
    "resolve_object",
]
