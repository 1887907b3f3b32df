"""The parametrised shape spaces: closed-form bases and shapes, exact gradients, fits, convex combinations."""

import math

import numpy as np
import pytest
import torch

import graspmoduli as gm
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.surfaces import ShapePath, extract_level_set
from graspmoduli.surfaces.shape_spaces import (
    CoefficientPath,
    CylindricalSurface,
    RevolutionSurface,
    SphericalHarmonicSurface,
    fit_shape_model,
    fit_shape_model_pair,
    legendre,
    real_spherical_harmonics,
)
from graspmoduli.surfaces.shape_spaces import _fibonacci as fibonacci


def _points(n=40, seed=0, lo=-0.08, hi=0.08):
    g = torch.Generator().manual_seed(seed)
    return lo + (hi - lo) * torch.rand(n, 3, generator=g, dtype=torch.float64)


# ------------------------------------------------------------------------------------------------- bases
def test_real_spherical_harmonics_equal_scipy_without_the_condon_shortley_phase():
    from scipy.special import sph_harm_y

    u = fibonacci(300)
    Y = real_spherical_harmonics(u, 7).numpy()
    theta, phi = torch.arccos(u[:, 2]).numpy(), torch.atan2(u[:, 1], u[:, 0]).numpy()
    for l in range(8):  # noqa: E741
        for m in range(-l, l + 1):
            ref = sph_harm_y(l, abs(m), theta, phi)
            want = ref.real if m == 0 else math.sqrt(2) * (-1) ** m * (ref.real if m > 0 else ref.imag)
            np.testing.assert_allclose(Y[:, l * l + l + m], want, atol=1e-12)


def test_real_spherical_harmonics_are_orthonormal_and_smooth_at_the_poles():
    u = fibonacci(20000)
    Y = real_spherical_harmonics(u, 5)
    G = Y.T @ Y * (4 * math.pi / u.shape[0])  # quadrature on a near-uniform sphere of directions
    assert torch.allclose(G, torch.eye(36, dtype=torch.float64), atol=2e-3)
    pole = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(real_spherical_harmonics(pole, 5).sum(), pole)
    assert bool(torch.isfinite(g).all())


def test_legendre_polynomials_closed_form():
    s = torch.linspace(-1, 1, 11, dtype=torch.float64)
    P = legendre(s, 3)
    assert torch.allclose(P[:, 2], (3 * s**2 - 1) / 2) and torch.allclose(P[:, 3], (5 * s**3 - 3 * s) / 2)


# ------------------------------------------------------------------------------------------------- shapes
def test_a_degree_zero_harmonic_surface_is_the_sphere():
    c, r = torch.tensor([0.01, -0.02, 0.05], dtype=torch.float64), 0.04
    s = SphericalHarmonicSurface([r * math.sqrt(4 * math.pi)], c)
    x = _points(50) + c
    assert torch.allclose(s.value(x), torch.linalg.norm(x - c, dim=-1) - r, atol=1e-14)
    mesh = extract_level_set(s, resolution=65).mesh
    assert abs(mesh.volume - 4 / 3 * math.pi * r**3) / (4 / 3 * math.pi * r**3) < 0.01


def test_a_constant_cylindrical_surface_is_the_capped_cylinder():
    r, z0, z1 = 0.03, 0.0, 0.12
    coef = torch.zeros(5, 3, dtype=torch.float64)
    coef[0, 0] = r
    s = CylindricalSurface(coef, [0.01, 0.02], z0, z1)
    x = torch.tensor([[0.01 + 0.05, 0.02, 0.06], [0.01, 0.02, 0.06], [0.01, 0.02, 0.2]], dtype=torch.float64)
    assert torch.allclose(s.value(x), torch.tensor([0.05 - r, -r, 0.2 - z1], dtype=torch.float64), atol=1e-14)
    mesh = extract_level_set(s, resolution=65).mesh
    assert abs(mesh.volume - math.pi * r * r * (z1 - z0)) / (math.pi * r * r * (z1 - z0)) < 0.02
    rev = RevolutionSurface([r, 0.0, 0.0], [0.01, 0.02], z0, z1)
    assert torch.allclose(rev.value(_points()), s.value(_points()), atol=1e-14)


