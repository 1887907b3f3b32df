"""The GP's uncertainty in the grasp objective and the posterior-sample quality."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps import Grasp, l1_quality
from graspmoduli.hands import load_hand
from graspmoduli.planning import nearest_texels, objective_on
from graspmoduli.planning.posterior import posterior_quality
from graspmoduli.surfaces import GPImplicitSurface
from tests.conftest import AnalyticSphere


@pytest.fixture(scope="module")
def hand():
    return load_hand("sdh")


@pytest.fixture(scope="module")
def box_obs(small_box):
    """The small box the fixture grasps close on, seen once and touched: the grasps sit on its estimate."""
    from graspmoduli.sensing import observe

    return observe(small_box.mesh, n_visual=200, touches=8, seed=0)


@pytest.fixture(scope="module")
def box_gp(box_obs):
    return GPImplicitSurface(box_obs)


@pytest.fixture(scope="module")
def box_state(hand, three_finger_grasp):
    T, q, _, _ = three_finger_grasp
    return hand.pack_state(torch.from_numpy(T)[None], torch.from_numpy(q)[None])


class ScaledVariance:
    """A GP whose posterior variance is multiplied by ``eps`` (mean unchanged): σ → 0 as eps → 0."""

    def __init__(self, gp, eps):
        self.gp, self.eps, self.frame = gp, eps, gp.frame

    def value_gradient_hessian(self, x):
        return self.gp.value_gradient_hessian(x)

    def value_and_gradient(self, x):
        return self.gp.value_and_gradient(x)

    def value(self, x):
        return self.gp.value(x)

    def gradient(self, x):
        return self.gp.gradient(x)

    def variance(self, x):
        return self.eps * self.gp.variance(x)

    def variance_gradient(self, x):
        return self.eps * self.gp.variance_gradient(x)

    def sample_posterior(self, x, n, generator=None):
        mean = self.gp.value(x)
        return mean + self.eps**0.5 * (self.gp.sample_posterior(x, n, generator) - mean)


def _central_differences(obj, x: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """``(state_dim,)`` the energy's gradient at the one state ``x`` by central differences (step ``h``)."""
    fd = []
    for j in range(x.shape[1]):
        e = torch.zeros_like(x)
        e[0, j] = h
        with torch.no_grad():
            fd.append(float(obj.terms(x + e).energy - obj.terms(x - e).energy) / (2 * h))
    return torch.tensor(fd, dtype=torch.float64)


def _objective(hand, surface, x, **kw):
    return objective_on(hand, surface, surface.frame.bounds_world(), nearest_texels(hand, surface, x), **kw)


def test_zero_weights_are_the_mean_shapes_objective(hand, box_gp, box_state):
    plain = _objective(hand, box_gp, box_state).terms(box_state)
    off = _objective(hand, box_gp, box_state, w_spread=0.0, kappa=0.0).terms(box_state)
    assert torch.equal(plain.energy, off.energy)
    assert off.spread is None


def test_spread_terms_vanish_as_the_variance_goes_to_zero(hand, box_gp, box_state):
    mean = float(_objective(hand, box_gp, box_state).terms(box_state).energy)
    gaps = []
    for eps in (1e-4, 1e-8, 1e-12):
        s = ScaledVariance(box_gp, eps)
        gaps.append(abs(float(_objective(hand, s, box_state, w_spread=0.05, kappa=0.5).terms(box_state).energy) - mean))
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 1e-3 * max(abs(mean), 1.0)


def test_spread_term_gradient_is_exact(hand, box_gp, box_state):
    obj = _objective(hand, box_gp, box_state, w_spread=0.05)
    plain = _objective(hand, box_gp, box_state)
    assert float(obj.terms(box_state).energy - plain.terms(box_state).energy) > 1e-3  # the term is there
    x = box_state.clone().requires_grad_(True)
    obj.terms(x).energy.sum().backward()
    fd = _central_differences(obj, box_state)
    assert float((x.grad[0] - fd).norm() / fd.norm()) < 1e-4  # central differences, h = 1e-6


def test_spread_is_small_on_observed_points_and_large_on_the_unseen_side(box_gp, box_obs):
    """σ_d = √v / |∇m| is the surface's positional uncertainty: near the data it is a few mm at most."""
    seen = box_obs.points[:20]
    f, g = box_gp.value_and_gradient(seen)
    sd_seen = box_gp.variance(seen).sqrt() / g.norm(dim=-1)
    centre = box_obs.points.mean(0)
    away = centre + 3 * (centre - seen)  # mirrored through the centre and beyond: far from every observation
    f, g = box_gp.value_and_gradient(away)
    sd_away = box_gp.variance(away).sqrt() / g.norm(dim=-1)
    assert float(sd_seen.median()) < float(sd_away.median())


