import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration import (
    MaxVarianceStrategy,
    RandomStrategy,
    TouchExplorer,
    candidate_directions,
    load_object_set,
    make_strategy,
    observation_size,
    start_episode,
)
from graspmoduli.objects import make_object


@pytest.fixture(scope="module")
def explorer():
    return TouchExplorer(make_object("box"), seed=2)


def test_candidate_directions_cover_the_cap_evenly():
    u = candidate_directions(48)
    assert np.allclose(np.linalg.norm(u, axis=1), 1.0)
    assert u[:, 2].min() >= np.sin(np.radians(-10.0)) - 1e-12
    nn = np.sort(np.linalg.norm(u[:, None] - u[None], axis=-1), axis=1)[:, 1]
    assert nn.max() / nn.min() < 2.0  # no two directions bunch up
    with pytest.raises(InvalidArgumentError):
        candidate_directions(0)


def _bisect(gp, c, u, s_out, s_in, iters=60):
    """Naive reference: bisection on the mean along one ray, between an outside and an inside point."""
    for _ in range(iters):
        mid = 0.5 * (s_out + s_in)
        if float(gp.mean(torch.from_numpy(c + mid * u)[None])[0]) > 0:
            s_out = mid
        else:
            s_in = mid
    return 0.5 * (s_out + s_in)


def test_candidates_lie_on_the_zero_level_set_and_equal_bisection(explorer):
    c = explorer.candidates()
    assert c.hit.all()
    assert np.allclose(np.linalg.norm(c.normals, axis=1), 1.0)
    ds = np.diff(explorer._s)[0]
    for k in range(0, 48, 6):
        u = explorer.directions[k]
        s_ref = _bisect(explorer.gp, explorer.center, u, c.radius[k] - ds, c.radius[k] + ds)
        assert abs(s_ref - c.radius[k]) < 1e-3, k  # linear interpolation between samples 2-4 mm apart
    m = explorer.gp.mean(torch.from_numpy(c.points)).numpy()
    g = np.linalg.norm(explorer.gp.gradient(torch.from_numpy(c.points)).numpy(), axis=1)
    assert np.abs(m / g).max() < 1e-3  # within 1 mm of the zero level (first order)


def test_touch_adds_data_and_lowers_variance_there():
    ex = TouchExplorer(make_object("cylinder"), seed=1)
    k = int(np.argmax(ex.candidates().variance))
    n0 = ex.gp.n_data
    e0 = ex.proxy_error()
    r = ex.touch(k)
    assert r["hit"] and r["added"] == 1 and ex.gp.n_data == n0 + 1
    p = torch.from_numpy(r["contacts"])
    assert float(ex.gp.variance(p)[0]) < 0.5 * float(ex.candidates().variance.max())
    assert abs(float(ex.gp.mean(p)[0])) < 0.2  # the GP now passes near the contact (noise 0.1)
    for _ in range(4):
        ex.touch(int(np.argmax(ex.candidates().variance)))
    assert ex.proxy_error() < e0 and ex.touched[0] == k
    with pytest.raises(InvalidArgumentError, match="candidate index"):
        ex.touch(48)
    with pytest.raises(InvalidArgumentError, match="sensor"):
        TouchExplorer(make_object("box"), sensor="laser")


@pytest.mark.slow
def test_proxy_error_tracks_the_chamfer_distance():
    ex = TouchExplorer(make_object("box"), seed=0)
    proxies, chamfers = [ex.proxy_error()], [ex.chamfer()]
    for _ in range(6):
        ex.touch(int(np.argmax(ex.candidates().variance)))
        proxies.append(ex.proxy_error())
        chamfers.append(ex.chamfer())
    assert np.corrcoef(proxies, chamfers)[0, 1] > 0.7


def test_strategies():
    ex = TouchExplorer(make_object("sphere"), seed=0)
    mv = MaxVarianceStrategy()
    assert mv.choose(ex) == int(np.argmax(ex.candidates().variance))
    r1, r2 = RandomStrategy(0), RandomStrategy(0)
    r1.reset(4)
    r2.reset(4)
    picks = [r1.choose(ex) for _ in range(5)]
    assert picks == [r2.choose(ex, None) for _ in range(5)]
    small = TouchExplorer(make_object("sphere"), seed=0, n_directions=3)
    assert {RandomStrategy(1).choose(small) for _ in range(20)} <= {0, 1, 2}  # the explorer's D, not 48
    assert make_strategy("random").name == "random" and make_strategy("max_variance").name == "max_variance"
    with pytest.raises(InvalidArgumentError, match="strategy must be"):
        make_strategy("greedy")
    with pytest.raises(InvalidArgumentError, match="not found"):
        make_strategy("missing_policy.zip")


