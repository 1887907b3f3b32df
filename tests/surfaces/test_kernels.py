import math

import pytest
import torch
from gpytorch.kernels import MaternKernel, RBFKernel, ScaleKernel

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.surfaces import ThinPlateKernel, dprofile_over_r, matern32_kernel
from graspmoduli.surfaces.kernels import d2profile_weight

L = 3.0
R = math.sqrt(3.0) * L


def _pts(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 3, generator=g, dtype=torch.float64) - 0.5) * L  # inside the cube


def test_thin_plate_closed_form():
    k = ThinPlateKernel(R=R)
    x1, x2 = _pts(7, 1), _pts(5, 2)
    r = torch.cdist(x1, x2)
    ref = 2 * r**3 - 3 * R * r**2 + R**3
    assert torch.allclose(k(x1, x2).to_dense(), ref, atol=1e-10, rtol=0)
    assert float(k(x1[:1], x1[:1]).to_dense()) == pytest.approx(R**3)
    # k(R) = 0: two opposite cube corners
    c = torch.tensor([[-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]], dtype=torch.float64)
    assert float(k(c[:1], c[1:]).to_dense()) == pytest.approx(0.0, abs=1e-9)
    assert torch.allclose(k(x1, x1, diag=True), torch.full((7,), R**3, dtype=torch.float64))


def test_matern32_closed_form():
    k = matern32_kernel(1.0)
    x1, x2 = _pts(6, 3), _pts(4, 4)
    r = torch.cdist(x1, x2)
    ref = (1 + math.sqrt(3) * r) * torch.exp(-math.sqrt(3) * r)
    assert torch.allclose(k(x1, x2).to_dense(), ref, atol=1e-12)


def _ball(n, radius, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, 3, generator=g, dtype=torch.float64)
    d = d / d.norm(dim=1, keepdim=True)
    return d * radius * torch.rand(n, 1, generator=g, dtype=torch.float64) ** (1 / 3)


@pytest.mark.parametrize("kernel", [ThinPlateKernel(R=R), matern32_kernel(1.0)], ids=["thin_plate", "matern32"])
def test_positive_definite_where_the_gp_lives(kernel):
    # data and anchors lie in the ball of radius 0.97 L/2 (GPImplicitSurface's defaults)
    from graspmoduli.surfaces import fibonacci_sphere

    x = torch.cat([_ball(600, 0.97 * L / 2, 5), fibonacci_sphere(15, 0.97 * L / 2)])
    K = kernel(x, x).to_dense().detach()
    ev = torch.linalg.eigvalsh(K)
    assert float(ev.min()) > -1e-7 * float(ev.max())
    assert int(torch.linalg.cholesky_ex(K + 0.1 * torch.eye(len(x), dtype=K.dtype)).info) == 0


def test_thin_plate_is_indefinite_at_the_cube_corners():
    # a documented limitation: in 3-D the thin plate is not strictly PD on the whole cube
    x = torch.cat([_pts(300, 5), torch.tensor([[a, b, c] for a in (-1.5, 1.5) for b in (-1.5, 1.5)
                                                for c in (-1.5, 1.5)], dtype=torch.float64)])
    ev = torch.linalg.eigvalsh(ThinPlateKernel(R=R)(x, x).to_dense())
    assert float(ev.min()) < 0
    assert float(ev.min()) > -1e-5 * float(ev.max())  # but only slightly


def _rbf():
    k = RBFKernel()
    k.lengthscale = 0.7
    return k.double()


def _scaled_matern52():
    base = MaternKernel(nu=2.5)
    base.lengthscale = 0.8
    k = ScaleKernel(base)
    k.outputscale = 2.5
    return k.double()


@pytest.mark.parametrize("make", [lambda: ThinPlateKernel(R=R), lambda: matern32_kernel(0.6), _rbf, _scaled_matern52],
                         ids=["thin_plate", "matern32", "rbf", "scaled_matern52"])
def test_radial_derivative_matches_autograd(make):
    k = make()
    f = dprofile_over_r(k)
    assert f is not None
    x = _pts(5, 6).requires_grad_(True)
    y = _pts(4, 7)
    K = k(x, y).to_dense()
    w = torch.rand(4, dtype=torch.float64)
    (g_auto,) = torch.autograd.grad((K @ w).sum(), x)
    with torch.no_grad():
        D = f(torch.cdist(x, y))
        g = x * (D @ w).unsqueeze(-1) - D @ (w.unsqueeze(-1) * y)
    assert torch.allclose(g, g_auto, atol=1e-10)


