import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration import (
    MaxVarianceStrategy,
    RandomStrategy,
    TouchExplorer,
    candidate_directions,
    make_strategy,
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


def test_proxy_error_tracks_the_chamfer_distance():
    ex = TouchExplorer(make_object("box"), seed=0)
    proxies, chamfers = [ex.proxy_error()], [ex.chamfer()]
    for _ in range(6):
        ex.touch(int(np.argmax(ex.candidates().variance)))
        proxies.append(ex.proxy_error())
        chamfers.append(ex.chamfer())
    assert np.corrcoef(proxies, chamfers)[0, 1] > 0.7


def test_strategies():
    class FakeEnv:
        n_directions = 48

        def __init__(self, ex):
            self.explorer = ex
            self.unwrapped = self

    ex = TouchExplorer(make_object("sphere"), seed=0)
    env = FakeEnv(ex)
    mv = MaxVarianceStrategy()
    assert mv.choose(env, None) == int(np.argmax(ex.candidates().variance))
    r1, r2 = RandomStrategy(0), RandomStrategy(0)
    r1.reset(4)
    r2.reset(4)
    assert [r1.choose(env, None) for _ in range(5)] == [r2.choose(env, None) for _ in range(5)]
    assert make_strategy("random").name == "random" and make_strategy("max_variance").name == "max_variance"
    with pytest.raises(InvalidArgumentError, match="strategy must be"):
        make_strategy("greedy")
    with pytest.raises(InvalidArgumentError, match="not found"):
        make_strategy("missing_policy.zip")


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


def test_the_shipped_policy_loads_by_name_and_acts():
    from graspmoduli.envs import HapticExplorationEnv

    strat = make_strategy("touch_ppo")
    env = HapticExplorationEnv(object_set="heldout", touches=2)
    obs, _ = env.reset(seed=0)
    a = strat.choose(env, obs)
    assert 0 <= a < 48
    with pytest.raises(InvalidArgumentError, match="observations of shape"):
        strat.choose(HapticExplorationEnv(touches=2, n_directions=24), obs)