@pytest.mark.slow
def test_lookahead_equals_touching_each_candidate():
    """Naive-vs-fast: the batched look-ahead equals copying the explorer and touching for real."""
    import copy

    ex = TouchExplorer(make_object("sphere"), seed=3)
    la = ex.lookahead_errors()
    for k in (0, 11, 30):
        e2 = copy.deepcopy(ex)
        e2.touch(k)
        assert abs(e2.proxy_error() - la[k]) < 1e-12
    assert make_strategy("oracle").name == "oracle"
    # with the SDH sensor: one simulated finger closing per candidate, equal to touching for real
    sdh = TouchExplorer(make_object("sphere"), seed=3, sensor="sdh", n_directions=12)
    la = sdh.lookahead_errors()
    assert la.shape == (12,) and np.isfinite(la).all()
    moved = 0
    for k in range(12):
        e2 = copy.deepcopy(sdh)
        hit = e2.touch(k)["added"] > 0
        assert abs(e2.proxy_error() - la[k]) < 1e-12
        moved += hit
    assert moved > 0


def test_observation_vector():
    ex = TouchExplorer(make_object("box"), seed=2, touches=4, n_directions=12)
    obs = ex.observation_vector()
    assert obs.dtype == np.float32 and obs.shape == (observation_size(12),) == (50,)
    c = ex.candidates()
    per = obs[:48].reshape(12, 4)
    assert np.allclose(per[:, 0], c.radius / ex.ray_length, atol=1e-6)
    assert np.allclose(per[:, 2], np.einsum("ij,ij->i", c.normals, ex.directions), atol=1e-6)
    assert (per[:, 3] == 0).all() and obs[48] == 1.0 and obs[49] == 0.0  # no touch yet: nothing near, all left
    ex.touch(int(np.argmax(c.variance)))
    obs = ex.observation_vector()
    assert obs[48] == 0.75 and obs[49] == 0.0  # 3 of 4 touches left, no miss
    c, (h,) = ex.candidates(), ex.haptic  # one contact (probe)
    near = [np.exp(-np.linalg.norm(p - h) / 0.01) for p in c.points]  # proximity to the nearest contact
    assert np.allclose(obs[3:48:4], near, atol=1e-6) and max(near) > 0.1
    assert np.abs(obs).max() <= 5.0
    with pytest.raises(InvalidArgumentError, match="touches"):
        TouchExplorer(make_object("box"), touches=0)


def test_start_episode_draws_from_the_set_with_the_generator():
    objects = load_object_set("heldout")
    a = start_episode(objects, np.random.default_rng(5), touches=3)
    b = start_episode(objects, np.random.default_rng(5), touches=3)
    assert a.obj.name == b.obj.name and np.array_equal(a.obj.mesh.vertices, b.obj.mesh.vertices)
    assert np.array_equal(a.observation_vector(), b.observation_vector()) and a.touches == 3
    # a given object: used as it is, with the episode seed the draw would have given
    box = make_object("box")
    c = start_episode(objects, np.random.default_rng(5), obj=box)
    ref = TouchExplorer(box, seed=int(_after_draw(objects, 5).integers(2**31 - 1)))
    assert c.obj is box and np.array_equal(c.observation.visual.numpy(), ref.observation.visual.numpy())


def _after_draw(objects, seed):
    rng = np.random.default_rng(seed)
    objects.sample(rng)
    return rng


def test_the_shipped_policy_loads_by_name_and_acts():
    strat = make_strategy("touch_ppo")
    ex = start_episode(load_object_set("heldout"), np.random.default_rng(0), touches=2)
    a = strat.choose(ex)
    assert 0 <= a < 48 and a == strat.choose(ex, ex.observation_vector())
    with pytest.raises(InvalidArgumentError, match=r"observations of shape \(194,\); the explorer gives \(98,\)"):
        strat.choose(TouchExplorer(make_object("box"), n_directions=24))
    with pytest.raises(InvalidArgumentError, match="received obs of shape"):
        strat.choose(ex, ex.observation_vector()[:-1])


