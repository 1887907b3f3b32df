"""A MuJoCo scene for grasp validation: the SDH welded to a mocap body, and one free object.

Built with :class:`mujoco.MjSpec` from the shipped ``models/sdh/sdh.xml`` (the same table that writes the
URDF, so the simulated hand is the kinematic hand the planner optimised):

* **Hand.** The palm body gets a free joint and is welded (identity relative pose) to a mocap body
  ``hand_mocap``; moving the mocap moves the hand through the weld, so the hand has the palm's real
  inertia but follows a commanded pose. Fingers are driven by the MJCF's position actuators (gain
  ``kp`` N·m/rad, critically damped); the coupled finger_21 follows the knuckle by the MJCF's equality.
  Hand geoms use solimp ``[0.5, 0.99, 1e-4]`` and solref ``[0.005, 1]`` (BODex / DexGraspBench).
* **Object.** A free body with the true mesh's mass (parameter), centre of mass and inertia (from the
  mesh at uniform density). MuJoCo collides a mesh geom as its **convex hull**, so a non-convex mesh is
  first split into convex parts by CoACD (:func:`convex_parts`, ``method="coacd"``); a convex mesh is
  used as it is. ``method="hull"`` keeps MuJoCo's own handling (one hull; a mug's handle opening is
  then filled). Friction ``(sliding, torsional, rolling) = (0.6, 0.02, 1e-4)`` by default, condim 4
  (sliding + torsional), elliptic cones.
* **Options.** timestep 4 ms, ``implicitfast``, ``impratio`` 10, 2 noslip iterations, gravity off
  (the protocol applies forces instead), MuJoCo's native convex collision (the default).

**Contact groups.** Each hand geom belongs to one of :data:`CONTACT_GROUPS`, by its body: the proximal
and distal links of finger 1 (``sdh_finger_12/13_link``) → ``"finger_1"``, of finger 2
(``sdh_finger_22/23_link``) → ``"finger_2"``, of the thumb (``sdh_thumb_2/3_link``) → ``"thumb"``; the
palm and the three finger bases (``sdh_finger_11/21_link``, ``sdh_thumb_1_link``: the knuckle housings on
the palm's face, which turn about the palm normal and cannot press on an object) → ``"palm"``. The
protocol's holding check (:mod:`graspmoduli.sim.protocol`) counts the groups in contact.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from graspmoduli._resources import data_path
from graspmoduli.errors import InvalidArgumentError, MeshError

__all__ = ["CONTACT_GROUPS", "HAND_ACTUATED", "SIM_HANDS", "SimScene", "build_scene", "convex_parts"]

#: the hands this module has a MuJoCo model for
SIM_HANDS = ("sdh",)
#: the SDH's actuated joints in q order (SDHLibrary axes; the same order as ``load_sdh().actuated``)
HAND_ACTUATED = ("sdh_knuckle_joint", "sdh_finger_22_joint", "sdh_finger_23_joint", "sdh_thumb_2_joint",
                 "sdh_thumb_3_joint", "sdh_finger_12_joint", "sdh_finger_13_joint")
_MIMIC = {"sdh_finger_21_joint": "sdh_knuckle_joint"}
#: the hand's contact groups (module docstring), in report order
CONTACT_GROUPS = ("finger_1", "finger_2", "thumb", "palm")
_GROUP_OF_BODY = {"sdh_palm_link": "palm", "sdh_finger_11_link": "palm", "sdh_finger_21_link": "palm",
                  "sdh_thumb_1_link": "palm", "sdh_finger_12_link": "finger_1", "sdh_finger_13_link": "finger_1",
                  "sdh_finger_22_link": "finger_2", "sdh_finger_23_link": "finger_2",
                  "sdh_thumb_2_link": "thumb", "sdh_thumb_3_link": "thumb"}
_HAND_SOLIMP = (0.5, 0.99, 1e-4, 0.5, 2.0)
_HAND_SOLREF = (0.005, 1.0)


def mesh_key(mesh: trimesh.Trimesh) -> str:
    h = hashlib.sha1(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def _cache_dir() -> Path | None:
    root = os.environ.get("GRASPMODULI_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "graspmoduli")
    return Path(root) / "coacd" if root else None


@lru_cache(maxsize=32)
def _coacd_cached(key: str, vertices: bytes, faces: bytes, n_vertices: int, threshold: float,
                  max_parts: int, seed: int) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """CoACD parts, memoised in the process and on disk (``$GRASPMODULI_CACHE`` or ~/.cache/graspmoduli)."""
    tag = f"{key}_{threshold:g}_{max_parts}_{seed}_coacd{_coacd_version()}.npz"
    folder = _cache_dir()
    if folder is not None and (folder / tag).exists():
        try:
            with np.load(folder / tag) as z:
                n = int(z["n"])
                return tuple((z[f"v{i}"], z[f"f{i}"]) for i in range(n))
        except (OSError, ValueError, KeyError):
            pass  # a broken cache file: recompute
    import coacd

    coacd.set_log_level("error")
    v = np.frombuffer(vertices, dtype=np.float64).reshape(n_vertices, 3)
    f = np.frombuffer(faces, dtype=np.int64).reshape(-1, 3)
    parts = coacd.run_coacd(coacd.Mesh(v, f), threshold=threshold, max_convex_hull=max_parts, seed=seed)
    out = tuple((np.asarray(pv, dtype=float), np.asarray(pf, dtype=np.int64)) for pv, pf in parts)
    if folder is not None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            arrays = {f"v{i}": pv for i, (pv, _) in enumerate(out)} | {f"f{i}": pf for i, (_, pf) in enumerate(out)}
            tmp = folder / f".{tag}.{os.getpid()}.npz"
            np.savez(tmp, n=len(out), **arrays)
            os.replace(tmp, folder / tag)
        except OSError:
            pass  # read-only home: no disk cache
    return out


def _coacd_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coacd")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def convex_parts(mesh: trimesh.Trimesh, *, method: str = "auto", threshold: float = 0.05, max_parts: int = 16,
                 seed: int = 0) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` for collision.

    Args:
        mesh: watertight triangle mesh, world frame, metres.
        method: ``"auto"`` (the mesh itself when convex, else CoACD), ``"coacd"`` (always decompose) or
            ``"hull"`` (one convex hull: what MuJoCo does with a raw mesh geom).
        threshold: CoACD's concavity threshold (smaller: more, tighter parts).
        max_parts: upper bound on the number of parts.
        seed: CoACD's random seed (the decomposition is deterministic for a seed).

    CoACD results are cached per mesh (a hash of its vertices and faces) in the process and on disk
    under ``$GRASPMODULI_CACHE/coacd`` (default ``~/.cache/graspmoduli/coacd``).

    Raises:
        MeshError: an empty mesh.
        InvalidArgumentError: an unknown method.
    """
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f"cannot simulate an empty mesh ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces)")
    if method not in ("auto", "coacd", "hull"):
        raise InvalidArgumentError(f"method must be 'auto', 'coacd' or 'hull'; received {method!r}")
    if method == "hull" or (method == "auto" and mesh.is_convex):
        return [mesh.convex_hull]
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    parts = _coacd_cached(mesh_key(mesh), v.tobytes(), f.tobytes(), len(v), float(threshold), int(max_parts),
                          int(seed))
    return [trimesh.Trimesh(pv, pf, process=True) for pv, pf in parts]