@pytest.mark.parametrize("make", [lambda: ThinPlateKernel(R=R), lambda: matern32_kernel(0.6), _rbf, _scaled_matern52],
                         ids=["thin_plate", "matern32", "rbf", "scaled_matern52"])
def test_radial_hessian_matches_autograd(make):
    # ∇²(Σ_j w_j k(|x - y_j|)) = Σ_j w_j [(k'/r) I + w(r) δ δᵀ], δ = x - y_j
    k = make()
    dk, wk = dprofile_over_r(k), d2profile_weight(k)
    x, y = _pts(5, 6), _pts(4, 7)
    w = torch.rand(4, dtype=torch.float64)

    def grad(p):  # autograd gradient (gpytorch's distance has no double backward: differentiate it numerically)
        p = p.clone().requires_grad_(True)
        (g,) = torch.autograd.grad((k(p, y).to_dense() @ w).sum(), p)
        return g

    eps = 1e-5
    H_auto = torch.stack([(grad(x + eps * e) - grad(x - eps * e)) / (2 * eps) for e in torch.eye(3, dtype=x.dtype)], -1)
    with torch.no_grad():
        r = torch.cdist(x, y)
        delta = x[:, None] - y[None]
        H = torch.einsum("mn,mni,mnj->mij", wk(r) * w, delta, delta) + (dk(r) @ w)[:, None, None] * torch.eye(3)
    assert torch.allclose(H, H_auto, atol=1e-7 * float(H_auto.abs().max()))
    if isinstance(k, ThinPlateKernel):  # closed form: ∇²(2r³ - 3Rr²) = 6(r I + δδᵀ/r) - 6R I
        Htp = sum(w[j] * (6 * (r[:, j, None, None] * torch.eye(3) + delta[:, j, :, None] * delta[:, j, None, :]
                                / r[:, j, None, None]) - 6 * R * torch.eye(3)) for j in range(4))
        assert torch.allclose(H, Htp, atol=1e-12 * float(Htp.abs().max()))


def test_batched_equals_looped():
    k = ThinPlateKernel(R=R)
    xb = torch.stack([_pts(6, s) for s in range(3)])
    yb = torch.stack([_pts(4, 10 + s) for s in range(3)])
    batched = k(xb, yb).to_dense()
    for i in range(3):
        assert torch.allclose(batched[i], k(xb[i], yb[i]).to_dense(), atol=1e-12)


def test_float32_and_pickling(tmp_path):
    k = ThinPlateKernel(R=R)
    x = _pts(5).float()
    assert k(x, x).to_dense().dtype == torch.float32
    torch.save(k.state_dict(), tmp_path / "k.pt")
    k2 = ThinPlateKernel(R=1.0)
    k2.load_state_dict(torch.load(tmp_path / "k.pt"))
    assert float(k2.R) == pytest.approx(R)


def test_invalid_R():
    with pytest.raises(InvalidArgumentError):
        ThinPlateKernel(R=-1.0)


def test_profiles_follow_a_changed_output_scale():
    from graspmoduli.surfaces.kernels import radial_profile

    k = ScaleKernel(ThinPlateKernel(R=R)).double()
    f, g = radial_profile(k), dprofile_over_r(k)
    r = torch.tensor([0.5, 1.0], dtype=torch.float64)
    with torch.no_grad():
        k.outputscale = 2.0
        x = torch.tensor([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]], dtype=torch.float64)
        assert torch.allclose(f(r), k(x[:1], x[1:]).to_dense()[0], atol=1e-12)
        assert torch.allclose(g(r), 2.0 * ThinPlateKernel(R=R).dprofile_over_r(r), atol=1e-12)


def test_thin_plate_dtype_follows_R():
    # gpytorch's Kernel.dtype looks at parameters only; this kernel has none, so it must report R's dtype
    # (LOVE's Lanczos vectors and other gpytorch caches are made in kernel.dtype)
    k = ThinPlateKernel()
    assert k.dtype == torch.float64
    assert k.float().dtype == torch.float32
