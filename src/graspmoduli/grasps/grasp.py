"""The :class:`Grasp` value type: g = (c₁…c_m, n₁…n_m, z), the seed's grasp.

Conventions: contacts and the centre of mass are world points in metres; normals are the object's
**outward** unit surface normals at the contacts (the fingers push along −n; friction cones point
inward). Shapes are batch-first: ``contacts (*B, m, 3)``, ``normals (*B, m, 3)``,
``center_of_mass (*B, 3)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from graspmoduli.errors import InvalidPointsError

__all__ = ["Grasp"]


def _t(x, name: str) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(x, dtype=torch.float64)
    if t.is_complex() or not t.is_floating_point():
        t = t.to(torch.float64)
    if t.ndim < 1 or t.shape[-1] != 3:
        raise InvalidPointsError(f"{name} must end in a dimension of size 3; received shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise InvalidPointsError(f"{name} must be finite; received {int((~torch.isfinite(t)).any(-1).sum())} "
                                 "non-finite vectors")
    return t


@dataclass(frozen=True, eq=False)
class Grasp:
    """m contacts with outward normals and the object's centre of mass.

    Attributes:
        contacts: ``(*B, m, 3)`` contact points, metres.
        normals: ``(*B, m, 3)`` outward unit surface normals at the contacts.
        center_of_mass: ``(*B, 3)`` the object's centre of mass z, metres.
        tangents: optional ``(*B, m, 3)`` first tangent of each contact's friction-cone frame (unit,
            orthogonal to the normal). Default: :func:`graspmoduli.grasps.cones.default_tangents`. Give them
            explicitly when the cone edges must move with the grasp (e.g. under a rigid motion).
        torque_radius: optional ``(*B,)`` or scalar length ρ dividing torques (GraspIt!'s ``maxRadius``:
            the largest distance from z to the object surface). Default: the largest |c_i − z|.

    Raises:
        InvalidPointsError: mismatched shapes, m < 1, non-finite values, non-unit normals, tangents that
            are not unit or not orthogonal to the normals, or a non-positive torque radius.
    """

    contacts: torch.Tensor
    normals: torch.Tensor
    center_of_mass: torch.Tensor
    tangents: torch.Tensor | None = None
    torque_radius: torch.Tensor | float | None = None

    def __post_init__(self) -> None:
        c = _t(self.contacts, "contacts")
        n = _t(self.normals, "normals").to(c)
        z = _t(self.center_of_mass, "center_of_mass").to(c)
        if c.ndim < 2 or c.shape[-2] < 1:
            raise InvalidPointsError(f"contacts must have shape (*B, m, 3) with m >= 1; received {tuple(c.shape)}")
        if n.shape != c.shape:
            raise InvalidPointsError(f"normals must have the contacts' shape {tuple(c.shape)}; received {tuple(n.shape)}")
        if z.shape != c.shape[:-2] + (3,):
            raise InvalidPointsError(
                f"center_of_mass must have shape {tuple(c.shape[:-2]) + (3,)}; received {tuple(z.shape)}"
            )
        norms = torch.linalg.norm(n, dim=-1)
        if bool(((norms - 1).abs() > 1e-6).any()):
            raise InvalidPointsError(
                f"normals must be unit vectors; norms range {float(norms.min()):.6g}..{float(norms.max()):.6g}"
            )
        object.__setattr__(self, "contacts", c)
        object.__setattr__(self, "normals", n)
        object.__setattr__(self, "center_of_mass", z)
        if self.tangents is not None:
            tg = _t(self.tangents, "tangents").to(c)
            if tg.shape != c.shape:
                raise InvalidPointsError(f"tangents must have shape {tuple(c.shape)}; received {tuple(tg.shape)}")
            dots = (tg * n).sum(-1).abs()
            tn = torch.linalg.norm(tg, dim=-1)
            if bool((dots > 1e-6).any()) or bool(((tn - 1).abs() > 1e-6).any()):
                raise InvalidPointsError(
                    f"tangents must be unit and orthogonal to the normals; max |t·n| = {float(dots.max()):.3g}, "
                    f"norms {float(tn.min()):.6g}..{float(tn.max()):.6g}"
                )
            object.__setattr__(self, "tangents", tg)
        if self.torque_radius is not None:
            rho = torch.as_tensor(self.torque_radius, dtype=c.dtype, device=c.device)
            if not bool(torch.isfinite(rho).all()) or bool((rho <= 0).any()):
                raise InvalidPointsError(f"torque_radius must be positive and finite; received {self.torque_radius!r}")
            object.__setattr__(self, "torque_radius", rho)

    @property
    def batch_shape(self) -> torch.Size:
        """The leading batch dimensions ``B``."""
        return self.contacts.shape[:-2]

    @property
    def m(self) -> int:
        """Number of contacts."""
        return int(self.contacts.shape[-2])

    def rho(self) -> torch.Tensor:
        """``(*B,)`` the torque radius in use."""
        if self.torque_radius is not None:
            return torch.broadcast_to(self.torque_radius, self.batch_shape)
        return torch.linalg.norm(self.contacts - self.center_of_mass.unsqueeze(-2), dim=-1).amax(-1).clamp_min(1e-12)

    def transformed(self, R: torch.Tensor, t: torch.Tensor) -> "Grasp":
        """The grasp moved by the rigid motion x ↦ R x + t (normals and tangents rotated)."""
        R = torch.as_tensor(R, dtype=self.contacts.dtype)
        t = torch.as_tensor(t, dtype=self.contacts.dtype)
        rot = lambda v: v @ R.T  # noqa: E731
        return Grasp(rot(self.contacts) + t, rot(self.normals), rot(self.center_of_mass) + t,
                     None if self.tangents is None else rot(self.tangents), self.torque_radius)

    def __getitem__(self, idx) -> "Grasp":
        """Index the batch dimensions (``g[3]``, ``g[:10]``)."""
        if self.contacts.ndim == 2:
            raise IndexError("an unbatched Grasp cannot be indexed")
        rho = self.torque_radius
        if isinstance(rho, torch.Tensor) and rho.ndim > 0:
            rho = rho[idx]
        return Grasp(self.contacts[idx], self.normals[idx], self.center_of_mass[idx],
                     None if self.tangents is None else self.tangents[idx], rho)
