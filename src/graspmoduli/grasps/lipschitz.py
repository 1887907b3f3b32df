"""Lipschitz bounds for the L1 quality, the certified radius, and the Q_l⁻ ≤ Q ≤ Q_l⁺ sandwich.

The bounds here are derived in this module (the explicit constant of Pokorny & Kragic, IROS 2013, was
not available to us; ours follows the same idea — Q is Lipschitz in the grasp — with a constant we can
prove in a few lines).

**Lemma (1-Lipschitz in the wrenches).** For wrench sets W = {w_j}, W' = {w'_j} paired by index,
``|Q(W) - Q(W')| <= max_j |w_j - w'_j|``. *Proof:* Q(W) = max(0, min_{|u|=1} h_W(u)) with the support
function h_W(u) = max_j u·w_j (for an interior origin the distance to the boundary of a convex set is
the minimum of its support function; when the origin is outside, that minimum is negative). For each
u, |h_W(u) - h_W'(u)| <= max_j |u·(w_j - w'_j)| <= max_j |w_j - w'_j|, and min and max(0, ·) are
1-Lipschitz. ∎

**From grasps to wrenches.** Assumptions: the centre of mass z and the torque radius ρ are fixed; each
contact moves by δ_i = |c'_i - c_i| and its normal turns by θ_i = ∠(n_i, n'_i); the cone frame is
carried along by the smallest rotation taking n_i to n'_i (so every edge force turns by θ_i); every
contact stays within ρ of z. Edge forces have length F = sqrt(1 + μ²), so |f' - f| <= F θ_i and

    |τ' - τ| ρ = |(c'-z) × f' - (c-z) × f| <= |c'-c| |f'| + |c-z| |f'-f| <= F (δ_i + ρ θ_i),

hence ``|w'_ij - w_ij| <= F sqrt(θ_i² + (δ_i/ρ + θ_i)²)`` and

    |Q(g') - Q(g)| <= F · max_i sqrt(θ_i² + (δ_i/ρ + θ_i)²)          (L1 Lipschitz bound)

**Certified radius.** If contacts slide on a surface whose normal turns at most κ radians per metre
(κ: the largest principal curvature; 0 for a plane), θ_i <= κ δ_i and Q stays positive while
``F δ sqrt(κ² + (1/ρ + κ)²) < Q``, i.e. for every displacement below

    r(g) = Q / (F sqrt(κ² + (1/ρ + κ)²)).

**Linearised vs true cone.** The l-edge polygon inscribed in the friction circle (what
:func:`~graspmoduli.grasps.l1_quality` uses) gives Q_l⁻ <= Q. The polygon *circumscribed* about the
circle is the inscribed one for μ⁺ = μ / cos(π/l), so Q_l⁺ := Q_l⁻(μ⁺) >= Q. Corresponding edges of the
two polygons differ by μ (sec(π/l) - 1) in force, and by at most as much in scaled torque, so by the
lemma ``Q_l⁺ - Q_l⁻ <= sqrt(2) μ (sec(π/l) - 1)``: the worst-case linearisation error.
"""

from __future__ import annotations

import math

import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps.grasp import Grasp
from graspmoduli.grasps.quality import l1_quality

__all__ = ["certified_radius", "linearisation_error_bound", "lipschitz_bound", "quality_bounds", "transport_tangents"]


def _angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle between unit vectors, robust near 0 and π."""
    return 2 * torch.atan2(torch.linalg.norm(a - b, dim=-1), torch.linalg.norm(a + b, dim=-1))


def transport_tangents(normals: torch.Tensor, new_normals: torch.Tensor, tangents: torch.Tensor) -> torch.Tensor:
    """``(*B, m, 3)`` tangents carried by the smallest rotation taking each normal to its new normal
    (Rodrigues), the frame transport the Lipschitz bound assumes."""
    k = torch.cross(normals, new_normals, dim=-1)
    s = torch.linalg.norm(k, dim=-1, keepdim=True)
    c = (normals * new_normals).sum(-1, keepdim=True)
    axis = k / s.clamp_min(1e-300)
    rot = tangents * c + torch.cross(axis, tangents, dim=-1) * s + axis * (axis * tangents).sum(-1, keepdim=True) * (1 - c)
    return torch.where(s > 1e-15, rot, tangents)


def lipschitz_bound(g: Grasp, g2: Grasp, *, mu: float = 0.5) -> torch.Tensor:
    """``(*B,)`` upper bound on |Q(g2) - Q(g)| (see the module docstring).

    Holds when both qualities use the same torque radius ρ (pass ``torque_radius=g.rho()`` to g2),
    ρ >= max |c_i - z| of ``g``, and g2's cone frames are ``g``'s carried by
    :func:`transport_tangents`.

    Raises:
        InvalidArgumentError: the grasps have different shapes or centres of mass.
    """
    if g.contacts.shape != g2.contacts.shape:
        raise InvalidArgumentError(
            f"grasps must have the same shape; received {tuple(g.contacts.shape)} and {tuple(g2.contacts.shape)}"
        )
    if not torch.allclose(g.center_of_mass, g2.center_of_mass, atol=1e-12):
        raise InvalidArgumentError("the Lipschitz bound assumes a fixed centre of mass; the grasps' differ")
    F = math.sqrt(1 + mu * mu)
    rho = g.rho()
    delta = torch.linalg.norm(g2.contacts - g.contacts, dim=-1)  # (*B, m)
    theta = _angle(g.normals, g2.normals)
    per = torch.sqrt(theta**2 + (delta / rho.unsqueeze(-1) + theta) ** 2)
    return F * per.amax(-1)


def certified_radius(g: Grasp, *, mu: float = 0.5, n_edges: int = 8, curvature: float = 0.0,
                     quality: torch.Tensor | None = None) -> torch.Tensor:
    """``(*B,)`` how far (metres) every contact may move while Q stays positive.

    Args:
        g: the grasp (its ρ is the torque radius).
        mu, n_edges: the quality's friction model.
        curvature: κ, the largest rate (rad/m) at which the surface normal turns along the surface.
        quality: Q(g) if already computed.
    """
    if curvature < 0:
        raise InvalidArgumentError(f"curvature must be >= 0; received {curvature}")
    q = l1_quality(g, mu=mu, n_edges=n_edges) if quality is None else quality
    F = math.sqrt(1 + mu * mu)
    rho = g.rho()
    return q.detach() / (F * torch.sqrt(curvature**2 + (1 / rho + curvature) ** 2))


def linearisation_error_bound(mu: float, n_edges: int) -> float:
    """Worst-case Q_l⁺ - Q_l⁻ = sqrt(2) μ (sec(π/l) - 1) (module docstring)."""
    if n_edges < 3:
        raise InvalidArgumentError(f"a circumscribed polygon needs n_edges >= 3; received {n_edges}")
    return math.sqrt(2) * mu * (1 / math.cos(math.pi / n_edges) - 1)


def quality_bounds(g: Grasp, *, mu: float = 0.5, n_edges: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """``(Q_l⁻, Q_l⁺)``: the inscribed- and circumscribed-cone qualities, with Q_l⁻ <= Q <= Q_l⁺."""
    if n_edges < 3:
        raise InvalidArgumentError(f"n_edges must be >= 3 for the upper bound; received {n_edges}")
    lo = l1_quality(g, mu=mu, n_edges=n_edges)
    hi = l1_quality(g, mu=mu / math.cos(math.pi / n_edges), n_edges=n_edges)
    return lo, hi
