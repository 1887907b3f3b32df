"""A differentiable hand: a URDF kinematic tree (pytorch-kinematics) driven by its actuated joints.

pytorch-kinematics parses ``<mimic>`` but does not apply it; :class:`Hand` owns the map from the
``n_act`` actuated joints to the ``n_chain`` chain joints, ``θ = q Mᵀ + θ₀`` (a coupled joint copies
its master with a multiplier and an offset). The palm's world pose is extra: ``T_world_palm`` as a
``(B, 4, 4)`` matrix, or from :func:`palm_pose_to_matrix` of a ``(B, 9)`` vector ``[t (3), r (6)]``
with the continuous 6-D rotation representation of Zhou et al. (CVPR 2019).

Shapes: ``q (B, n_act)`` (or ``(n_act,)``), link poses ``T_world_link (B, 4, 4)`` with
``p_world = T_world_link @ p_link``, points ``(B, P, 3)``, Jacobians ``(B, P, 3, n_act)``.

Joint limits: ``limits="clamp"`` (default) clamps out-of-limit targets to the URDF limits and warns
(:class:`~graspmoduli.errors.JointLimitWarning`); ``limits="raise"`` raises
:class:`~graspmoduli.errors.JointLimitError`; ``limits="ignore"`` passes them through (for the grasp
objective, which clamps them itself with :meth:`Hand.clamp_q` and penalises the excess with
:meth:`Hand.limit_penalty`). :meth:`Hand.project_state` puts a packed state's joints onto the limits:
every grasp optimiser's result goes through it.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pytorch_kinematics as pk
import torch
import trimesh
from pytorch_kinematics.transforms.rotation_conversions import matrix_to_rotation_6d, rotation_6d_to_matrix
from pytorch_kinematics.urdf_parser_py.urdf import URDF

from graspmoduli.errors import (
    HandModelError,
    InvalidArgumentError,
    InvalidPointsError,
    JointLimitError,
    JointLimitWarning,
    UnknownLinkError,
)

__all__ = ["GraspType", "Hand", "in_hand_order", "matrix_to_palm_pose", "palm_pose_to_matrix"]


def palm_pose_to_matrix(pose: torch.Tensor) -> torch.Tensor:
    """``(B, 9)`` [translation, 6-D rotation] → ``(B, 4, 4)`` ``T_world_palm`` (smooth everywhere)."""
    if pose.shape[-1] != 9:
        raise InvalidPointsError(f"palm pose must have shape (B, 9) = [t, r6d]; received {tuple(pose.shape)}")
    T = torch.zeros(pose.shape[:-1] + (4, 4), dtype=pose.dtype, device=pose.device)
    T[..., :3, :3] = rotation_6d_to_matrix(pose[..., 3:])
    T[..., :3, 3] = pose[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_palm_pose(T: torch.Tensor) -> torch.Tensor:
    """``(B, 4, 4)`` → ``(B, 9)`` [translation, 6-D rotation] (inverse of :func:`palm_pose_to_matrix`)."""
    return torch.cat([T[..., :3, 3], matrix_to_rotation_6d(T[..., :3, :3])], dim=-1)


def _collision_primitives(link) -> list[trimesh.Trimesh]:
    """URDF ``<collision>`` boxes, cylinders and spheres of a link as meshes in the link frame."""
    out = []
    for col in getattr(link, "collisions", []) or []:
        g = col.geometry
        kind = type(g).__name__
        if kind == "Box":
            m = trimesh.creation.box(extents=g.size)
        elif kind == "Cylinder":
            m = trimesh.creation.cylinder(radius=g.radius, height=g.length, sections=24)
        elif kind == "Sphere":
            m = trimesh.creation.icosphere(subdivisions=2, radius=g.radius)
        else:  # meshes are not loaded: a URDF hand for graspmoduli uses primitives
            continue
        o = col.origin
        T = trimesh.transformations.euler_matrix(*(o.rpy if o is not None and o.rpy is not None else (0, 0, 0)))
        T[:3, 3] = o.xyz if o is not None and o.xyz is not None else (0, 0, 0)
        m.apply_transform(T)
        out.append(m)
    return out


def in_hand_order(hand, fingers=None) -> list[str]:
    """``fingers`` (any order; None: all) as a list in ``hand.fingers``' order, the order of a grasp's contacts."""
    return list(hand.fingers) if fingers is None else [f for f in hand.fingers if f in set(fingers)]


@dataclass(frozen=True, eq=False)
class GraspType:
    """A kind of grasp the planner looks for: which point of which finger's pads makes each contact, and the
    joints held fixed in the preshape the search starts from.

    Attributes:
        name: short name (``"three_finger"``, ``"precision"``, ...).
        description: one line for a person.
        contact_texels: ``{finger: (pad name, texel index)}``: the fingers in contact and the pad point of each.
        fixed_joints: ``{q index: radians}`` set in every preshape (e.g. a finger folded out of the way); the local
            refinement may move them (they make no contact, so only the collision terms act on them).
    """

    name: str
    description: str
    contact_texels: dict[str, tuple[str, int]]
    fixed_joints: dict[int, float] = field(default_factory=dict)


class Hand(torch.nn.Module):
    """A hand from a URDF, with coupled joints, joint limits and batched differentiable kinematics.

    Args:
        urdf: the URDF text.
        actuated: names of the actuated joints, in the order of ``q``. Every other movable chain joint
            must ``<mimic>`` one of them.
        name: a label.
        dtype: float dtype of the chain (float64 recommended).
        collision_spacing: spacing (metres) of the sample points drawn on each link's URDF collision
            primitives (box, cylinder, sphere), :attr:`collision_points`.

    Raises:
        HandModelError: a movable joint is neither actuated nor mimics an actuated joint, or an actuated
            joint is not in the URDF.
    """

    def __init__(self, urdf: str, actuated: Sequence[str], *, name: str = "hand",
                 dtype: torch.dtype = torch.float64, collision_spacing: float = 0.006) -> None:
        super().__init__()
        self.name = name
        self.chain = pk.build_chain_from_urdf(urdf).to(dtype=dtype)
        robot = URDF.from_xml_string(urdf)
        joints = {j.name: j for j in robot.joints}
        self._exact_offsets(robot, dtype)
        self.actuated = tuple(actuated)
        missing = [a for a in self.actuated if a not in joints or joints[a].type == "fixed"]
        if missing:
            raise HandModelError(f"actuated joints {missing} are not movable joints of the URDF "
                                 f"(movable: {sorted(k for k, j in joints.items() if j.type != 'fixed')})")
        chain_names = self.chain.get_joint_parameter_names()
        M = torch.zeros(len(chain_names), len(self.actuated), dtype=dtype)
        offset = torch.zeros(len(chain_names), dtype=dtype)
        for i, cname in enumerate(chain_names):
            if cname in self.actuated:
                M[i, self.actuated.index(cname)] = 1.0
                continue
            mimic = joints[cname].mimic
            if mimic is None or mimic.joint not in self.actuated:
                raise HandModelError(f"chain joint {cname!r} is neither actuated nor mimics an actuated joint")
            M[i, self.actuated.index(mimic.joint)] = 1.0 if mimic.multiplier is None else float(mimic.multiplier)
            offset[i] = 0.0 if mimic.offset is None else float(mimic.offset)
        self.register_buffer("M", M)
        self.register_buffer("theta0", offset)
        lo = [joints[a].limit.lower for a in self.actuated]
        hi = [joints[a].limit.upper for a in self.actuated]
        self.register_buffer("lower", torch.tensor(lo, dtype=dtype))
        self.register_buffer("upper", torch.tensor(hi, dtype=dtype))
        self.link_names = tuple(self.chain.get_frame_names(exclude_fixed=False))
        # geometric-Jacobian data: per chain joint its frame and axis; ancestor mask (n_chain, n_frames)
        self.register_buffer("_joint_frame", self.chain._dof_frame_indices.clone())
        self.register_buffer("_axes", self.chain.axes.clone())
        self.register_buffer("_ancestor", self.chain._dof_ancestor_mask.clone())
        self.register_buffer("_revolute", self.chain._dof_is_revolute.clone())
        self._primitives = {link.name: _collision_primitives(link) for link in robot.links}
        self.collision_points: dict[str, torch.Tensor] = {}
        rng = np.random.default_rng(0)
        for link, prims in self._primitives.items():
            if prims:
                m = trimesh.util.concatenate(prims)
                n = max(8, int(m.area / collision_spacing**2))
                pts, _ = trimesh.sample.sample_surface(m, n, seed=rng)
                self.collision_points[link] = torch.as_tensor(pts, dtype=dtype)

    def _exact_offsets(self, robot: URDF, dtype: torch.dtype) -> None:
        """Recompute the chain's joint-origin transforms in ``dtype``.

        pytorch-kinematics converts each origin's rpy through a float32 tensor, which leaves errors of
        ~1e-7 (cos(π) ≠ -1) even in a float64 chain; its FK multiplies ``_static_offsets``, so those
        are rebuilt here from the URDF in full precision (URDF rpy: R = Rz(y) Ry(p) Rx(r)).
        """
        by_child = {j.child: j for j in robot.joints}
        offsets = self.chain._static_offsets.clone()
        for idx, frame in self.chain.idx_to_frame.items():
            joint = by_child.get(frame)
            if joint is None:
                continue
            xyz = joint.origin.xyz if joint.origin is not None and joint.origin.xyz is not None else [0, 0, 0]
            rpy = joint.origin.rpy if joint.origin is not None and joint.origin.rpy is not None else [0, 0, 0]
            r, p, y = (torch.tensor(float(a), dtype=dtype) for a in rpy)
            cr, sr, cp, sp, cy, sy = torch.cos(r), torch.sin(r), torch.cos(p), torch.sin(p), torch.cos(y), torch.sin(y)
            R = torch.stack([
                torch.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr]),
                torch.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr]),
                torch.stack([-sp, cp * sr, cp * cr]),
            ])
            T = torch.eye(4, dtype=dtype)
            T[:3, :3] = R
            T[:3, 3] = torch.tensor([float(v) for v in xyz], dtype=dtype)
            offsets[idx] = T
        self.chain._static_offsets = offsets

    @property
    def n_act(self) -> int:
        """Number of actuated joints."""
        return len(self.actuated)

    # ------------------------------------------------------------------ the packed grasp state
    @property
    def state_dim(self) -> int:
        """Size of the optimisers' packed state ``x = [palm pose (9: t, 6-D rotation), q (n_act)]``."""
        return 9 + self.n_act

    def pack_state(self, T_world_palm: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """``(B, 4, 4)`` palm poses and ``(B, n_act)`` joints → ``(B, state_dim)`` packed states.

        The packed state is what the grasp optimisers work on; everything else speaks in
        ``T_world_palm`` and ``q`` (:class:`~graspmoduli.hands.HandGrasp`). Only this class knows its layout.
        """
        T = torch.as_tensor(T_world_palm, dtype=self.M.dtype).reshape(-1, 4, 4)
        q = torch.as_tensor(q, dtype=self.M.dtype).reshape(T.shape[0], -1)
        if q.shape[-1] != self.n_act:
            raise InvalidPointsError(f"q must have {self.n_act} values per grasp for the {self.name}; "
                                     f"received shape {tuple(q.shape)}")
        return torch.cat([matrix_to_palm_pose(T), q], dim=-1)

    def split_state(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, state_dim)`` packed states → ``(B, 4, 4)`` T_world_palm and ``(B, n_act)`` q (differentiable)."""
        if x.shape[-1] != self.state_dim:
            raise InvalidPointsError(f"a packed {self.name} state has {self.state_dim} values [palm pose (9), "
                                     f"q ({self.n_act})]; received shape {tuple(x.shape)}")
        return palm_pose_to_matrix(x[..., :9]), x[..., 9:]

    @property
    def joint_columns(self) -> torch.Tensor:
        """``(n_act,)`` the columns of the packed state that hold q (for Jacobians with respect to it)."""
        return torch.arange(9, 9 + self.n_act)

    def with_joints(self, x: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """The packed states ``x`` with their joints replaced by ``q (B, n_act)`` (palm poses kept)."""
        return torch.cat([x[..., :9], q.to(x)], dim=-1)

    def clamp_q(self, q: torch.Tensor) -> torch.Tensor:
        """``(B, n_act)`` joints clamped onto ``[lower, upper]`` (differentiable: gradient 1 inside the limits and
        on them, 0 beyond them)."""
        return torch.clamp(q, self.lower.to(q), self.upper.to(q))

    def project_state(self, x: torch.Tensor) -> torch.Tensor:
        """The packed states ``x (B, state_dim)`` with their joints projected (clamped) onto the limits, the palm
        poses kept: the nearest state within the limits. A state within them is returned unchanged, bit for bit."""
        if x.shape[-1] != self.state_dim:
            raise InvalidPointsError(f"a packed {self.name} state has {self.state_dim} values [palm pose (9), "
                                     f"q ({self.n_act})]; received shape {tuple(x.shape)}")
        return self.with_joints(x, self.clamp_q(x[..., 9:]))

    def extra_repr(self) -> str:
        return f"name={self.name!r}, actuated={len(self.actuated)}, links={len(self.link_names)}"

    def link_primitives(self, link: str) -> list[trimesh.Trimesh]:
        """The link's URDF collision primitives as meshes in the link frame (copies)."""
        self.link_index(link)
        return [m.copy() for m in self._primitives.get(link, [])]

    def meshes(self, q, T_world_palm: torch.Tensor | None = None) -> list[trimesh.Trimesh]:
        """Posed collision primitives of every link (world frame) of the first configuration, for figures."""
        T = self.frames(q, T_world_palm)[:, 0].detach().cpu().numpy()
        out = []
        for link in self.link_names:
            for m in self.link_primitives(link):
                m.apply_transform(T[self.link_index(link)])
                out.append(m)
        return out

    def collision_samples(self, q, T_world_palm: torch.Tensor | None = None, *, limits: str = "clamp") -> torch.Tensor:
        """``(B, P, 3)`` world positions of the collision sample points of every link."""
        T = self.frames(q, T_world_palm, limits=limits)
        return torch.cat([self.points(None, link, p, frames=T) for link, p in self.collision_points.items()], dim=1)

    def penetration(self, surface, q, T_world_palm: torch.Tensor | None = None) -> torch.Tensor:
        """``(B,)`` deepest penetration max(0, −f(x)) of the collision samples into an implicit surface
        (f < 0 inside, in the surface's own units: metres for a signed distance)."""
        x = self.collision_samples(q, T_world_palm)
        return torch.relu(-surface.value(x)).amax(-1)

    # ------------------------------------------------------------------ inputs
    def link_index(self, link: str) -> int:
        """Frame index of a link. Raises :class:`UnknownLinkError` listing the links."""
        if link not in self.link_names:
            raise UnknownLinkError(f"unknown link {link!r}; the {self.name} links are: {', '.join(self.link_names)}")
        return int(self.chain.frame_to_idx[link])

    def check_q(self, q, *, limits: str = "clamp") -> torch.Tensor:
        """Validate joint vectors: ``(B, n_act)`` or ``(n_act,)`` → ``(B, n_act)``, finite, within limits.

        Args:
            limits: ``"clamp"`` (warn and clamp), ``"raise"`` or ``"ignore"``.
        """
        t = q if isinstance(q, torch.Tensor) else torch.as_tensor(q, dtype=self.M.dtype)
        if t.ndim == 1:
            t = t.unsqueeze(0)
        if t.ndim != 2 or t.shape[-1] != self.n_act:
            raise InvalidPointsError(
                f"joint vector must have shape (B, {self.n_act}) or ({self.n_act},) for the {self.name}'s actuated "
                f"joints {list(self.actuated)}; received shape {tuple(q.shape) if hasattr(q, 'shape') else q!r}"
            )
        t = t.to(self.M.dtype)
        if not bool(torch.isfinite(t).all()):
            raise InvalidPointsError(f"joint vector must be finite; received {int((~torch.isfinite(t)).sum())} NaN/inf")
        if limits == "ignore":
            return t
        if limits not in ("clamp", "raise"):
            raise InvalidArgumentError(f"limits must be 'clamp', 'raise' or 'ignore'; received {limits!r}")
        below, above = t < self.lower - 1e-9, t > self.upper + 1e-9
        if bool((below | above).any()):
            j = int(torch.nonzero((below | above).any(0))[0])
            msg = (f"{int((below | above).sum())} joint values outside the limits, e.g. {self.actuated[j]} = "
                   f"{float(t[:, j].max() if above[:, j].any() else t[:, j].min()):.4f} rad, limits "
                   f"[{float(self.lower[j]):.4f}, {float(self.upper[j]):.4f}]")
            if limits == "raise":
                raise JointLimitError(msg)
            warnings.warn(msg + "; clamped", JointLimitWarning, stacklevel=3)
            t = torch.maximum(torch.minimum(t, self.upper), self.lower)
        return t

    def limit_penalty(self, q: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
        """``(B,)`` smooth penalty Σ relu(lower + margin - q)² + relu(q - upper + margin)²."""
        return (torch.relu(self.lower + margin - q) ** 2 + torch.relu(q - self.upper + margin) ** 2).sum(-1)

    def chain_q(self, q: torch.Tensor) -> torch.Tensor:
        """``(B, n_chain)`` chain joint values from ``(B, n_act)`` actuated values (the coupling)."""
        return q @ self.M.T + self.theta0

    # ------------------------------------------------------------------ kinematics
    def frames(self, q, T_world_palm: torch.Tensor | None = None, *, limits: str = "clamp") -> torch.Tensor:
        """``(n_frames, B, 4, 4)`` every link's ``T_world_link`` (frame order: :attr:`link_names` indices)."""
        qq = self.check_q(q, limits=limits)
        T = self.chain.forward_kinematics_tensor(self.chain_q(qq))
        if T_world_palm is not None:
            Tp = self._palm(T_world_palm, qq.shape[0])
            T = Tp.unsqueeze(0) @ T
        return T

    def _palm(self, T_world_palm: torch.Tensor, B: int) -> torch.Tensor:
        Tp = torch.as_tensor(T_world_palm, dtype=self.M.dtype)
        if Tp.shape[-2:] != (4, 4):
            raise InvalidPointsError(f"T_world_palm must have shape (B, 4, 4) or (4, 4); received {tuple(Tp.shape)}")
        if Tp.ndim == 2:
            Tp = Tp.expand(B, 4, 4)
        if Tp.shape[0] != B:
            raise InvalidPointsError(f"T_world_palm batch {Tp.shape[0]} does not match the joint batch {B}")
        return Tp

    def forward_kinematics(self, q, T_world_palm: torch.Tensor | None = None, *, limits: str = "clamp"
                           ) -> dict[str, torch.Tensor]:
        """``{link: (B, 4, 4) T_world_link}`` for every link."""
        T = self.frames(q, T_world_palm, limits=limits)
        return {name: T[self.link_index(name)] for name in self.link_names}

    def points(self, q, link: str, p_link: torch.Tensor, T_world_palm: torch.Tensor | None = None, *,
               limits: str = "clamp", frames: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, P, 3)`` world positions of ``(P, 3)`` points fixed in ``link``'s frame."""
        T = (self.frames(q, T_world_palm, limits=limits) if frames is None else frames)[self.link_index(link)]
        p = torch.as_tensor(p_link, dtype=T.dtype)
        return p @ T[:, :3, :3].transpose(-1, -2) + T[:, None, :3, 3]

    def point_jacobian(self, q, link: str, p_link: torch.Tensor, T_world_palm: torch.Tensor | None = None, *,
                       limits: str = "clamp") -> torch.Tensor:
        """``(B, P, 3, n_act)`` ∂p_world/∂q of points fixed in ``link`` (analytic, geometric Jacobian).

        For a chain joint j with world axis ω_j through o_j that is an ancestor of the link,
        ∂p/∂θ_j = ω_j × (p − o_j) (revolute) or ω_j (prismatic); the coupling gives
        ∂p/∂q = Σ_j ∂p/∂θ_j M_j.
        """
        T = self.frames(q, T_world_palm, limits=limits)  # (F, B, 4, 4)
        p = self.points(q, link, p_link, frames=T)  # (B, P, 3)
        fi = self.link_index(link)
        Tj = T[self._joint_frame]  # (J, B, 4, 4)
        w = torch.einsum("jbik,jk->jbi", Tj[..., :3, :3], self._axes)  # (J, B, 3)
        o = Tj[..., :3, 3]  # (J, B, 3)
        mask = self._ancestor[:, fi]  # (J,)
        wx = w[:, :, None, :].expand(-1, -1, p.shape[1], -1)
        dp = torch.where(self._revolute[:, None, None, None], torch.cross(wx, p[None] - o[:, :, None, :], dim=-1), wx)
        dp = dp * mask[:, None, None, None]  # (J, B, P, 3)
        return torch.einsum("jbpi,ja->bpia", dp, self.M)
