"""A grasp's quality over the GP's posterior: joint samples of the surface at its contacts.

For a grasp with contacts c_k on the mean surface, K joint posterior samples of the latent f are drawn at each
contact and at ±h along the three axes around it (7 points per contact, one joint Gaussian over all of them).
In each sample s the surface near c_k is f_s's first-order model: its gradient g_s from the central differences,
the contact moves to ``c_k − f_s(c_k) g_s / |g_s|²`` (the nearest point of that plane) and the normal becomes
``g_s / |g_s|``. The L1 quality of every sample's contacts (one batch) gives an estimated probability of force
closure, P(Q > 0), and a lower quantile of Q. The GP's posterior is much wider than its real error
(:data:`POSTERIOR_SCALE`, measured on training shapes), so the samples' deviation from the mean is scaled by
``scale``. With the posterior's spread → 0 every sample is the mean surface
and both reduce to the mean shape's Q (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps import Grasp, l1_quality

__all__ = ["POSTERIOR_SCALE", "PosteriorQuality", "posterior_quality"]

#: the posterior's standard deviation is this many times too wide for the real error of the estimate: median
#: |d| / σ_d = 0.144 on 12 training shapes of envs/library.toml vs 0.674 for a calibrated Gaussian
#: (scripts/calibrate_spread.py); samples are drawn with the posterior's deviation from the mean scaled by it
POSTERIOR_SCALE = 0.21

_OFFSETS = torch.tensor([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                        dtype=torch.float64)


@dataclass(frozen=True)
class PosteriorQuality:
    """Q of B grasps over K posterior samples of the surface."""

    quality: np.ndarray  # (K, B) Q per sample
    samples: int
    seed: int
    quantile: float
    scale: float = 1.0

    @property
    def p_force_closure(self) -> np.ndarray:
        """``(B,)`` the fraction of samples in which the grasp is force closed."""
        return (self.quality > 0).mean(axis=0)

    @property
    def q_low(self) -> np.ndarray:
        """``(B,)`` the ``quantile`` (e.g. 10 %) of Q over the samples."""
        return np.quantile(self.quality, self.quantile, axis=0)

    def to_json(self, i: int = 0) -> dict:
        return {"samples": self.samples, "seed": self.seed, "scale": self.scale, "p_force_closure": float(self.p_force_closure[i]),
                f"q_p{round(self.quantile * 100)}": float(self.q_low[i]),
                "q_median": float(np.median(self.quality[:, i])),
                "rule": "K joint GP posterior samples of f at each contact and +-h around it; in each, the contact "
                        "moves to the sampled surface's plane and takes its normal; Q (L1) per sample"}


def posterior_quality(surface, contacts: torch.Tensor, center_of_mass: torch.Tensor, torque_radius: float, *,
                      samples: int = 32, seed: int = 0, scale: float = POSTERIOR_SCALE, h: float = 0.003,
                      quantile: float = 0.1, mu: float = 0.5,
                      n_edges: int = 8, torsion: float | None = 0.005) -> PosteriorQuality:
    """Q of grasps with ``contacts (B, C, 3)`` over ``samples`` joint posterior samples of ``surface`` (a GP with
    :meth:`~graspmoduli.surfaces.GPImplicitSurface.sample_posterior`), seeded by ``seed``; see the module
    docstring. ``h``: the finite-difference step (metres)."""
    if int(samples) != samples or samples < 1:
        raise InvalidArgumentError(f"samples must be a positive integer; received {samples!r}")
    if not hasattr(surface, "sample_posterior"):
        raise InvalidArgumentError(f"posterior samples need a GP surface; received {type(surface).__name__}")
    c = torch.as_tensor(contacts, dtype=torch.float64).detach()
    B, C = c.shape[:2]
    pts = (c[:, :, None, :] + h * _OFFSETS).reshape(-1, 3)  # (B C 7, 3)
    gen = torch.Generator().manual_seed(int(seed))
    mean = surface.value(pts)
    f = (mean + scale * (surface.sample_posterior(pts, samples, generator=gen) - mean)).reshape(samples, B, C, 7)
    g = torch.stack([f[..., 1] - f[..., 2], f[..., 3] - f[..., 4], f[..., 5] - f[..., 6]], dim=-1) / (2 * h)
    gn2 = (g * g).sum(-1, keepdim=True).clamp_min(1e-300)
    c_s = c - f[..., :1] * g / gn2  # (K, B, C, 3)
    n_s = g / gn2.sqrt()
    com = torch.as_tensor(center_of_mass, dtype=torch.float64).reshape(1, 1, 3).expand(samples, B, 3)
    q = l1_quality(Grasp(c_s, n_s, com, torque_radius=float(torque_radius)), mu=mu, n_edges=n_edges, torsion=torsion)
    return PosteriorQuality(q.detach().numpy(), int(samples), int(seed), float(quantile), float(scale))
