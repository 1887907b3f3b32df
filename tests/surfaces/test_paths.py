import pytest
import torch

from graspmoduli.errors import FrameMismatchError, InvalidArgumentError
from graspmoduli.objects import ModelFrame
from graspmoduli.surfaces import GPImplicitSurface, ShapePath, extract_level_set, fit_shape_pair


@pytest.fixture(scope="module")
def path(sphere_obs, box_obs):
    return fit_shape_pair(sphere_obs, box_obs, kernel="thin_plate")


def _x(path, n=30):
    g = torch.Generator().manual_seed(0)
    lo, hi = (torch.from_numpy(b) for b in path.frame.bounds_world())
    return lo + (hi - lo) * (0.2 + 0.6 * torch.rand(n, 3, generator=g, dtype=torch.float64))


def test_endpoints_reproduce_the_two_shapes(path):
    x = _x(path)
    assert torch.equal(path.value(x, 0.0), path.start.value(x))
    assert torch.equal(path.value(x, 1.0), path.end.value(x))
    ls0 = extract_level_set(path.at(0.0), resolution=33)
    ls_start = extract_level_set(path.start, resolution=33)
    assert ls0.mesh.vertices.shape == ls_start.mesh.vertices.shape
    assert abs(ls0.mesh.volume - ls_start.mesh.volume) < 1e-12


def test_value_gradient_and_variance_along_the_path(path):
    x = _x(path, 10)
    t = 0.3
    v, g = path.value_and_gradient(x, t)
    assert torch.allclose(v, 0.7 * path.start.value(x) + 0.3 * path.end.value(x), atol=1e-12)
    assert torch.allclose(g, path.gradient(x, t), atol=1e-12)
    eps = 1e-6
    fd = torch.stack([(path.value(x + eps * e, t) - path.value(x - eps * e, t)) / (2 * eps)
                      for e in torch.eye(3, dtype=torch.float64)], -1)
    assert torch.allclose(g, fd, rtol=1e-5, atol=1e-5 * float(fd.abs().max()))
    var = path.variance(x, t)
    assert torch.allclose(var, 0.49 * path.start.variance(x) + 0.09 * path.end.variance(x), atol=1e-14)
    assert torch.allclose(path.dvalue_dt(x), path.end.value(x) - path.start.value(x))
    # value is linear in t
    assert torch.allclose(path.value(x, 0.5), 0.5 * (path.value(x, 0.0) + path.value(x, 1.0)), atol=1e-12)


def test_the_ends_are_the_mixed_formula_exactly(path, monkeypatch):
    """At t = 0 and t = 1 only the end in use is evaluated (the other is not called), with the same numbers as the
    mix with a zero weight."""
    x = _x(path, 10)
    names = ("value", "gradient", "variance", "variance_gradient")
    for t in (0.0, 1.0):
        mix = {"value": (1 - t) * path.start.value(x) + t * path.end.value(x),
               "gradient": (1 - t) * path.start.gradient(x) + t * path.end.gradient(x),
               "variance": (1 - t) ** 2 * path.start.variance(x) + t**2 * path.end.variance(x),
               "variance_gradient": (1 - t) ** 2 * path.start.variance_gradient(x)
               + t**2 * path.end.variance_gradient(x)}
        unused = path.end if t == 0.0 else path.start
        with monkeypatch.context() as m:
            for name in names:
                m.setattr(unused, name, lambda *a, _n=name, **k: pytest.fail(f"{_n} of the unused end was evaluated"))
            for name in names:
                assert torch.equal(getattr(path, name)(x, t), mix[name]), (name, t)


def test_hessian_along_the_path(path):
    from graspmoduli.surfaces import EllipsoidSurface, value_gradient_hessian

    x = _x(path, 10)
    t = 0.3
    f, g, H = path.value_gradient_hessian(x, t)
    v, gg = path.value_and_gradient(x, t)
    assert torch.allclose(f, v, atol=1e-12) and torch.allclose(g, gg, atol=1e-12)
    H1, H2 = path.start.value_gradient_hessian(x)[2], path.end.value_gradient_hessian(x)[2]
    assert torch.allclose(H, 0.7 * H1 + 0.3 * H2, atol=1e-12)
    assert torch.equal(path.at(t).value_gradient_hessian(x)[2], H)
    # the generic helper: a surface's own Hessian, else central differences of its gradient
    e = EllipsoidSurface(center=(0.0, 0.0, 0.0), axes=(0.03, 0.05, 0.07))
    pts = 0.05 * torch.randn(8, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))

    class GradientOnly:
        frame = e.frame
        value, gradient = e.value, e.gradient

    He = value_gradient_hessian(e, pts)[2]
    Hfd = value_gradient_hessian(GradientOnly(), pts)[2]
    auto = torch.stack([torch.autograd.functional.hessian(lambda p: e.value(p), p) for p in pts])
    assert torch.allclose(He, auto, atol=1e-10) and torch.allclose(Hfd, auto, atol=1e-5 * float(auto.abs().max()))