@dataclass(eq=False)
class SimScene:
    """A compiled scene and the indices the protocol needs.

    Attributes:
        model, data: MuJoCo model and data.
        object_body: body id of the object; ``object_qpos``/``object_qvel``: its free joint's addresses.
        hand_qpos: qpos address of the palm's free joint; ``mocap``: the mocap index.
        joint_qpos: qpos address of each joint in :data:`HAND_ACTUATED` (+ the mimic joint last).
        actuators: actuator id per :data:`HAND_ACTUATED` entry.
        hand_geoms / object_geoms: geom id sets.
        hand_geom_group: the contact group (:data:`CONTACT_GROUPS`) of each hand geom id.
        mass: object mass, kg. ``n_parts``: convex parts of the object.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    object_body: int
    object_qpos: int
    object_qvel: int
    hand_qpos: int
    mocap: int
    joint_qpos: np.ndarray
    mimic_qpos: int
    actuators: np.ndarray
    hand_geoms: frozenset[int]
    object_geoms: frozenset[int]
    mass: float
    n_parts: int
    hand_geom_group: dict[int, str]

    def set_hand(self, T_world_palm: np.ndarray, q: np.ndarray, *, ctrl: np.ndarray | None = None) -> None:
        """Place the hand (qpos and mocap) at a palm pose with joint angles ``q`` (7, q order)."""
        pos, quat = _pose(T_world_palm)
        d = self.data
        d.qpos[self.hand_qpos : self.hand_qpos + 3] = pos
        d.qpos[self.hand_qpos + 3 : self.hand_qpos + 7] = quat
        d.mocap_pos[self.mocap], d.mocap_quat[self.mocap] = pos, quat
        d.qpos[self.joint_qpos] = q
        d.qpos[self.mimic_qpos] = q[0]
        d.ctrl[self.actuators] = q if ctrl is None else ctrl

    def move_hand(self, T_world_palm: np.ndarray, ctrl: np.ndarray) -> None:
        """Command the mocap pose and the joint targets (the simulation then follows)."""
        pos, quat = _pose(T_world_palm)
        self.data.mocap_pos[self.mocap], self.data.mocap_quat[self.mocap] = pos, quat
        self.data.ctrl[self.actuators] = ctrl

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``((3,), (3, 3))`` the object's body position and rotation (world)."""
        b = self.object_body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def palm_pose(self) -> np.ndarray:
        """``(4, 4)`` the simulated palm pose."""
        T = np.eye(4)
        b = self.model.body("sdh_palm_link").id
        T[:3, :3], T[:3, 3] = self.data.xmat[b].reshape(3, 3), self.data.xpos[b]
        return T

    def _hand_object(self) -> list:
        """The current contacts between a hand geom and an object geom."""
        out = []
        for c in self.data.contact[: self.data.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if pair & self.hand_geoms and pair & self.object_geoms:
                out.append(c)
        return out

    def hand_object_penetration(self) -> float:
        """Deepest hand–object contact penetration in the current state, metres (0 if none)."""
        return max([0.0] + [-float(c.dist) for c in self._hand_object()])

    def hand_object_contacts(self) -> int:
        """Number of hand–object contacts in the current state."""
        return len(self._hand_object())

    def hand_object_contact_groups(self) -> list[str]:
        """The contact groups (:data:`CONTACT_GROUPS` order) with at least one hand–object contact now."""
        seen = set()
        for c in self._hand_object():
            for g in (int(c.geom1), int(c.geom2)):
                if g in self.hand_geom_group:
                    seen.add(self.hand_geom_group[g])
        return [g for g in CONTACT_GROUPS if g in seen]


def _pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3], dtype=float).ravel())
    return np.asarray(T[:3, 3], dtype=float), quat


