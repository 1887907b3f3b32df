"""Object sets for touch exploration: TOML files listing built-in families with size ranges and meshes.

The format is documented in ``envs/train.toml`` (shipped). :func:`load_object_set` takes a shipped
set's name (``"train"``, ``"heldout"``) or a path; :meth:`ObjectSet.sample` draws one object and pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
import trimesh

from graspmoduli._resources import data_path
from graspmoduli.errors import GraspModuliError, InvalidArgumentError
from graspmoduli.objects import BUILTIN_OBJECTS, ObjectModel, load_mesh, make_object
from graspmoduli.objects.registry import default_params

__all__ = ["ObjectSet", "ObjectSetError", "ObjectSpec", "load_object_set"]


class ObjectSetError(InvalidArgumentError):
    """An object-set file is missing, malformed, empty or names a missing mesh."""


def _range(value: Any, what: str) -> tuple[float, float]:
    if isinstance(value, (int, float)):
        v = float(value)
        lo, hi = v, v
    elif isinstance(value, list) and len(value) == 2 and all(isinstance(x, (int, float)) for x in value):
        lo, hi = float(value[0]), float(value[1])
    else:
        raise ObjectSetError(f"{what} must be a number or [lo, hi]; received {value!r}")
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ObjectSetError(f"{what} must be finite with lo <= hi; received {value!r}")
    return lo, hi


@dataclass(frozen=True)
class ObjectSpec:
    """One entry: a built-in ``family`` with parameter ranges, or a ``mesh`` path with a scale range."""

    family: str | None
    params: dict[str, tuple[float, float]]
    mesh: Path | None
    scale: tuple[float, float]
    weight: float

    @property
    def label(self) -> str:
        return self.family if self.family else self.mesh.stem  # type: ignore[union-attr]


@dataclass(frozen=True)
class ObjectSet:
    """A set of object specs and the pose distribution (yaw range in degrees, horizontal offset radius)."""

    name: str
    specs: tuple[ObjectSpec, ...]
    yaw_deg: tuple[float, float] = (0.0, 360.0)
    offset: float = 0.0
    description: str = ""
    source: str = ""
    _meshes: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_meshes(cls, paths, *, name: str = "meshes") -> ObjectSet:
        """A set of mesh files (scale 1, equal weights, the default pose distribution).

        Raises:
            ObjectSetError: a file does not exist.
        """
        missing = [str(p) for p in paths if not Path(p).exists()]
        if missing:
            raise ObjectSetError(f"mesh file(s) not found: {', '.join(missing)}")
        return cls(name=name, specs=tuple(ObjectSpec(None, {}, Path(p).resolve(), (1.0, 1.0), 1.0) for p in paths),
                   source="mesh files")

    def sample(self, rng: np.random.Generator) -> ObjectModel:
        """Draw an object (by weight), its sizes, and a pose; the mesh is in the world frame (metres)."""
        w = np.array([s.weight for s in self.specs])
        spec = self.specs[int(rng.choice(len(self.specs), p=w / w.sum()))]
        if spec.family:
            params = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in spec.params.items()}
            obj = make_object(spec.family, **params)
            mesh = obj.mesh.copy()
            name, params_out = spec.family, obj.params
        else:
            base = self._meshes.get(spec.mesh)
            if base is None:
                base = load_mesh(spec.mesh).mesh
                self._meshes[spec.mesh] = base
            s = float(rng.uniform(*spec.scale))
            mesh = base.copy()
            mesh.apply_scale(s)
            name, params_out = spec.mesh.stem, {"scale": s}  # type: ignore[union-attr]
        yaw = math.radians(float(rng.uniform(*self.yaw_deg)))
        r, phi = self.offset * math.sqrt(float(rng.uniform())), float(rng.uniform(0, 2 * math.pi))
        c = mesh.bounds.mean(axis=0)
        T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1], point=[c[0], c[1], 0.0])
        T[:2, 3] += [r * math.cos(phi) - c[0], r * math.sin(phi) - c[1]]  # centre over (offset) on the table
        mesh.apply_transform(T)
        return ObjectModel(name=name, mesh=mesh, params={**params_out, "yaw_deg": math.degrees(yaw),
                                                         "offset_m": [r * math.cos(phi), r * math.sin(phi)]},
                           source=self.source or "object set")


def load_object_set(spec: str | Path) -> ObjectSet:
    """Read an object set: a shipped name (``"train"``, ``"heldout"``, ``"library"``) or a path to a TOML file.

    Raises:
        ObjectSetError: the file is missing or malformed, lists no objects, names an unknown family or
            parameter, or a mesh file that does not exist.
    """
    text = str(spec)
    path = Path(text)
    if not path.suffix:
        try:
            path = data_path(f"envs/{text}.toml")
        except GraspModuliError as exc:
            raise ObjectSetError(f"no shipped object set {text!r} (shipped: train, heldout, library) and no such file") from exc
    if not path.exists():
        raise ObjectSetError(f"object set file {text!r} not found")
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ObjectSetError(f"cannot read object set {str(path)!r}: {exc}") from exc
    entries = doc.get("objects", [])
    if not isinstance(entries, list) or not entries:
        raise ObjectSetError(f"object set {str(path)!r} lists no [[objects]]")
    specs = []
    for i, e in enumerate(entries):
        where = f"{path.name}: objects[{i}]"
        if not isinstance(e, dict) or ("family" in e) == ("mesh" in e):
            raise ObjectSetError(f"{where} needs exactly one of 'family' or 'mesh'; received {e!r}")
        weight = float(e.get("weight", 1.0))
        if not (math.isfinite(weight) and weight > 0):
            raise ObjectSetError(f"{where}: weight must be positive; received {weight!r}")
        if "family" in e:
            fam = e["family"]
            if fam not in BUILTIN_OBJECTS:
                raise ObjectSetError(f"{where}: unknown family {fam!r}; built-in: {sorted(BUILTIN_OBJECTS)}")
            allowed = default_params(fam)
            params = {}
            for k, v in dict(e.get("params", {})).items():
                if k not in allowed:
                    raise ObjectSetError(f"{where}: {fam} has no parameter {k!r}; its parameters are {sorted(allowed)}")
                params[k] = _range(v, f"{where}.params.{k}")
            specs.append(ObjectSpec(fam, params, None, (1.0, 1.0), weight))
        else:
            mp = (path.parent / e["mesh"]).resolve()
            if not mp.exists():
                raise ObjectSetError(f"{where}: mesh file {str(mp)!r} not found")
            specs.append(ObjectSpec(None, {}, mp, _range(e.get("scale", 1.0), f"{where}.scale"), weight))
    pose = doc.get("pose", {})
    yaw = _range(pose.get("yaw_deg", [0.0, 360.0]), f"{path.name}: pose.yaw_deg")
    offset = float(pose.get("offset", 0.0))
    if not (math.isfinite(offset) and offset >= 0):
        raise ObjectSetError(f"{path.name}: pose.offset must be >= 0 metres; received {offset!r}")
    return ObjectSet(name=str(doc.get("name", path.stem)), specs=tuple(specs), yaw_deg=yaw, offset=offset,
                     description=str(doc.get("description", "")), source=str(path))