def test_a_path_to_an_updated_copy_shares_its_training_points(path):
    """A verify round's path: the estimate and its copy updated by add_observations. The blend counts each shared
    training point once, with both weighted α summed — the same function as the two ends' sum (and the
    unshared pair's concatenation) to rounding, with the updated copy's points alone."""
    import copy

    from graspmoduli.surfaces.gp import BlendedExpansion, _shared_expansion, thin_plate_mean_expansion

    gp = path.start
    new = copy.deepcopy(gp)
    new.add_observations(_x(path, 36)[30:])  # six points the estimate did not have (observed at level 0)
    alphas = (gp.alpha.clone(), new.alpha.clone())
    assert torch.equal(new.train_x[: gp.train_x.shape[0]], gp.train_x)
    x = _x(path, 20)
    for a, b, w in ((gp, new, (0.3, 0.7)), (new, gp, (0.6, 0.4))):
        blend = BlendedExpansion([a, b], list(w))
        assert blend.X.shape[0] == new.train_x.shape[0]  # each shared point once
        got = blend(x)
        ref = [w[0] * u + w[1] * v for u, v in zip(a.value_gradient_hessian(x), b.value_gradient_hessian(x))]
        for g_, r_ in zip(got, ref):
            assert torch.allclose(g_, r_, rtol=0, atol=1e-11 * float(r_.abs().max()))
        Xc, ac = _shared_expansion([a, b], list(w))
        cat = thin_plate_mean_expansion(gp.frame.to_model(x), torch.cat([a.train_x, b.train_x]),
                                        torch.cat([w[0] * a.alpha, w[1] * b.alpha]), gp.thin_plate_radius)
        one = thin_plate_mean_expansion(gp.frame.to_model(x), Xc, ac, gp.thin_plate_radius)
        assert torch.allclose(one[0], cat[0], rtol=0, atol=1e-11 * float(cat[0].abs().max()))
    assert torch.equal(gp.alpha, alphas[0]) and torch.equal(new.alpha, alphas[1])  # the surfaces' own α untouched
    # two surfaces fitted to different data share nothing: their points are concatenated
    assert BlendedExpansion([path.start, path.end], [0.5, 0.5]).X.shape[0] == (path.start.train_x.shape[0]
                                                                              + path.end.train_x.shape[0])
    t = 0.4  # and the path's own evaluation takes the shared expansion
    p2 = ShapePath(gp, new)
    f, g = p2.value_and_gradient(x, t)
    assert p2._blend[1].X.shape[0] == new.train_x.shape[0]
    assert torch.allclose(f, 0.6 * gp.value(x) + 0.4 * new.value(x), rtol=0, atol=1e-11)


def test_one_expansion_blend_equals_the_two_surfaces(path, sphere_obs, box_obs):
    from graspmoduli.surfaces.gp import blend_value_gradient_hessian, can_blend

    assert can_blend([path.start, path.end])
    x = _x(path, 12).reshape(3, 4, 3)
    f, g, H = blend_value_gradient_hessian([path.start, path.end], [0.7, 0.3], x)
    a, b = path.start.value_gradient_hessian(x), path.end.value_gradient_hessian(x)
    for blended, u, v in zip((f, g, H), a, b):
        ref = 0.7 * u + 0.3 * v
        assert blended.shape == ref.shape and torch.allclose(blended, ref, atol=1e-11 * float(ref.abs().max()))
    # different kernels (or frames) cannot share one expansion: the path falls back to one per end
    mixed = ShapePath(path.start, GPImplicitSurface(box_obs, kernel="matern32", frame=path.frame))
    assert not can_blend([mixed.start, mixed.end])
    v, gg = mixed.value_and_gradient(x, 0.4)
    assert torch.allclose(v, 0.6 * mixed.start.value(x) + 0.4 * mixed.end.value(x), atol=1e-12)
    a = GPImplicitSurface(sphere_obs, kernel="matern32", frame=path.frame)
    assert can_blend([a, mixed.end])
    a.kernel.lengthscale = 0.5  # a refitted hyperparameter: the profiles differ now
    assert not can_blend([a, mixed.end])


def test_the_two_objects_keep_their_world_placement(path, sphere_obs, box_obs):
    # each end's data lie on its own zero level: small |m| there
    assert float(path.value(sphere_obs.points, 0.0).abs().mean()) < 0.05
    assert float(path.value(box_obs.points, 1.0).abs().mean()) < 0.05


def test_frames_must_match(sphere_obs, box_obs):
    a = GPImplicitSurface(sphere_obs)
    b = GPImplicitSurface(box_obs)
    with pytest.raises(FrameMismatchError, match="shared frame"):
        ShapePath(a, b)


def test_t_outside_unit_interval(path):
    with pytest.raises(InvalidArgumentError):
        path.value(_x(path, 2), 1.5)
    with pytest.raises(InvalidArgumentError):
        path.at(-0.1)


def test_the_path_keeps_one_expansion_per_t_and_sees_changed_ends(sphere_obs, box_obs):
    frame = ModelFrame.fit(torch.cat([sphere_obs.points, box_obs.points]), side=3.0)
    a = GPImplicitSurface(sphere_obs, kernel="matern32", frame=frame)
    b = GPImplicitSurface(box_obs, kernel="matern32", frame=frame)
    path = ShapePath(a, b)
    x = _x(path, 10)

    def fresh(t):
        return (1 - t) * a.value(x) + t * b.value(x)

    v1, _ = path.value_and_gradient(x, 0.4)
    blend = path._blend[1]
    path.value_and_gradient(x, 0.4)
    assert path._blend[1] is blend  # reused at the same t
    assert torch.allclose(v1, fresh(0.4), atol=1e-12)
    b.add_observations(box_obs.points[:3] + 0.01)  # α replaced: rebuilt
    v2, _ = path.value_and_gradient(x, 0.4)
    assert path._blend[1] is not blend and torch.allclose(v2, fresh(0.4), atol=1e-12)
    a.kernel.lengthscale = 0.7
    b.kernel.lengthscale = 0.7  # a hyperparameter set by hand: the kernel's state changed, rebuilt
    v3, _ = path.value_and_gradient(x, 0.4)
    assert torch.allclose(v3, fresh(0.4), atol=1e-12) and not torch.allclose(v3, v2)
    path.value_and_gradient(x, 0.5)
    assert path._blend[0] == 0.5