@pytest.mark.parametrize("make", [
    lambda: SphericalHarmonicSurface(0.01 * torch.randn(16, generator=torch.Generator().manual_seed(1),
                                                        dtype=torch.float64) + torch.tensor([0.15] + [0.0] * 15,
                                                                                            dtype=torch.float64),
                                     [0.0, 0.0, 0.0]),
    lambda: CylindricalSurface(0.004 * torch.randn(5, 4, generator=torch.Generator().manual_seed(2),
                                                   dtype=torch.float64) + 0.03 * torch.eye(5, 4, dtype=torch.float64),
                               [0.0, 0.0], -0.05, 0.06),
], ids=["sph", "cyl"])
def test_gradients_equal_central_differences_and_gradcheck(make):
    s = make()
    x = _points(30, seed=3)
    f, g = s.value_and_gradient(x)
    assert torch.equal(f, s.value(x)) and torch.equal(g, s.gradient(x))
    eps = 1e-6
    fd = torch.stack([(s.value(x + eps * e) - s.value(x - eps * e)) / (2 * eps) for e in torch.eye(3, dtype=x.dtype)],
                     -1)
    assert torch.allclose(g, fd, atol=1e-6)
    assert torch.autograd.gradcheck(lambda p: s._value(p), (x[:5].clone().requires_grad_(True),))
    f2, g2, H = s.value_gradient_hessian(x)
    assert torch.allclose(f2, f) and torch.allclose(g2, g, atol=1e-15) and torch.allclose(H, H.transpose(-1, -2))
    xa = x.clone().requires_grad_(True)  # the exact Hessian, by double backward through the value
    (ga,) = torch.autograd.grad(s._value(xa).sum(), xa, create_graph=True)
    H_exact = torch.stack([torch.autograd.grad(ga[:, i].sum(), xa, retain_graph=True)[0] for i in range(3)], -2)
    assert torch.allclose(H, H_exact, atol=1e-6 * float(H_exact.abs().max()))


@pytest.mark.parametrize("model", ["sph", "cyl", "rev"])
def test_closed_form_gradients_equal_autograd_through_the_value_everywhere(model):
    s = fit_shape_model(gm.observe("bottle"), model)
    g = torch.Generator().manual_seed(0)  # inside, outside, beyond the closing planes and within their rounding
    x = (torch.rand(3000, 3, generator=g, dtype=torch.float64) * torch.tensor([0.16, 0.16, 0.34], dtype=torch.float64)
         - torch.tensor([0.08, 0.08, 0.04], dtype=torch.float64))
    f, grad = s.value_and_gradient(x)
    xa = x.clone().requires_grad_(True)
    fa = s._value(xa)
    (ga,) = torch.autograd.grad(fa.sum(), xa)
    assert torch.allclose(f, fa.detach(), atol=1e-15) and torch.allclose(grad, ga, atol=1e-12)


def test_the_cylindrical_value_is_smooth_across_the_closing_planes():
    s = fit_shape_model(gm.observe("bottle"), "cyl")
    z = torch.linspace(s.z1 - 0.002, s.z1 + 0.002, 401, dtype=torch.float64)  # through the top plane, inside its rounding
    x = torch.stack([torch.full_like(z, float(s.axis[0]) + 0.02), torch.full_like(z, float(s.axis[1])), z], -1)
    dz = s.gradient(x)[:, 2]
    assert float((dz[1:] - dz[:-1]).abs().max()) < 0.05  # no jump in the height derivative (C¹)


def test_batched_points_equal_one_at_a_time():
    s = fit_shape_model(gm.observe("bottle"), "cyl")
    x = _points(12).reshape(3, 4, 3)
    f, g = s.value_and_gradient(x)
    for i in range(3):
        for j in range(4):
            fi, gi = s.value_and_gradient(x[i, j])
            assert torch.allclose(f[i, j], fi, atol=1e-15) and torch.allclose(g[i, j], gi, atol=1e-15)


# ------------------------------------------------------------------------------------------------- fits
def test_a_fit_to_points_of_a_harmonic_shape_recovers_it():
    true = SphericalHarmonicSurface(torch.tensor([0.2, 0.0, 0.01, 0.0, 0.004, 0, 0, 0, 0.003], dtype=torch.float64),
                                    [0.0, 0.0, 0.1])
    pts = true.sample_surface(3000)
    fit = fit_shape_model(pts, "sph", degree=2, smoothing=0.0, centre=true.centre)
    assert torch.allclose(fit.coefficients, true.coefficients, atol=1e-9)