def build_scene(mesh: trimesh.Trimesh, *, mass: float = 0.1, friction: tuple[float, float, float] = (0.6, 0.02, 1e-4),
                kp: float = 5.0, timestep: float = 0.004, parts: list[trimesh.Trimesh] | None = None,
                decomposition: str = "auto") -> SimScene:
    """Compile the validation scene for one object mesh (world frame, metres).

    Args:
        mesh: the object's true mesh; its pose in the world is the pose the grasp was planned for.
        mass: object mass, kg (> 0).
        friction: (sliding, torsional, rolling) coefficients for the object's geoms (hand geoms keep the
            MJCF's 0.6 / 0.02 / 1e-4; MuJoCo takes the larger of the two per contact).
        kp: finger position-actuator gain, N·m/rad.
        timestep: simulation step, s.
        parts: convex pieces (default: :func:`convex_parts` with ``decomposition``).
        decomposition: passed to :func:`convex_parts`.

    Raises:
        InvalidArgumentError: non-positive mass, kp or timestep; negative friction.
        MeshError: an empty or volume-less mesh.
    """
    for name, val in (("mass", mass), ("kp", kp), ("timestep", timestep)):
        if not (math.isfinite(val) and val > 0):
            raise InvalidArgumentError(f"{name} must be a positive number; received {val!r}")
    if len(friction) != 3 or not all(math.isfinite(f) and f >= 0 for f in friction):
        raise InvalidArgumentError(f"friction must be 3 non-negative numbers; received {friction!r}")
    if not np.isfinite(mesh.vertices).all():
        raise MeshError("the object mesh has NaN or inf vertices")
    parts = convex_parts(mesh, method=decomposition) if parts is None else parts

    spec = mujoco.MjSpec.from_file(str(data_path("models/sdh/sdh.xml")))
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.noslip_iterations = 2
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.65, 0.65, 0.65]
    spec.worldbody.add_light(name="key", pos=[0.3, -0.3, 0.8], dir=[-0.3, 0.3, -0.8],
                              type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    for g in spec.geoms:
        g.solimp = list(_HAND_SOLIMP)
        g.solref = list(_HAND_SOLREF)
    for a in spec.actuators:
        a.gainprm[0] = kp
        a.biasprm[1] = -kp
    palm = spec.body("sdh_palm_link")
    palm.add_freejoint(name="hand_free")
    spec.worldbody.add_body(name="hand_mocap", mocap=True)
    weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1="hand_mocap", name2="sdh_palm_link",
                             objtype=mujoco.mjtObj.mjOBJ_BODY)
    weld.data[:] = 0.0
    weld.data[6] = 1.0  # identity relative pose (pos 3:6 = 0, quat 6:10 = 1 0 0 0)
    weld.data[10] = 1.0  # torque scale
    weld.solref = [0.005, 1.0]

    solid = mesh if mesh.is_watertight and mesh.volume > 0 else mesh.convex_hull
    if solid.volume <= 0:
        raise MeshError(f"the object mesh has no volume ({solid.volume:.3g} m^3)")
    com = np.asarray(solid.center_mass, dtype=float)
    inertia = np.asarray(solid.moment_inertia, dtype=float) * (mass / solid.mass)
    obj = spec.worldbody.add_body(name="object", pos=com.tolist())
    obj.add_freejoint(name="object_free")
    obj.explicitinertial = True
    obj.mass = mass
    obj.ipos = [0.0, 0.0, 0.0]
    obj.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    for i, p in enumerate(parts):
        name = f"object_part{i}"
        spec.add_mesh(name=name, uservert=(np.asarray(p.vertices) - com).ravel().tolist(),
                      userface=np.asarray(p.faces).ravel().tolist())
        obj.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, friction=list(friction), condim=4,
                     density=0.0, rgba=[0.85, 0.55, 0.3, 1.0])
    model = spec.compile()
    data = mujoco.MjData(model)

    hand_bodies = {b for b in range(model.nbody) if model.body(b).name.startswith("sdh_")}
    hand_geoms = frozenset(g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in hand_bodies)
    groups = {g: _GROUP_OF_BODY[model.body(int(model.geom_bodyid[g])).name] for g in hand_geoms}
    obj_id = model.body("object").id
    object_geoms = frozenset(g for g in range(model.ngeom) if int(model.geom_bodyid[g]) == obj_id)
    jq = np.array([model.jnt_qposadr[model.joint(n).id] for n in HAND_ACTUATED])
    act = np.array([model.actuator(n.replace("_joint", "")).id for n in HAND_ACTUATED])
    ojid = model.joint("object_free").id
    return SimScene(model=model, data=data, object_body=obj_id, object_qpos=int(model.jnt_qposadr[ojid]),
                    object_qvel=int(model.jnt_dofadr[ojid]),
                    hand_qpos=int(model.jnt_qposadr[model.joint("hand_free").id]),
                    mocap=int(model.body_mocapid[model.body("hand_mocap").id]), joint_qpos=jq,
                    mimic_qpos=int(model.jnt_qposadr[model.joint("sdh_finger_21_joint").id]), actuators=act,
                    hand_geoms=hand_geoms, object_geoms=object_geoms, mass=float(mass), n_parts=len(parts),
                    hand_geom_group=groups)
