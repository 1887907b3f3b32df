import gpytorch
import numpy as np
import pytest
import torch

from graspmoduli.errors import (
    DegenerateInputError,
    InputDataWarning,
    InvalidArgumentError,
    InvalidPointsError,
    OutOfModelCubeError,
)
from graspmoduli.objects import ModelFrame
from graspmoduli.surfaces import GPImplicitSurface

KERNELS = ["thin_plate", "matern32"]


def _fd_gradient(fn, x, eps=1e-6):
    cols = []
    for e in torch.eye(3, dtype=torch.float64):
        cols.append((fn(x + eps * e) - fn(x - eps * e)) / (2 * eps))
    return torch.stack(cols, dim=-1)


@pytest.fixture(scope="module", params=KERNELS)
def gp(request, sphere_obs):
    return GPImplicitSurface(sphere_obs, kernel=request.param)


def _query_points(gp, n=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo, hi = (torch.from_numpy(b) for b in gp.frame.bounds_world())
    return lo + (hi - lo) * (0.2 + 0.6 * torch.rand(n, 3, generator=g, dtype=torch.float64))


def test_mean_near_zero_on_data_and_signs_at_anchors(gp):
    m_data = gp.mean(gp.data_points)
    assert float(m_data.abs().mean()) < 0.05 and float(m_data.abs().max()) < 0.2
    m_anchor = gp.mean(gp.anchor_points)
    assert float(m_anchor[0]) < -0.5  # interior point, target -1
    assert bool((m_anchor[1:] > 0.5).all())  # exterior points, target +1


def test_fast_path_equals_gpytorch(gp):
    x = _query_points(gp)
    m, v = gp.mean_and_variance(x)
    with gpytorch.settings.max_cholesky_size(10_000):
        m_ref, v_ref = gp.predict_gpytorch(x)
    assert torch.allclose(m, m_ref, atol=1e-8, rtol=1e-8)
    assert torch.allclose(v, v_ref, atol=1e-8, rtol=1e-6)


def test_gradient_matches_finite_differences(gp):
    x = _query_points(gp, 20, 1)
    g = gp.gradient(x)
    fd = _fd_gradient(gp.mean, x)
    assert torch.allclose(g, fd, rtol=1e-5, atol=1e-5 * float(fd.abs().max()))
    gv = gp.variance_gradient(x)
    fdv = _fd_gradient(gp.variance, x)
    assert torch.allclose(gv, fdv, rtol=1e-4, atol=1e-5 * float(fdv.abs().max()))


def test_hessian_fast_path_equals_autograd_and_finite_differences(gp):
    x = _query_points(gp, 20, 2)
    f, g, H = gp.value_gradient_hessian(x)
    assert torch.allclose(f, gp.mean(x), atol=1e-12) and torch.allclose(g, gp.gradient(x), atol=1e-12)
    ref = gp._mean_hessian_model(gp.frame.to_model(x), gp.train_x) * gp.frame.scale**2  # the any-kernel path
    assert torch.allclose(H, ref, atol=1e-8 * float(ref.abs().max()))
    assert torch.allclose(H, H.transpose(1, 2), atol=1e-12 * float(H.abs().max()))
    fd = _fd_gradient(gp.gradient, x, eps=1e-5)  # (n, 3, 3): column j = ∂g/∂x_j
    assert torch.allclose(H, fd, atol=1e-6 * float(fd.abs().max()))
    # finite exactly at training points (where autograd through r = |x - X| is 0/0)
    Hd = gp.predict(gp.data_points[:5], mean=False, hessian=True)["hessian"]
    assert bool(torch.isfinite(Hd).all())
    fd_d = _fd_gradient(gp.gradient, gp.data_points[:5], eps=1e-8)  # ∇²(r³) is only Lipschitz at r = 0
    assert torch.allclose(Hd, fd_d, atol=1e-5 * float(fd_d.abs().max()))
    # chunked = whole, batched shapes
    flat = _query_points(gp, 30, 3)
    small = gp.predict(flat, hessian=True, chunk_size=7)["hessian"]
    assert torch.allclose(small, gp.predict(flat, hessian=True)["hessian"], atol=1e-13)
    assert gp.predict(flat.reshape(5, 6, 3), hessian=True)["hessian"].shape == (5, 6, 3, 3)


def test_normals_point_outward_on_a_sphere(gp, sphere_obj):
    c = torch.tensor(sphere_obj.centroid)
    x = gp.data_points
    n = gp.normals(x)
    radial = (x - c) / torch.linalg.norm(x - c, dim=1, keepdim=True)
    assert float((n * radial).sum(-1).mean()) > 0.9


def test_batched_equals_looped_and_shapes(gp):
    x = _query_points(gp, 24, 2).reshape(2, 3, 4, 3)
    m = gp.mean(x)
    g = gp.gradient(x)
    assert m.shape == (2, 3, 4) and g.shape == (2, 3, 4, 3)
    flat = x.reshape(-1, 3)
    looped = torch.stack([gp.mean(p) for p in flat])
    assert torch.allclose(m.reshape(-1), looped, atol=1e-12)
    assert gp.mean(flat[0]).shape == ()
    small = gp.predict(flat, variance=True, gradient=True, chunk_size=5)
    big = gp.predict(flat, variance=True, gradient=True)
    for k in ("mean", "variance", "gradient"):
        assert torch.allclose(small[k], big[k], atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_rank_k_update_equals_refit(kernel, sphere_obs):
    base = type(sphere_obs)(sphere_obs.visual, sphere_obs.haptic[:2], sphere_obs.haptic_normals[:2])
    gp = GPImplicitSurface(base, kernel=kernel)
    new = sphere_obs.haptic[2:]
    gp.add_observations(new)
    # the reference: the same training set, factorised from scratch
    ref = GPImplicitSurface(base, kernel=kernel)
    ref.model.set_train_data(gp.train_x, gp.train_y, strict=False)
    ref.refit()
    assert torch.allclose(gp.L, ref.L, atol=1e-9)
    x = _query_points(gp, 30, 3)
    m, v = gp.mean_and_variance(x)
    m2, v2 = ref.mean_and_variance(x)
    assert torch.allclose(m, m2, atol=1e-10) and torch.allclose(v, v2, atol=1e-10)
    assert gp.n_data == base.points.shape[0] + new.shape[0]
    assert torch.allclose(gp.data_points[-new.shape[0]:], new, atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_rank_k_update_equals_gpytorch_fantasy_model(kernel, sphere_obs):
    """add_observations against GPyTorch's get_fantasy_model under LOVE (fast_pred_var) with Cholesky roots,
    whose mean and variance caches the fantasy update carries over exactly."""
    base = type(sphere_obs)(sphere_obs.visual, sphere_obs.haptic[:2], sphere_obs.haptic_normals[:2])
    gp = GPImplicitSurface(base, kernel=kernel)
    x = _query_points(gp, 30, 5)
    xm = gp.frame.to_model(x)
    with torch.no_grad(), gpytorch.settings.fast_pred_var(), gpytorch.settings.max_cholesky_size(10**6):
        f0 = gp.model(xm)  # builds the caches get_fantasy_model needs
        m0, v0 = gp.mean_and_variance(x)
        assert torch.allclose(f0.mean, m0, atol=1e-8) and torch.allclose(f0.variance, v0, atol=1e-8)
        new = sphere_obs.haptic[2:]
        fant = gp.model.get_fantasy_model(gp.frame.to_model(new), torch.zeros(new.shape[0], dtype=torch.float64))
        f1 = fant(xm)
        gp.add_observations(new)
        m1, v1 = gp.mean_and_variance(x)
    assert torch.allclose(f1.mean, m1, atol=1e-8)
    assert torch.allclose(f1.variance, v1, atol=1e-8)


def test_added_touch_reduces_variance_there(sphere_obs):
    gp = GPImplicitSurface(type(sphere_obs)(sphere_obs.visual, sphere_obs.haptic[:0], sphere_obs.haptic_normals[:0]))
    p = sphere_obs.haptic[:1]
    v0 = float(gp.variance(p))
    gp.add_observations(p)
    assert float(gp.variance(p)) < v0


def test_matern_hyperparameter_fit_improves_likelihood(box_obs):
    gp = GPImplicitSurface(box_obs, kernel="matern32")
    fit = gp.fit_hyperparameters()
    assert fit.losses[-1] < fit.losses[0]
    assert float(gp.kernel.lengthscale.detach()) != pytest.approx(1.0)
    # the fast path was refactorised with the new length-scale
    x = gp.data_points[:10]
    with gpytorch.settings.max_cholesky_size(10_000):
        m_ref, _ = gp.predict_gpytorch(x)
    assert torch.allclose(gp.mean(x), m_ref, atol=1e-8)
    with pytest.raises(InvalidArgumentError, match="no hyperparameters"):
        GPImplicitSurface(box_obs, kernel="thin_plate").fit_hyperparameters()


def test_module_moves_and_serialises(gp, tmp_path):
    sd = gp.state_dict()
    assert "L" in sd and "alpha" in sd
    torch.save(sd, tmp_path / "gp.pt")
    assert (tmp_path / "gp.pt").stat().st_size > 0


@pytest.mark.parametrize(
    "points,err",
    [
        (np.zeros((0, 3)), DegenerateInputError),
        (np.array([[0, 0, 0], [1, 0, 0.0]]), DegenerateInputError),
        (np.array([[0, 0, 0], [0, 0, np.nan], [1, 1, 1.0]]), InvalidPointsError),
        (np.array([[0, 0, 0], [0, 0, np.inf], [1, 1, 1.0]]), InvalidPointsError),
        (np.tile([[0.1, 0.2, 0.3]], (10, 1)), DegenerateInputError),  # duplicated
        (np.linspace(0, 1, 10)[:, None] * [[1.0, 2.0, 3.0]], DegenerateInputError),  # collinear
        (np.zeros((5, 2)), InvalidPointsError),
        ("not points", InvalidPointsError),
    ],
    ids=["empty", "two", "nan", "inf", "duplicated", "collinear", "2d", "string"],
)
def test_bad_input_raises_with_values(points, err):
    with pytest.raises(err) as info:
        GPImplicitSurface(torch.as_tensor(points) if not isinstance(points, str) else points)
    assert str(info.value)  # a message with the values


def test_points_outside_a_fixed_frame_raise(sphere_obs):
    frame = ModelFrame(center=(0.0, 0.0, 0.0), scale=10.0)  # cube of half-side 0.15 m at the origin
    with pytest.raises(OutOfModelCubeError):
        GPImplicitSurface(sphere_obs.points + torch.tensor([0.5, 0, 0], dtype=torch.float64), frame=frame)
    gp = GPImplicitSurface(sphere_obs)
    with pytest.raises(OutOfModelCubeError):
        gp.add_observations(torch.tensor([[5.0, 5.0, 5.0]], dtype=torch.float64))


def test_float32_input_warns_and_computes_in_float64(sphere_obs):
    with pytest.warns(InputDataWarning):
        gp = GPImplicitSurface(sphere_obs.points.float())
    assert gp.alpha.dtype == torch.float64


def test_invalid_arguments(sphere_obs):
    with pytest.raises(InvalidArgumentError):
        GPImplicitSurface(sphere_obs, kernel="gaussian")
    with pytest.raises(InvalidArgumentError):
        GPImplicitSurface(sphere_obs, noise=0.0)
    gp = GPImplicitSurface(sphere_obs)
    with pytest.raises(InvalidPointsError):
        gp.mean(torch.zeros(4, dtype=torch.float64))


def test_thin_plate_mean_fast_path_equals_the_generic_expansion(sphere_obs):
    from graspmoduli.surfaces.gp import radial_expansion, thin_plate_mean_expansion

    gp = GPImplicitSurface(sphere_obs, kernel="thin_plate")
    assert gp.thin_plate_radius == pytest.approx(3.0 * 3.0**0.5)
    assert GPImplicitSurface(sphere_obs, kernel="matern32").thin_plate_radius is None
    c = torch.cat([gp.frame.to_model(_query_points(gp, 50, 4)), gp.train_x[:7]])  # training points: r = 0
    Ks, G, H = radial_expansion(c, gp.train_x, gp.alpha, gp.radial_profiles, True, True)
    f2, G2, H2 = thin_plate_mean_expansion(c, gp.train_x, gp.alpha, gp.thin_plate_radius, hessian=True)
    f = Ks @ gp.alpha
    assert torch.allclose(f2, f, atol=1e-10 * float(f.abs().max()))
    assert torch.allclose(G2, G, atol=1e-10 * float(G.abs().max()))
    assert torch.allclose(H2, H, atol=1e-10 * float(H.abs().max()))
    f3, G3, H3 = thin_plate_mean_expansion(c, gp.train_x, gp.alpha, gp.thin_plate_radius)
    assert H3 is None and torch.equal(f3, f2) and torch.equal(G3, G2)
    f4, G4, _ = thin_plate_mean_expansion(c, gp.train_x, gp.alpha, gp.thin_plate_radius, gradient=False)
    assert G4 is None and torch.equal(f4, f2)
    # the surface's mean-only and mean+gradient queries take it; with the variance, the kernel matrix path
    x = _query_points(gp, 30, 5)
    m_ref = gp.mean_and_variance(x)[0]
    assert torch.allclose(gp.mean(x), m_ref, atol=1e-10) and torch.allclose(gp.value_and_gradient(x)[0], m_ref, atol=1e-10)


def test_the_compiled_thin_plate_pass_equals_the_torch_expansion(sphere_obs):
    from graspmoduli.surfaces._thin_plate import BLOCK
    from graspmoduli.surfaces.gp import BlendedExpansion, thin_plate_mean, thin_plate_mean_expansion

    gp = GPImplicitSurface(sphere_obs, kernel="thin_plate")
    X, alpha, R = gp.train_x, gp.alpha, gp.thin_plate_radius
    # more points than a block (its edge crossed), training points among them (r = 0: the Hessian's floor)
    c = torch.cat([gp.frame.to_model(_query_points(gp, BLOCK + 37, 6)), X[:5]])
    f, G, H = thin_plate_mean(c, X, alpha, R, hessian=True)
    f0, G0, H0 = thin_plate_mean_expansion(c, X, alpha, R, hessian=True)
    for a, b in ((f, f0), (G, G0), (H[:-5], H0[:-5])):
        assert torch.allclose(a, b, rtol=0, atol=1e-12 * float(b.abs().max()))
    # at a training point the reference's Hessian weight 6α/r (r at its 1e-6 floor) multiplies the moment form's
    # cancellation (~1e-9); the compiled pass has δ = 0 there exactly
    assert torch.allclose(H[-5:], H0[-5:], rtol=0, atol=1e-8 * float(H0.abs().max()))
    assert not torch.equal(f, f0)  # another order of the same sums: it is the compiled pass that ran
    f1, G1, H1 = thin_plate_mean(c, X, alpha, R)
    assert H1 is None and torch.equal(f1, f) and torch.equal(G1, G)
    f2, G2, _ = thin_plate_mean(c, X, alpha, R, gradient=False)
    assert G2 is None and torch.equal(f2, f)
    # each point's sums run over the training points in order: any split of the points gives the same bits
    parts = [thin_plate_mean(c[i : i + 50], X, alpha, R, hessian=True) for i in range(0, c.shape[0], 50)]
    for k, ref in enumerate((f, G, H)):
        assert torch.equal(torch.cat([p[k] for p in parts]), ref)
    cT = c.T.contiguous().T  # a non-contiguous view is read as it is
    assert not cT.is_contiguous() and torch.equal(thin_plate_mean(cT, X, alpha, R)[0], f)
    c32, X32, a32 = c.float(), X.float(), alpha.float()  # float32 takes the torch expansion
    assert torch.equal(thin_plate_mean(c32, X32, a32, R)[0], thin_plate_mean_expansion(c32, X32, a32, R)[0])
    # the surface's queries and a blended path are the compiled pass's, to rounding of the reference
    x = _query_points(gp, 30, 5)
    xm = gp.frame.to_model(x)
    assert torch.equal(gp.mean(x), thin_plate_mean(xm, X, alpha, R, gradient=False)[0] + gp.prior_mean)
    s = gp.frame.scale
    p = gp.predict(x, gradient=True, hessian=True)
    ref = thin_plate_mean_expansion(xm, X, alpha, R, hessian=True)
    for got, want, unit in ((p["mean"], ref[0] + gp.prior_mean, 1.0), (p["gradient"], ref[1], s),
                            (p["hessian"], ref[2], s * s)):
        assert torch.allclose(got, want * unit, rtol=0, atol=1e-12 * float(want.abs().max()) * unit)
    fb, gb, Hb = BlendedExpansion([gp, gp], [0.25, 0.75])(x)
    ref = thin_plate_mean_expansion(xm, torch.cat([X, X]), torch.cat([0.25 * alpha, 0.75 * alpha]), R, hessian=True)
    for got, want, unit in ((fb, ref[0] + gp.prior_mean, 1.0), (gb, ref[1], s), (Hb, ref[2], s * s)):
        assert torch.allclose(got, want * unit, rtol=0, atol=1e-12 * float(want.abs().max()) * unit)


def test_the_compiled_thin_plate_pass_at_its_edges(sphere_obs):
    from graspmoduli.surfaces import _thin_plate
    from graspmoduli.surfaces._thin_plate import BLOCK
    from graspmoduli.surfaces.gp import _R_FLOOR, thin_plate_mean, thin_plate_mean_expansion

    gp = GPImplicitSurface(sphere_obs, kernel="thin_plate")
    X, alpha, R = gp.train_x, gp.alpha, gp.thin_plate_radius
    # no points; exactly one block
    f, G, H = thin_plate_mean(X[:0], X, alpha, R, hessian=True)
    assert f.shape == (0,) and G.shape == (0, 3) and H.shape == (0, 3, 3)
    c = gp.frame.to_model(_query_points(gp, BLOCK, 8))
    for a, b in zip(thin_plate_mean(c, X, alpha, R), thin_plate_mean_expansion(c, X, alpha, R)):
        assert b is None or torch.allclose(a, b, rtol=0, atol=1e-12 * float(b.abs().max()))
    # a point closer to a training point than the Hessian's floor: its weight 6α/r is taken at the floor
    near = X[:1] + torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64) * _R_FLOOR
    H_near = thin_plate_mean(near, X, alpha, R, hessian=True)[2]
    d = near[0] - X
    r = d.norm(dim=-1)
    want = (6 * alpha * (r - R)).sum() * torch.eye(3, dtype=torch.float64) + torch.einsum(
        "j,ji,jk->ik", 6 * alpha / r.clamp_min(_R_FLOOR), d, d)
    assert torch.allclose(H_near[0], want, rtol=0, atol=1e-12 * float(want.abs().max()))
    # the Hessian without the gradient, and a non-contiguous training set, give the same numbers
    f1, G1, H1 = thin_plate_mean(c[:7], X, alpha, R, hessian=True, gradient=False)
    f2, G2, H2 = thin_plate_mean(c[:7], X.T.contiguous().T, alpha, R, hessian=True)
    assert G1 is None and torch.equal(f1, f2) and torch.equal(H1, H2)
    # inputs that need a graph take the torch expansion, which keeps it
    cg = c[:5].clone().requires_grad_(True)
    calls = []
    real = _thin_plate.thin_plate_value_gradient
    try:
        _thin_plate.thin_plate_value_gradient = lambda *a: calls.append(1) or real(*a)
        fg = thin_plate_mean(cg, X, alpha, R)[0]
        assert fg.requires_grad and not calls
        with torch.no_grad():
            thin_plate_mean(cg, X, alpha, R)
        assert calls == [1]
    finally:
        _thin_plate.thin_plate_value_gradient = real