def test_a_fit_to_points_of_a_cylindrical_shape_recovers_it():
    coef = torch.zeros(5, 3, dtype=torch.float64)
    coef[0, 0], coef[1, 1], coef[4, 2] = 0.04, 0.005, -0.003
    true = CylindricalSurface(coef, [0.02, -0.01], 0.0, 0.15)
    pts = true.sample_surface(4000)
    fit = fit_shape_model(pts, "cyl", orders=2, degree=2, smoothing=0.0, centre=[0.02, -0.01],
                          heights=(0.0, 0.15))
    assert torch.allclose(fit.coefficients, coef, atol=1e-9)
    rev = fit_shape_model(pts, "rev", degree=2, smoothing=0.0, centre=[0.02, -0.01], heights=(0.0, 0.15))
    assert torch.allclose(rev.coefficients[0], coef[0], atol=1e-3)  # the angular terms average out


def test_fits_of_a_real_view_come_within_millimetres_of_the_object():
    bottle = gm.make_object("bottle")
    obs = gm.observe(bottle, touches=5, seed=0)
    from graspmoduli.surfaces.metrics import shape_metrics

    chamfer = {m: shape_metrics(extract_level_set(fit_shape_model(obs, m), resolution=49).mesh, bottle.mesh,
                                seed=0).chamfer for m in ("sph", "cyl", "rev")}
    assert chamfer["cyl"] < 0.005 and chamfer["rev"] < 0.01 and chamfer["sph"] < 0.01, chamfer


def test_bad_fits_and_shapes_are_refused_with_clear_errors():
    with pytest.raises(InvalidArgumentError, match="unknown shape model"):
        fit_shape_model(_points(), "box")
    with pytest.raises(InvalidArgumentError, match="GPImplicitSurface"):
        fit_shape_model(_points(), "gp")
    with pytest.raises(InvalidArgumentError, match="orders .* cylindrical model's"):
        fit_shape_model(_points(), "rev", orders=2)
    with pytest.raises(InvalidArgumentError, match="degree must be a non-negative integer"):
        fit_shape_model(_points(), "sph", degree=2.5)
    with pytest.raises(InvalidArgumentError, match="at least 10"):
        fit_shape_model(_points(5), "sph")
    with pytest.raises(InvalidArgumentError, match="smoothing"):
        fit_shape_model(_points(), "sph", smoothing=-1.0)
    with pytest.raises(InvalidArgumentError, match=r"\(L \+ 1\)"):
        SphericalHarmonicSurface(torch.zeros(5), [0, 0, 0])
    with pytest.raises(InvalidArgumentError, match="z0 < z1"):
        CylindricalSurface(torch.zeros(3, 2), [0, 0], 0.1, 0.1)
    flat = torch.cat([_points(50)[:, :2], torch.zeros(50, 1, dtype=torch.float64)], -1)
    with pytest.raises(InvalidArgumentError, match="span no height"):
        fit_shape_model(flat, "cyl")
    slab = flat + torch.tensor([0.0, 0.0, 0.008], dtype=torch.float64) * (torch.arange(50) % 2)[:, None]
    with pytest.raises(InvalidArgumentError, match="between the closing planes"):
        fit_shape_model(slab, "rev")


