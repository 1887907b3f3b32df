"""Contact-level grasp transfer along a shape path γ(t) (the seed's Sec. II–III, without the hand).

For each t of an increasing schedule the grasp's contacts are carried to the surface
S_t = {γ(t) = 0}:

1. **Projection.** Newton steps along the gradient, ``c ← c − γ_t(c) ∇γ_t(c) / |∇γ_t(c)|²``, until the
   first-order distance ``|γ_t(c)| / |∇γ_t(c)|`` (the *residual*, metres) is below ``tol``.
2. **Normals and centre of mass.** ``n = ∇γ_t / |∇γ_t|`` at the contacts; z = the centroid of the
   volume {γ_t < 0} on a grid over the model cube; the torque radius ρ = the largest distance from z to
   that volume (GraspIt!'s ``maxRadius``), so Q is scale invariant.
3. **Ascent on Q restricted to the surface.** Gradient of the signed L1 quality with respect to the
   contacts (normals held at their current values), projected onto each contact's tangent plane; a step
   of length η (relative to ρ) along it, re-projection onto S_t, and acceptance only if the signed Q
   does not decrease (else η halves). ``ascent_iters = 0`` transfers by projection alone.

Each t starts from the previous t's contacts. Per step the trace records t, Q, the signed Q, the largest
residual, the number of accepted ascent steps and the grasp.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps import Grasp, l1_quality
from graspmoduli.surfaces.geometry import path_grid_values, project_to_surface, volume_centroid

__all__ = ["ContactStep", "transfer_contacts"]

ValueGrad = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


@dataclass(frozen=True, eq=False)
class ContactStep:
    """One t of a contact-level transfer."""

    t: float
    quality: float
    signed_quality: float
    residual: float  # largest first-order distance of a contact to S_t, metres
    ascent_steps: int
    grasp: Grasp
    seconds: float


def _normals(value_and_gradient: ValueGrad, c: torch.Tensor) -> torch.Tensor:
    _, g = value_and_gradient(c)
    return g / torch.linalg.norm(g, dim=-1, keepdim=True).clamp_min(1e-300)


def transfer_contacts(
    path,
    grasp: Grasp,
    ts: Sequence[float] = tuple(np.linspace(0.0, 1.0, 21)),
    *,
    mu: float = 0.5,
    n_edges: int = 8,
    ascent_iters: int = 20,
    step: float = 0.02,
    tol: float = 1e-9,
    com_resolution: int = 40,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[ContactStep]:
    """Carry a grasp's contacts along ``path`` (anything with ``value_and_gradient(x, t)``, ``value(x, t)``
    and ``frame``, e.g. :class:`~graspmoduli.surfaces.ShapePath`).

    Args:
        path: the shape path γ(t).
        grasp: the source grasp (unbatched); its contacts are projected onto S_{ts[0]} first.
        ts: increasing path parameters in [0, 1].
        mu, n_edges: the quality's friction model.
        ascent_iters: tangent ascent iterations per t (0: projection only).
        step: initial ascent step, as a fraction of the torque radius.
        tol: projection tolerance, metres.
        com_resolution: grid points per axis for the centre of mass.
        progress: optional ``progress(done, total, label)``.

    Raises:
        InvalidArgumentError: a batched grasp, or ts not increasing in [0, 1].
        EmptyLevelSetError: S_t encloses no volume at some t.
    """
    if grasp.contacts.ndim != 2:
        raise InvalidArgumentError(f"transfer_contacts takes one grasp; received contacts {tuple(grasp.contacts.shape)}")
    ts = [float(t) for t in ts]
    if not ts or any(not 0 <= t <= 1 for t in ts) or any(b <= a for a, b in zip(ts, ts[1:])):
        raise InvalidArgumentError(f"ts must increase within [0, 1]; received {ts}")
    bounds = path.frame.bounds_world()
    grid_value = path_grid_values(path, bounds, com_resolution)
    c = grasp.contacts.detach().clone()
    trace: list[ContactStep] = []
    for k, t in enumerate(ts):
        t0 = time.perf_counter()
        vg = lambda x, t=t: path.value_and_gradient(x, t)  # noqa: E731
        z, rho = volume_centroid(vg, bounds, com_resolution, grid_value(t))
        c, res = project_to_surface(vg, c, tol=tol)

        def signed_q(cc: torch.Tensor, nn: torch.Tensor) -> torch.Tensor:
            return l1_quality(Grasp(cc, nn, z, torque_radius=rho), mu=mu, n_edges=n_edges, signed=True)

        n = _normals(vg, c)
        with torch.no_grad():
            best = float(signed_q(c, n))
        eta, accepted = step * rho, 0
        for _ in range(ascent_iters):
            cc = c.clone().requires_grad_(True)
            q = signed_q(cc, n)
            (g,) = torch.autograd.grad(q, cc)
            g = g - (g * n).sum(-1, keepdim=True) * n  # tangent part
            gmax = float(torch.linalg.norm(g, dim=-1).max())
            if gmax < 1e-12:
                break
            while eta > 1e-5 * rho:
                trial, _ = project_to_surface(vg, c + eta * g / gmax, tol=tol)
                n_trial = _normals(vg, trial)
                with torch.no_grad():
                    q_trial = float(signed_q(trial, n_trial))
                if q_trial >= best:
                    c, n, best, accepted = trial, n_trial, q_trial, accepted + 1
                    break
                eta /= 2
            else:
                break
        _, res = project_to_surface(vg, c, iters=0)
        g_final = Grasp(c, n, z, torque_radius=rho)
        qual = float(l1_quality(g_final, mu=mu, n_edges=n_edges))
        trace.append(ContactStep(t, qual, best, float(res.max()), accepted, g_final, time.perf_counter() - t0))
        if progress is not None:
            progress(k + 1, len(ts), f"t={t:.2f} Q={qual:.3f}")
    return trace