def test_grasp_variance_gain_is_the_variance_a_touch_removes():
    """Naive-vs-fast: the rule's closed-form gain cov(x, p)² / (v(p) + σ²) at the grasp's points equals the drop of
    the posterior variance there after adding candidate p to a copy of the GP."""
    import copy

    from graspmoduli.exploration import GraspVarianceStrategy

    ex = TouchExplorer(make_object("box"), seed=1, n_directions=12)
    c = ex.candidates()
    targets = c.points[[0, 5]] + 0.01 * c.normals[[0, 5]]
    ex.aim(targets[:1], targets[1:])  # a contact (weight 1) and a collision sample near the surface (weight 0.1)
    k = GraspVarianceStrategy().choose(ex)
    x = torch.from_numpy(targets)
    v0 = ex.gp.variance(x).numpy()
    drops = []
    for j in range(len(c.points)):
        gp = copy.deepcopy(ex.gp)
        gp.add_observations(torch.from_numpy(c.points[j : j + 1]))
        drops.append(float((np.array([1.0, 0.1]) * (v0 - gp.variance(x).numpy())).sum()))
    assert k == int(np.argmax(drops))
    ex.touch(k)
    assert GraspVarianceStrategy().choose(ex) != k  # a touch already made is not repeated
    assert make_strategy("grasp_variance").name == "grasp_variance"
    with pytest.raises(InvalidArgumentError, match="targets"):
        GraspVarianceStrategy().choose(TouchExplorer(make_object("box"), seed=1, n_directions=4))
    with pytest.raises(InvalidArgumentError, match="target_truth"):
        make_strategy("grasp_oracle").choose(ex)


def test_grasp_oracle_picks_the_touch_that_fixes_the_estimate_at_the_grasp():
    import copy

    import trimesh

    ex = TouchExplorer(make_object("box"), seed=1, n_directions=12)
    truth = trimesh.proximity.closest_point(ex.obj.mesh, ex.candidates().points[[2, 7]])[0]
    ex.aim(truth, truth=truth)
    k = make_strategy("grasp_oracle").choose(ex)

    def err(e):
        f, g = e.gp.value_and_gradient(torch.from_numpy(truth))
        return float((f.abs() / g.norm(dim=-1)).mean())

    errs = []
    for j in range(ex.n_directions):
        e2 = copy.deepcopy(ex)
        e2.touch(j)
        errs.append(err(e2))
    assert errs[k] == pytest.approx(min(errs), abs=1e-12)


def test_aim_and_the_grasp_tasks_observation():
    """``aim`` sets the grasp's points; the grasp task's observation is the shape task's 4 features per candidate
    followed by the normalised variance gain (−1 once touched) and the nearness to the grasp's nearest contact."""
    ex = TouchExplorer(make_object("box"), seed=1, n_directions=12, touches=3)
    with pytest.raises(InvalidArgumentError, match="targets"):
        ex.observation_vector("grasp")
    with pytest.raises(InvalidArgumentError, match="task"):
        ex.observation_vector("grip")
    c = ex.candidates()
    contacts = c.points[[1, 6]] + 0.002 * c.normals[[1, 6]]
    near = c.points[[3]] + 0.005 * c.normals[[3]]
    ex.aim(contacts, near)
    assert np.array_equal(ex.target_weights, [1.0, 1.0, 0.1]) and ex.target_truth is None
    with pytest.raises(InvalidArgumentError, match="target_truth"):
        ex.grasp_error()
    obs = ex.observation_vector("grasp")
    assert obs.shape == (observation_size(12, "grasp"),) == (6 * 12 + 2,)
    per = obs[:-2].reshape(12, 6)
    assert np.array_equal(per[:, :4].ravel(), ex.observation_vector()[:-2])
    gain = ex.grasp_gain()
    assert per[:, 4] == pytest.approx((gain / gain.max()).astype(np.float32), abs=1e-6) and per[:, 4].max() == 1.0
    d = np.linalg.norm(c.points[:, None] - contacts[None], axis=-1).min(axis=1)
    assert per[:, 5] == pytest.approx(np.exp(-d / 0.02).astype(np.float32), abs=1e-6)
    k = int(np.argmax(gain))
    ex.touch(k)
    assert ex.observation_vector("grasp")[:-2].reshape(12, 6)[k, 4] == -1.0  # touched already
    with pytest.raises(InvalidArgumentError, match="contact"):
        ex.aim(np.zeros((0, 3)))
    with pytest.raises(InvalidArgumentError, match="one real surface point per contact"):
        ex.aim(contacts, truth=contacts[:1])


def test_grasp_error_is_the_first_order_distance_at_the_true_points():
    """Closed form: on a GP fitted to a sphere, the grasp error at points on the true sphere is mean |m| / |∇m|;
    points moved 1 cm out along the normal read about 1 cm more."""
    ex = TouchExplorer(make_object("sphere"), seed=2, n_directions=8)
    c = ex.candidates()
    truth = c.points[:3]
    ex.aim(truth, truth=truth)
    f, g = ex.gp.value_and_gradient(torch.from_numpy(truth))
    assert ex.grasp_error() == pytest.approx(float((f.abs() / g.norm(dim=-1)).mean()), rel=1e-12)
    assert ex.grasp_error() < 1e-3  # the candidate points are on the estimate's surface
    ex.aim(truth, truth=truth + 0.01 * c.normals[:3])
    assert ex.grasp_error() == pytest.approx(0.01, abs=0.002)