# ------------------------------------------------------------------------------------------------- deformation
@pytest.mark.parametrize("model", ["sph", "cyl", "rev"])
def test_the_straight_path_between_two_fits_is_the_convex_combination_of_their_coefficients(model):
    obs1, obs2 = gm.observe("box", seed=0), gm.observe("bottle", seed=1)
    a, b = fit_shape_model_pair(obs1, obs2, model)
    alone = fit_shape_model(obs1, model)  # the first is fitted about its own centre, as it is alone
    assert torch.allclose(a.coefficients, alone.coefficients, atol=1e-12)
    path = CoefficientPath(a, b)
    assert path.at(0.0) is a and path.at(1.0) is b and path.linear == (model == "sph")
    x = _points(40, lo=-0.1, hi=0.2)
    for t in (0.3, 0.75):
        mid = path.at(t)
        assert torch.allclose(mid.coefficients, (1 - t) * a.coefficients + t * b.coefficients, atol=1e-15)
        assert torch.equal(path.value(x, t), mid.value(x))
        if model == "sph":  # one centre: the coefficients enter linearly, the path is also the values' blend
            assert torch.allclose(path.value(x, t), ShapePath(a, b).value(x, t), atol=1e-12)
        else:  # each keeps its own height; the closing planes move with t
            assert a.z1 != pytest.approx(b.z1) and mid.z1 == pytest.approx((1 - t) * a.z1 + t * b.z1)
    with pytest.raises(InvalidArgumentError, match="one basis|one centre|one axis"):
        a.blend(fit_shape_model(gm.observe("box"), model, degree=2), 0.5)
    with pytest.raises(InvalidArgumentError, match=r"t must lie in \[0, 1\]"):
        a.blend(b, 1.5)


def test_the_cylindrical_path_is_the_values_blend_only_away_from_the_closing_planes():
    obs1, obs2 = gm.observe("box", seed=0), gm.observe("bottle", seed=1)
    a = fit_shape_model(obs1, "cyl", centre=[0.0, 0.0], heights=(0.0, 0.2))
    b = fit_shape_model(obs2, "cyl", centre=[0.0, 0.0], heights=(0.0, 0.2), frame=a.frame)
    path, blend = CoefficientPath(a, b), ShapePath(a, b)
    g = torch.Generator().manual_seed(5)
    x = torch.cat([0.08 * (torch.rand(400, 2, generator=g, dtype=torch.float64) - 0.5),
                   0.24 * torch.rand(400, 1, generator=g, dtype=torch.float64) - 0.02], -1)
    diff = (path.value(x, 0.5) - blend.value(x, 0.5)).abs()
    mid = (x[:, 2] > 0.03) & (x[:, 2] < 0.17)  # > 2 cm from both planes: the side wall's term decides
    assert float(diff[mid].max()) < 1e-12
    assert float(diff[~mid].max()) > 1e-4  # near the planes the smooth maximum is not linear: the two differ


def test_the_pipeline_reconstructs_plans_and_transfers_with_a_shape_model(tmp_path):
    r = gm.reconstruct("bottle", shape_model="cyl")
    assert isinstance(r.surface, CylindricalSurface) and r.to_json()["shape"]["model"] == "cyl"
    assert r.to_json()["kernel"] is None and "cylindrical" in r.summary()
    r.save(tmp_path / "rec")
    p = gm.plan(r, chains=4, iters=20, physics=False)
    assert p.reconstruction.shape_model == "cyl" and np.isfinite(p.quality) and p.to_json()["shape_model"] == "cyl"
    with pytest.raises(InvalidArgumentError, match="need the GP's posterior"):
        gm.plan("bottle", shape_model="sph", verify_touches=1)
    with pytest.raises(InvalidArgumentError, match="unknown shape model"):
        gm.reconstruct("bottle", shape_model="nurbs")
    with pytest.raises(InvalidArgumentError, match="the grasp library compares and carries GP estimates"):
        gm.grasp(r)
    with pytest.raises(InvalidArgumentError, match="the shape models disagree"):
        gm.plan(r, shape_model="sph")
    with pytest.raises(InvalidArgumentError, match="the kernel and its hyperparameters are the GP's"):
        gm.reconstruct("bottle", shape_model="rev", kernel="matern32")
    t = gm.transfer("box", "bottle", shape_model="cyl", steps=2, iters=5, physics=False)
    assert isinstance(t.path, CoefficientPath) and t.to_json()["shape_model"] == "cyl"
    assert len(t.trace) == 3 and t.trace[-1].t == 1.0 and np.isfinite(t.quality)
    t.save(tmp_path / "transfer")
    with pytest.raises(InvalidArgumentError, match="the shape models disagree"):
        gm.transfer(r, gm.reconstruct("box"), steps=1, physics=False)
    d = gm.deform("box", "bottle", shape_models=["sph", "rev"], ts=(0.0, 1.0), resolution=33)
    assert list(d.level_sets) == ["sph", "rev"] and d.to_json()["shape_models"] == ["sph", "rev"]
