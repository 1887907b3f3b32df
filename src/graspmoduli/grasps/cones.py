"""Friction cones linearised with l edges, and the contact wrenches they generate.

Point contact with Coulomb friction μ (GraspIt!/Dex-Net's inscribed convention): each contact i gives the
l unit-normal-force edge forces

    f_ij = -n_i + μ (cos θ_j t1_i + sin θ_j t2_i),   θ_j = 2π j / l + phase,

(normal component 1, so the edges lie on the true cone's boundary and the polyhedral cone is
*inscribed*), and the wrenches ``w_ij = [f_ij ; (c_i - z) × f_ij / ρ]`` with ρ the torque radius
(GraspIt! divides by the object's largest radius ``maxRadius``, which makes Q scale invariant).

Soft-finger option (``torsion = γ > 0``, metres): two more wrenches per contact,
``[-n_i ; ((c_i - z) × -n_i ± γ n_i) / ρ]``: a normal force that may also resist a torque γ about the
normal (a linearisation of the soft-contact ellipsoid's torsion axis).
"""

from __future__ import annotations

import math

import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps.grasp import Grasp

__all__ = ["cone_forces", "contact_wrenches", "default_tangents"]


def default_tangents(normals: torch.Tensor) -> torch.Tensor:
    """``(*B, m, 3)`` first cone tangent: world +z projected onto the tangent plane (world +x where the
    normal is within ~25° of ±z). For contacts on a sphere's equator this puts one edge along the
    polar axis, the convention of the reference values."""
    ez = torch.zeros_like(normals)
    ez[..., 2] = 1.0
    ex = torch.zeros_like(normals)
    ex[..., 0] = 1.0
    a = torch.where((normals[..., 2:3].abs() > 0.9), ex, ez)
    t = a - (a * normals).sum(-1, keepdim=True) * normals
    return t / torch.linalg.norm(t, dim=-1, keepdim=True)


def cone_forces(normals: torch.Tensor, mu: float = 0.5, n_edges: int = 8, tangents: torch.Tensor | None = None,
                phase: float = 0.0) -> torch.Tensor:
    """``(*B, m, l, 3)`` edge forces of the inscribed l-edge friction cones (inward, normal component 1)."""
    if not (mu >= 0 and math.isfinite(mu)):
        raise InvalidArgumentError(f"friction coefficient mu must be >= 0; received {mu!r}")
    if int(n_edges) != n_edges or n_edges < 1:
        raise InvalidArgumentError(f"n_edges must be a positive integer; received {n_edges!r}")
    t1 = default_tangents(normals) if tangents is None else tangents
    t2 = torch.cross(normals, t1, dim=-1)
    theta = phase + 2 * math.pi * torch.arange(int(n_edges), dtype=normals.dtype, device=normals.device) / n_edges
    cs, sn = torch.cos(theta)[:, None], torch.sin(theta)[:, None]  # (l, 1)
    return -normals.unsqueeze(-2) + mu * (cs * t1.unsqueeze(-2) + sn * t2.unsqueeze(-2))


def contact_wrenches(grasp: Grasp, mu: float = 0.5, n_edges: int = 8, torsion: float | None = None,
                     phase: float = 0.0) -> torch.Tensor:
    """``(*B, K, 6)`` the grasp's primitive wrenches [force; torque / ρ], K = m·l (+ 2m with torsion).

    Differentiable in the grasp's contacts, normals, centre of mass (and tangents if given).
    """
    f = cone_forces(grasp.normals, mu, n_edges, grasp.tangents, phase)  # (*B, m, l, 3)
    r = (grasp.contacts - grasp.center_of_mass.unsqueeze(-2)).unsqueeze(-2)  # (*B, m, 1, 3)
    rho = grasp.rho()[..., None, None, None]
    tau = torch.cross(r.expand_as(f), f, dim=-1) / rho
    w = torch.cat([f, tau], dim=-1).flatten(-3, -2)  # (*B, m*l, 6)
    if torsion:
        if torsion < 0:
            raise InvalidArgumentError(f"torsion must be >= 0 (metres); received {torsion}")
        n = grasp.normals
        fn = -n
        base = torch.cross(grasp.contacts - grasp.center_of_mass.unsqueeze(-2), fn, dim=-1)
        rr = grasp.rho()[..., None, None]
        extra = [torch.cat([fn, (base + s * torsion * n) / rr], dim=-1) for s in (1.0, -1.0)]
        w = torch.cat([w, *extra], dim=-2)
    return w