def test_uncertainty_terms_need_a_variance(hand, box_state):
    sphere = AnalyticSphere(center=(0.0, 0.0, 0.05), radius=0.03)
    with pytest.raises(InvalidArgumentError, match="posterior variance"):
        _objective(hand, sphere, box_state, w_spread=0.1)
    with pytest.raises(InvalidArgumentError, match="kappa"):
        _objective(hand, AnalyticSphere(), box_state, kappa=-1.0)


def test_posterior_covariance_diagonal_is_the_variance(box_gp, box_obs):
    x = box_obs.points[:7] + 0.01
    mean, cov = box_gp.posterior_covariance(x)
    torch.testing.assert_close(mean, box_gp.mean(x))
    torch.testing.assert_close(torch.diagonal(cov), box_gp.variance(x), rtol=1e-6, atol=1e-9)


def test_posterior_samples_have_the_posterior_moments(box_gp, box_obs):
    x = box_obs.points[:4] + 0.02
    mean, cov = box_gp.posterior_covariance(x)
    s = box_gp.sample_posterior(x, 20000, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(s.mean(0), mean, atol=4 * float(cov.diagonal().max().sqrt()) / 20000**0.5, rtol=0)
    torch.testing.assert_close(torch.cov(s.T), cov, atol=0.05 * float(cov.diagonal().max()), rtol=0)


def test_one_sample_at_zero_spread_is_the_mean_shapes_quality(hand, box_gp, box_state, small_box):
    obj = _objective(hand, box_gp, box_state)
    t = obj.terms(box_state)
    pq = posterior_quality(ScaledVariance(box_gp, 1e-16), t.contacts, obj.z, obj.rho, samples=1, seed=3, h=1e-4)
    # the contacts move onto the mean surface's tangent plane: the mean shape's Q at the projected contacts
    f, g = box_gp.value_and_gradient(t.contacts[0])
    c = t.contacts[0] - (f / (g * g).sum(-1)).unsqueeze(-1) * g
    q = l1_quality(Grasp(c[None], (g / g.norm(dim=-1, keepdim=True))[None], obj.z[None], torque_radius=obj.rho),
                   torsion=0.005)
    assert pq.quality.shape == (1, 1)
    assert pq.quality[0, 0] == pytest.approx(float(q[0]), rel=1e-3, abs=1e-6)


def test_posterior_quality_is_seeded_and_batched(hand, box_gp, box_state):
    obj = _objective(hand, box_gp, box_state)
    c = obj.terms(box_state).contacts
    a = posterior_quality(box_gp, c, obj.z, obj.rho, samples=16, seed=5)
    b = posterior_quality(box_gp, c, obj.z, obj.rho, samples=16, seed=5)
    other = posterior_quality(box_gp, c, obj.z, obj.rho, samples=16, seed=6)
    np.testing.assert_array_equal(a.quality, b.quality)
    assert not np.array_equal(a.quality, other.quality)
    two = posterior_quality(box_gp, c.expand(2, -1, -1), obj.z, obj.rho, samples=16, seed=5)
    assert two.quality.shape == (16, 2)
    assert 0.0 <= a.p_force_closure[0] <= 1.0 and a.q_low[0] <= np.median(a.quality[:, 0])
    with pytest.raises(InvalidArgumentError):
        posterior_quality(box_gp, c, obj.z, obj.rho, samples=0)


def test_anchor_term_is_the_felt_contacts_squared_distance_and_its_gradient_is_exact(hand, box_gp, box_state):
    """The felt-contact term adds w · Σ_k |c_k − a_k|² / σ² over the fingers with an anchor (NaN: none, no term), with
    an exact gradient; all-NaN anchors are the plain objective."""
    plain = _objective(hand, box_gp, box_state)
    t = plain.terms(box_state)
    anchors = t.contacts.detach() + torch.tensor([0.003, -0.002, 0.001], dtype=torch.float64)
    anchors[0, 1] = float("nan")  # the second finger felt nothing
    obj = _objective(hand, box_gp, box_state, anchors=anchors, w_anchor=0.2)
    gap = ((t.contacts - anchors)[0, [0, 2]] ** 2).sum()
    assert float(obj.terms(box_state).energy - t.energy) == pytest.approx(0.2 * float(gap) / plain.sigma**2, rel=1e-9)
    none = _objective(hand, box_gp, box_state, anchors=torch.full_like(anchors, float("nan")), w_anchor=0.2)
    assert torch.equal(none.terms(box_state).energy, t.energy)
    x = box_state.clone().requires_grad_(True)
    obj.terms(x).energy.sum().backward()
    fd = _central_differences(obj, box_state)
    assert torch.isfinite(x.grad).all() and float((x.grad[0] - fd).norm() / fd.norm()) < 1e-4
    with pytest.raises(InvalidArgumentError, match="anchors must have shape"):
        _objective(hand, box_gp, box_state, anchors=anchors[:, :2], w_anchor=0.2)
    with pytest.raises(InvalidArgumentError, match="w_anchor"):
        _objective(hand, box_gp, box_state, anchors=anchors, w_anchor=-1.0)
