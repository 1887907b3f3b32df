"""The grasp library on disk: prototype shapes, each with grasps that held in MuJoCo, and how it was built.

A library is a folder::

    library.json     format_version, name, version, settings, the build's coverage, one record per prototype
                     (its object, what the robot saw of it, its embedding's origin and extent, its grasps
                     as grasp.json records with their MuJoCo verdicts)
    prototypes.npz   per prototype: the observation (visual, haptic, normals, camera), the embedding's packed
                     occupancy at every yaw (:mod:`graspmoduli.library.embedding`), the true mesh
    MODEL_CARD.md    how it was built, coverage, version, the command that rebuilds it
    coverage.json / coverage.png   coverage against the number of prototypes (greedy, random, bounding box)

:meth:`GraspLibrary.load` reads it (the shipped ``models/grasp_library`` by default) and refuses another
format version or an empty library.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import trimesh

from graspmoduli._resources import data_path
from graspmoduli.errors import GraspModuliError, InvalidArgumentError
from graspmoduli.hands.grasp import HandGrasp
from graspmoduli.library.embedding import CELLS, SIDE, YAWS, Embedding, alignment, distances
from graspmoduli.objects.model import ObjectModel
from graspmoduli.sensing.observation import Observation

__all__ = ["FORMAT_VERSION", "GraspLibrary", "LibraryError", "Prototype", "transform_grasps",
           "transform_observation", "write_text_atomic"]

#: the on-disk format this code reads and writes (``library.json``'s ``format_version``)
FORMAT_VERSION = 1


class LibraryError(InvalidArgumentError):
    """A grasp library is missing, of another format version, malformed or empty."""


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` and a newline to a temporary name beside ``path``, then rename it: never half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text + "\n")
    tmp.replace(path)


def transform_observation(obs: Observation, T: np.ndarray) -> Observation:
    """The observation moved rigidly by the world transform ``T (4, 4)``."""
    R, t = T[:3, :3], T[:3, 3]
    vis = obs.visual.numpy() @ R.T + t
    hap = obs.haptic.numpy() @ R.T + t
    nrm = obs.haptic_normals.numpy() @ R.T
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)  # exactly unit again after the rotation
    cam = None if obs.T_world_camera is None else T @ np.asarray(obs.T_world_camera)
    return Observation.from_arrays(vis, hap, nrm, cam)


def transform_grasps(grasps: HandGrasp, T: np.ndarray) -> HandGrasp:
    """The grasps moved rigidly with their object by ``T (4, 4)`` (joint angles unchanged)."""
    Tt = torch.as_tensor(T, dtype=torch.float64)
    R, t = Tt[:3, :3], Tt[:3, 3]
    return HandGrasp(grasps.hand, grasps.joint_names, Tt @ grasps.T_world_palm, grasps.q.clone(),
                     grasps.contacts @ R.T + t, grasps.normals @ R.T, grasps.quality.clone(), grasps.object,
                     grasps.made_by, dict(grasps.extra))


@dataclass(frozen=True, eq=False)
class Prototype:
    """One prototype shape: what the robot saw of it, its embedding and its grasps (every one held in MuJoCo).

    Attributes:
        name: ``"{index}:{object}"`` — the training shape it is, e.g. ``"17:box"``.
        object: the true object (mesh in the world frame, metres; the params it was made with).
        observation: the depth view and touches its grasps were planned on.
        embedding: its :class:`~graspmoduli.library.embedding.Embedding` at every yaw.
        grasps: ``(G,)`` the grasps, on its world placement.
        grasp_info: per grasp: ``approach`` (``"top"`` / ``"side"``), estimated ``quality``, ``physics`` (the
            MuJoCo verdict on the true mesh), ``transfers`` (neighbours it was carried to and how many held).
    """

    name: str
    object: ObjectModel
    observation: Observation
    embedding: Embedding
    grasps: HandGrasp
    grasp_info: list[dict[str, Any]] = field(default_factory=list)

    def aligned(self, query: Embedding, j: int) -> tuple[np.ndarray, Observation, HandGrasp]:
        """``(T (4, 4), observation, grasps)`` of this prototype rotated by yaw row ``j`` onto ``query``."""
        T = alignment(self.embedding, query, j)
        return T, transform_observation(self.observation, T), transform_grasps(self.grasps, T)


class GraspLibrary:
    """Prototypes with grasps, ranked by shape distance to a new object's estimate.

    Use :meth:`load` (the shipped library by default) and :meth:`rank`; ``graspmoduli grasp`` and
    :func:`graspmoduli.grasp` carry the top prototypes' grasps to the new shape.
    """

    def __init__(self, prototypes: list[Prototype], meta: dict[str, Any], path: Path | None = None) -> None:
        if not prototypes:
            raise LibraryError(f"the grasp library{'' if path is None else ' ' + str(path)} has no prototypes; "
                               "build one with `graspmoduli library build`")
        self.prototypes, self.meta, self.path = prototypes, meta, path

    def __len__(self) -> int:
        return len(self.prototypes)

    @property
    def n_grasps(self) -> int:
        return sum(len(p.grasps) for p in self.prototypes)

    # ------------------------------------------------------------------ ranking
    def rank(self, query: Embedding) -> list[tuple[int, float, int]]:
        """Prototypes nearest ``query`` first: ``(index, distance cm³, yaw row)``."""
        D, J = distances([query], [p.embedding for p in self.prototypes])
        order = np.argsort(D[0], kind="stable")
        return [(int(i), float(D[0, i]), int(J[0, i])) for i in order]

    # ------------------------------------------------------------------ disk
    @classmethod
    def load(cls, path: str | Path | None = None) -> GraspLibrary:
        """Read a library folder (default: the shipped ``models/grasp_library``).

        Raises:
            LibraryError: the folder or its files are missing, another format version, malformed, or empty.
        """
        if path is None:
            try:
                folder = data_path("models/grasp_library")
            except GraspModuliError as exc:
                raise LibraryError("the shipped grasp library is missing; reinstall graspmoduli") from exc
        else:
            folder = Path(path)
        meta_file, arrays_file = folder / "library.json", folder / "prototypes.npz"
        if not meta_file.exists():
            raise LibraryError(f"{str(folder)!r} is not a grasp library (no library.json)")
        try:
            meta = json.loads(meta_file.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise LibraryError(f"cannot read {str(meta_file)!r}: {exc}") from exc
        version = meta.get("format_version") if isinstance(meta, dict) else None
        if version != FORMAT_VERSION:
            raise LibraryError(f"{str(meta_file)!r} is grasp-library format version {version!r}; this graspmoduli "
                               f"reads version {FORMAT_VERSION}: rebuild it with `graspmoduli library build` or use "
                               "a matching graspmoduli")
        grid = meta.get("embedding", {})
        if grid.get("cells") != CELLS or grid.get("side_m") != SIDE or grid.get("yaws") != YAWS:
            raise LibraryError(f"{str(meta_file)!r} was built with embedding grid {grid}; this graspmoduli uses "
                               f"cells={CELLS}, side_m={SIDE}, yaws={YAWS}")
        records = meta.get("prototypes", [])
        if not records:
            raise LibraryError(f"the grasp library {str(folder)!r} has no prototypes; build one with "
                               "`graspmoduli library build`")
        try:
            arr = np.load(arrays_file)
            protos = [_prototype(rec, arr, i) for i, rec in enumerate(records)]
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise LibraryError(f"the grasp library {str(folder)!r} is malformed: {exc}") from exc
        return cls(protos, meta, folder)

    def save(self, folder: str | Path) -> None:
        """Write ``library.json`` and ``prototypes.npz`` into ``folder`` (which must exist)."""
        folder = Path(folder)
        arrays: dict[str, np.ndarray] = {}
        records = []
        for i, p in enumerate(self.prototypes):
            o = p.observation
            arrays[f"{i}/visual"] = o.visual.numpy()
            arrays[f"{i}/haptic"] = o.haptic.numpy()
            arrays[f"{i}/haptic_normals"] = o.haptic_normals.numpy()
            arrays[f"{i}/T_world_camera"] = np.eye(4) if o.T_world_camera is None else np.asarray(o.T_world_camera)
            arrays[f"{i}/bits"] = p.embedding.bits
            arrays[f"{i}/vertices"] = np.asarray(p.object.mesh.vertices)
            arrays[f"{i}/faces"] = np.asarray(p.object.mesh.faces)
            records.append({"name": p.name, "object": p.object.name, "params": p.object.params,
                            "object_source": p.object.source, "origin": p.embedding.origin.tolist(),
                            "extent_m": p.embedding.extent.tolist(), "has_camera": o.T_world_camera is not None,
                            "grasps": [{**p.grasps.to_json(g), **p.grasp_info[g]} for g in range(len(p.grasps))]})
        meta = {**self.meta, "format_version": FORMAT_VERSION, "prototypes": records,
                "embedding": {"cells": CELLS, "side_m": SIDE, "yaws": YAWS}}
        tmp = folder / "prototypes.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        tmp.replace(folder / "prototypes.npz")
        write_text_atomic(folder / "library.json", json.dumps(meta, indent=1, sort_keys=True))

    def info(self) -> str:
        """A few lines: what it holds, how it was built, its coverage."""
        m = self.meta
        cov = m.get("coverage", {})
        lines = [f"grasp library {m.get('name', '?')} v{m.get('version', '?')} (format {FORMAT_VERSION})"
                 + ("" if self.path is None else f" at {self.path}"),
                 f"  {len(self)} prototypes, {self.n_grasps} grasps (each held in MuJoCo on its prototype)",
                 (f"  built from {m.get('n_shapes', '?')} shapes of set {m.get('set', '?')!r} "
                  f"(seed {m.get('seed', '?')}); command: {m.get('command', '?')}")]
        if cov:
            lines.append(f"  coverage of the training shapes: {cov.get('physics', 0) * 100:.0f} % hold in MuJoCo, "
                         f"{cov.get('estimate', 0) * 100:.0f} % force closed on the estimate (nearest "
                         f"{m.get('settings', {}).get('tries', '?')} prototypes tried)")
        for p in self.prototypes:
            # each grasp's type (a library that records none planned three-finger grasps) and approach
            kinds = ", ".join(f"{g.get('grasp_type', 'three_finger')} from "
                              + ("above" if g.get("approach") == "top" else g.get("approach", "?"))
                              for g in p.grasp_info)
            n = len(p.grasps)
            lines.append(f"  {p.name:<22} {n} grasp{'' if n == 1 else 's'} ({kinds}); extent "
                         + " x ".join(f"{v * 100:.1f}" for v in p.embedding.extent) + " cm")
        return "\n".join(lines)


def _prototype(rec: dict[str, Any], arr, i: int) -> Prototype:
    mesh = trimesh.Trimesh(arr[f"{i}/vertices"], arr[f"{i}/faces"], process=False)
    obj = ObjectModel(name=rec["object"], mesh=mesh, params=rec.get("params", {}),
                      source=rec.get("object_source", "grasp library"))
    obs = Observation.from_arrays(arr[f"{i}/visual"], arr[f"{i}/haptic"], arr[f"{i}/haptic_normals"],
                                  arr[f"{i}/T_world_camera"] if rec.get("has_camera", True) else None)
    emb = Embedding(np.asarray(rec["origin"], dtype=float), arr[f"{i}/bits"], np.asarray(rec["extent_m"], dtype=float))
    if emb.bits.shape != (YAWS, (CELLS**3 + 7) // 8):
        raise ValueError(f"prototype {i}: embedding of shape {emb.bits.shape}")
    gs = [HandGrasp.from_json(g, where=f"prototype {i} grasp {k}") for k, g in enumerate(rec["grasps"])]
    if not gs:
        raise ValueError(f"prototype {i} ({rec.get('name')}) has no grasps")
    grasps = HandGrasp.concat(gs, object=rec["object"], made_by="library")
    info = [{k: v for k, v in g.items() if k in ("approach", "grasp_type", "estimate_quality", "physics", "transfers")}
            for g in rec["grasps"]]
    return Prototype(rec["name"], obj, obs, emb, grasps, info)
