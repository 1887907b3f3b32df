import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands import load_sdh
from graspmoduli.objects import ModelFrame
from graspmoduli.planning import (
    METHODS,
    HandGraspObjective,
    minimize,
    plan_grasp,
    transfer_hand,
)
from graspmoduli.surfaces import EllipsoidSurface, ShapePath, SphereSurface
from graspmoduli.surfaces.geometry import SurfaceDistance

DEFAULT_TEXELS = load_sdh().default_contact_texels

FRAME = ModelFrame(center=(0.0, 0.0, 0.05), scale=1.5 / 0.1)


@pytest.fixture(scope="module")
def sphere():
    return SphereSurface(center=(0.0, 0.0, 0.05), radius=0.04, frame=FRAME)


@pytest.fixture(scope="module")
def planned(sphere):
    x, obj, info = plan_grasp(sphere.value_and_gradient, FRAME.bounds_world(), chains=8, iters=40, seed=0,
                              grasp_types="three_finger")
    return x, obj, info


@pytest.mark.parametrize("axes", [(0.04, 0.04, 0.04), (0.03, 0.05, 0.07)])
def test_surface_distance_gradcheck(axes):
    # an ellipsoid's f is not a distance: |∇f| varies, so d = f/|∇f| needs the Hessian term
    s = EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=axes, frame=FRAME)
    x = torch.tensor([[0.05, 0.01, 0.06], [0.0, -0.03, 0.02], [0.01, 0.02, 0.13]], dtype=torch.float64,
                     requires_grad=True)

    def dn(x):
        f, g, H = s.value_gradient_hessian(x.detach())
        d, n = SurfaceDistance.apply(x, f, g, H)
        return d, n

    assert torch.autograd.gradcheck(dn, (x,), eps=1e-7, atol=1e-6)
    d, n = dn(x)
    f, g = s.value_and_gradient(x.detach())
    assert torch.allclose(d, f / torch.linalg.norm(g, dim=-1))
    assert torch.allclose(n, g / torch.linalg.norm(g, dim=-1, keepdim=True))


def test_objective_gradient_is_exact_on_a_gp_surface():
    """∂E/∂x by autograd = central differences of E, on a GP surface far from the optimum (contacts
    centimetres off, parts of the hand inside): the regime where a first-order gradient misled L-BFGS."""
    from graspmoduli.objects import make_object
    from graspmoduli.planning import objective_on
    from graspmoduli.sensing.observation import observe
    from graspmoduli.surfaces import GPImplicitSurface

    gp = GPImplicitSurface(observe(make_object("cylinder").mesh, touches=2, seed=1))
    hand = load_sdh()
    obj = objective_on(hand, gp, gp.frame.bounds_world(), DEFAULT_TEXELS)
    x = torch.tensor([[0.2015, 0.0091, 0.0614, 0.0653, 0.0690, -0.9955, -0.7304, 0.6830, -0.0009,
                       1.562, 0.679, 0.533, 0.708, 0.539, 0.681, 0.533]], dtype=torch.float64)
    xx = x.clone().requires_grad_(True)
    obj.terms(xx).energy.sum().backward()
    h, fd = 1e-6, []
    for i in range(16):
        e = torch.zeros_like(x)
        e[0, i] = h
        with torch.no_grad():
            fd.append(float(obj.terms(x + e).energy - obj.terms(x - e).energy) / (2 * h))
    fd = torch.tensor(fd, dtype=torch.float64)
    assert torch.allclose(xx.grad[0], fd, rtol=1e-4, atol=1e-3 * float(fd.abs().max()))

    # a batch whose elements penetrate at different samples (the graph holds only the penetrating ones): the
    # same energies with and without gradients, each element's gradient its own, and = central differences
    xb = torch.cat([x, x + torch.tensor([[-0.01, 0.0, -0.005] + [0.0] * 13], dtype=torch.float64)])
    with torch.no_grad():
        plain = obj.terms(xb)
    xg = xb.clone().requires_grad_(True)
    terms = obj.terms(xg)
    assert torch.allclose(terms.energy.detach(), plain.energy, rtol=1e-12) and torch.equal(terms.clearance, plain.clearance)
    inside = (plain.clearance < 0).sum(-1)
    assert int(inside.min()) > 0 and int(inside[0]) != int(inside[1])
    terms.energy.sum().backward()
    assert torch.allclose(xg.grad[:1], xx.grad, rtol=1e-10, atol=1e-10 * float(xx.grad.abs().max()))
    e = torch.zeros_like(xb)
    e[1, 0] = h
    with torch.no_grad():
        fd0 = float(obj.terms(xb + e).energy[1] - obj.terms(xb - e).energy[1]) / (2 * h)
    assert xg.grad[1, 0] == pytest.approx(fd0, rel=1e-4, abs=1e-3 * float(xg.grad[1].abs().max()))


def test_planner_finds_a_force_closed_grasp_on_a_sphere(planned):
    x, obj, info = planned
    terms = obj.terms(x)
    assert float(terms.contact_residual) < 0.002 and float(terms.penetration) < 0.002
    assert obj.quality(terms)[0] > 0
    from graspmoduli.hands import HandGrasp

    g = HandGrasp.from_state(load_sdh(), x, terms.contacts, terms.normals, obj.quality(terms))
    rec = g.to_json()
    assert len(rec["q"]) == 7 and len(rec["contacts"]) == 3 and rec["quality"] > 0


def test_optimizers_reduce_the_energy(sphere, planned):
    x, obj, _ = planned
    start = x.clone()
    start[:, :3] += torch.tensor([0.004, -0.003, 0.002], dtype=torch.float64)  # knock the palm off
    e0 = float(obj.terms(start).energy)
    for m in METHODS:
        xx, hist = minimize(obj, start, method=m, iters=8 if m == "lm" else 30)
        assert float(obj.terms(xx).energy) < e0, m
    with pytest.raises(InvalidArgumentError):
        minimize(obj, start, method="newton")


def test_transfer_sphere_to_ellipsoid_keeps_contact_and_closure(sphere, planned):
    x, _, _ = planned
    ell = EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME)
    path = ShapePath(sphere, ell)
    trace = transfer_hand(path, x, np.linspace(0, 1, 6))
    for st in trace:
        assert st.residual[0] < 0.002 and st.penetration[0] < 0.002
    assert trace[-1].quality[0] > 0
    again = transfer_hand(path, x, np.linspace(0, 1, 6))
    assert torch.equal(trace[-1].x, again[-1].x)  # deterministic
    with pytest.raises(InvalidArgumentError):
        transfer_hand(path, x, [0.5, 0.1])


def test_objective_terms_are_batched(sphere, planned):
    x, obj, _ = planned
    xb = x.repeat(3, 1)
    xb[1, 9:] += 0.05
    t = obj.terms(xb)
    assert t.energy.shape == (3,) and t.contacts.shape == (3, 3, 3)
    assert torch.allclose(t.energy[0], obj.terms(x).energy[0])
    assert isinstance(obj, HandGraspObjective) and set(DEFAULT_TEXELS) == {"F1", "F2", "F3"}


def _knocked(planned):
    x, obj, _ = planned
    start = x.clone()
    start[:, :3] += torch.tensor([0.004, -0.003, 0.002], dtype=torch.float64)
    return obj, start


def test_lbfgs_until_stops_early_and_never_firing_changes_nothing(planned):
    obj, start = _knocked(planned)
    calls = []

    def until(terms, rows):
        calls.append(float(terms.energy.detach().sum()))
        return terms.contact_residual < 0.002

    x_early, h_early = minimize(obj, start, method="lbfgs", iters=40, until=until)
    terms = obj.terms(x_early)
    assert float(terms.contact_residual) < 0.002  # stopped inside the region it was asked for
    x_full, h_full = minimize(obj, start, method="lbfgs", iters=40)
    assert len(h_early) < len(h_full)
    assert calls[-1] == pytest.approx(float(terms.energy))  # until saw the terms of the x returned
    assert calls[-1] == pytest.approx(h_early[-1])
    # an until that never holds changes nothing
    x_never, h_never = minimize(obj, start, method="lbfgs", iters=40, until=lambda t, rows: torch.zeros(len(rows), dtype=torch.bool))
    assert torch.equal(x_never, x_full) and h_never == h_full
    with pytest.raises(InvalidArgumentError, match="lbfgs"):
        minimize(obj, start, method="adam", until=until)


def test_tracking_transfer_needs_fewer_evaluations(sphere, planned, monkeypatch):
    x, _, _ = planned
    ell = EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME)
    path = ShapePath(sphere, ell)
    import graspmoduli.planning.transfer as ht

    counts = []
    real = ht.minimize

    def counting(*a, **k):
        out = real(*a, **k)
        counts.append(len(out[1]))
        return out

    monkeypatch.setattr(ht, "minimize", counting)
    transfer_hand(path, x, np.linspace(0, 1, 6))
    n_full, counts[:] = sum(counts), []
    tracked = transfer_hand(path, x, np.linspace(0, 1, 6), track=True, final_iters=40)
    assert sum(counts) < n_full
    for st in tracked:
        assert st.residual[0] < 0.002 and st.penetration[0] < 0.002 and st.quality[0] > 0
    with pytest.raises(InvalidArgumentError, match="lbfgs"):
        transfer_hand(path, x, [0.0, 1.0], track=True, method="adam")


def _to_ellipsoid(sphere):
    """The sphere → ellipsoid path of the retry tests."""
    return ShapePath(sphere, EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME))


def _spy_minimize(monkeypatch, record):
    """Every call of the transfer's optimiser, as ``record(x0, options)``, in a list (the optimiser still runs)."""
    import graspmoduli.planning.transfer as ht

    calls, real = [], ht.minimize

    def spy(obj, x0, **k):
        calls.append(record(x0, k))
        return real(obj, x0, **k)

    monkeypatch.setattr(ht, "minimize", spy)
    return calls


def test_an_unpolished_carry_and_retries_at_the_last_step_only(sphere, planned, monkeypatch):
    """polish=False ends the carry at t = 1 as at the steps before it (iters, the tracking stop); retry_last_only
    retries only at t = 1. Every step is made to fail the success rule here, so each t retries where it may."""
    x, _, _ = planned
    path = _to_ellipsoid(sphere)
    import graspmoduli.planning.transfer as ht

    calls = _spy_minimize(monkeypatch, lambda x0, k: (k["iters"], k["until"] is not None))
    ts = [0.5, 1.0]
    transfer_hand(path, x, ts, track=True, final_iters=30)
    polished = list(calls)
    calls.clear()
    transfer_hand(path, x, ts, track=True, final_iters=30, polish=False)
    assert polished[-1] == (30, False) and calls[-1] == (20, True)
    assert calls[:-1] == polished[:-1]  # the steps before t = 1 are the same

    monkeypatch.setattr(ht, "succeeded", lambda q, r, p: np.zeros(len(q), dtype=bool))
    calls.clear()
    transfer_hand(path, x, ts, track=True, final_iters=30, retries=2)
    assert calls == [(20, True)] * 3 + [(30, False)] * 3
    calls.clear()
    transfer_hand(path, x, ts, track=True, final_iters=30, retries=2, retry_last_only=True)
    assert calls == [(20, True)] + [(30, False)] * 3


def test_retries_at_the_last_step_only_for_an_element_better_than_a_success(sphere, planned, monkeypatch):
    """retry_until="better": at t = 1, once an element succeeds, a failed element is retried only if its Q is above
    the best success's; "all" (the default) retries every failed element, and the steps before t = 1 retry as
    before. The success rule is patched to pass only the element of lowest (or highest) Q."""
    x, _, _ = planned
    path = _to_ellipsoid(sphere)
    import graspmoduli.planning.transfer as ht

    calls = _spy_minimize(monkeypatch, lambda x0, k: x0.shape[0])
    xb = torch.cat([x, x + 0.02 * torch.linspace(-1, 1, x.shape[1], dtype=x.dtype)])  # two different grasps
    for keep, retried in ((np.argmin, True), (np.argmax, False)):  # the success is the worse / the better one
        monkeypatch.setattr(ht, "succeeded", lambda q, r, p, keep=keep: np.arange(len(q)) == keep(q))
        for until in ("all", "better"):
            calls.clear()
            transfer_hand(path, xb, [1.0], final_iters=10, retries=2, retry_until=until)
            assert calls[0] == 2
            assert (len(calls) > 1) == (until == "all" or retried), (keep.__name__, until, calls)
            assert all(c == 1 for c in calls[1:])
    monkeypatch.setattr(ht, "succeeded", lambda q, r, p: np.arange(len(q)) == np.argmax(q))
    calls.clear()  # before the last t a failed element is retried whatever retry_until says, even below the success
    transfer_hand(path, xb, [0.5, 1.0], track=True, final_iters=10, retries=2, retry_until="better")
    assert calls == [2, 1, 1, 2]
    # three elements, two of them successes: a failed one is compared with the better of the two
    x3 = torch.cat([xb, x + 0.01 * torch.linspace(1, -1, x.shape[1], dtype=x.dtype)])
    order = []

    def middle_fails(q, r, p):
        order[:] = list(np.argsort(q))
        return np.arange(len(q)) != order[1]  # the middle Q fails: above one success, below the other

    monkeypatch.setattr(ht, "succeeded", middle_fails)
    calls.clear()
    transfer_hand(path, x3, [1.0], final_iters=10, retries=2, retry_until="better")
    assert calls == [3]
    with pytest.raises(InvalidArgumentError, match="retry_until"):
        transfer_hand(path, xb, [1.0], retry_until="one")


def test_restrict_by_clearance_equals_restrict_to_near(planned):
    x, obj, _ = planned
    obj.active = None
    with torch.no_grad():
        clearance = obj.terms(x).clearance
    n = obj.restrict_to_near(x, 0.01)
    direct = obj.active.clone()
    assert obj.restrict_by_clearance(clearance, 0.01) == n
    assert torch.equal(obj.active, direct)
    with pytest.raises(InvalidArgumentError, match="one value per collision sample"):
        obj.restrict_by_clearance(clearance[:, :10], 0.01)
    obj.active = None


def test_nearest_texels_batched_equals_per_pad(sphere, planned):
    from graspmoduli.hands.hand import palm_pose_to_matrix
    from graspmoduli.planning import nearest_texels

    x, _, _ = planned
    hand = load_sdh()
    tex = hand.texels(x[:1, 9:], palm_pose_to_matrix(x[:1, :9]), limits="ignore")
    expect = {}
    for finger in ("F1", "F2", "F3"):  # the naive rule, one pad at a time
        best = None
        for pad in (f"{finger}_proximal", f"{finger}_distal"):
            p, n = tex[pad][0][0], tex[pad][1][0]
            f, g = sphere.value_and_gradient(p)
            gn = torch.linalg.norm(g, dim=-1)
            score = (f / gn).abs() + 0.01 * (1 + (n * g / gn[:, None]).sum(-1))
            i = int(torch.argmin(score))
            if best is None or float(score[i]) < best[0]:
                best = (float(score[i]), pad, i)
        expect[finger] = best[1:]
    assert nearest_texels(hand, sphere, x) == expect


def _knocked_batch(planned):
    """Three different starts around the planned grasp, each with its own contact texels."""
    x, _, _ = planned
    hand = load_sdh()
    xb = x.repeat(3, 1)
    xb[0, :3] += torch.tensor([0.004, -0.003, 0.002], dtype=torch.float64)
    xb[1, :3] += torch.tensor([-0.003, 0.002, 0.003], dtype=torch.float64)
    xb[2, 9:] += 0.05
    return hand, xb


def test_per_element_texels_equal_one_objective_per_element(sphere, planned):
    from graspmoduli.planning import nearest_texels

    hand, xb = _knocked_batch(planned)
    _, obj, _ = planned
    texels = [nearest_texels(hand, sphere, xb[i : i + 1]) for i in range(3)]
    assert len({tuple(sorted(t.values())) for t in texels}) > 1  # the test needs different texel sets
    batched = HandGraspObjective(hand, sphere, obj.z, obj.rho, texels).terms(xb)
    for i in range(3):
        alone = HandGraspObjective(hand, sphere, obj.z, obj.rho, texels[i]).terms(xb[i : i + 1])
        assert torch.allclose(batched.energy[i], alone.energy[0], rtol=1e-12, atol=1e-12)
        assert torch.allclose(batched.contacts[i], alone.contacts[0], rtol=0, atol=1e-14)
        sub = HandGraspObjective(hand, sphere, obj.z, obj.rho, texels).subset(torch.tensor([i]))
        assert torch.allclose(sub.terms(xb[i : i + 1]).energy, alone.energy, rtol=1e-12, atol=1e-12)
    with pytest.raises(InvalidArgumentError, match="3 batch elements"):
        HandGraspObjective(hand, sphere, obj.z, obj.rho, texels).terms(xb[:2])
    with pytest.raises(InvalidArgumentError, match="same fingers"):
        HandGraspObjective(hand, sphere, obj.z, obj.rho, [texels[0], {"F1": texels[1]["F1"]}])


def test_batched_lbfgs_equals_one_run_per_element(sphere, planned):
    """A batch runs one L-BFGS per element in lockstep: each element's result is that of its own run
    (not of one L-BFGS on the summed energies, which shares the line search), with until per element."""
    from graspmoduli.planning import nearest_texels

    hand, xb = _knocked_batch(planned)
    _, obj, _ = planned
    texels = [nearest_texels(hand, sphere, xb[i : i + 1]) for i in range(3)]
    ob = HandGraspObjective(hand, sphere, obj.z, obj.rho, texels)
    ob.restrict_to_near(xb)
    x_b, h_b = minimize(ob, xb, method="lbfgs", iters=25)
    lengths = []
    for i in range(3):
        oi = ob.subset(torch.tensor([i]))
        x_i, h_i = minimize(oi, xb[i : i + 1], method="lbfgs", iters=25)
        assert torch.allclose(x_b[i], x_i[0], rtol=0, atol=1e-7)
        lengths.append(len(h_i))
    assert len(h_b) == max(lengths)  # one batched evaluation per round
    assert not torch.allclose(x_b[0], xb[0])  # it did move

    def until(terms, rows):  # element 1 is never allowed to stop early
        return (terms.contact_residual < 0.002) & (rows != 1)

    x_u, _ = minimize(ob, xb, method="lbfgs", iters=25, until=until)
    with torch.no_grad():
        t_u = ob.terms(x_u)
    assert bool((t_u.contact_residual[[0, 2]] < 0.002).all())
    assert torch.allclose(x_u[1], x_b[1], rtol=0, atol=1e-7)  # the same as its plain run


def test_lbfgs_memory_warm_starts_the_next_run(sphere, planned):
    """A continuation's next corrector run starts from the previous run's curvature pairs: from a nearby start
    its first iteration lands lower than a fresh run's; pairs made under another σ are not used; a batch
    with per-element memories equals one run per element."""
    import copy

    from graspmoduli.planning import LBFGSMemory

    obj, start = _knocked(planned)
    mem = [LBFGSMemory()]
    x1, _ = minimize(obj, start, method="lbfgs", iters=15, memory=mem)
    assert mem[0].pairs is not None and mem[0].sigma == obj.sigma
    nearby = x1.clone()
    nearby[:, :3] += torch.tensor([0.002, 0.001, -0.001], dtype=torch.float64)
    with torch.no_grad():
        e0 = float(obj.terms(nearby).energy)
    warm = copy.deepcopy(mem)
    x_w, _ = minimize(obj, nearby, method="lbfgs", iters=1, memory=warm)
    x_f, _ = minimize(obj, nearby, method="lbfgs", iters=1)
    with torch.no_grad():
        e_w, e_f = float(obj.terms(x_w).energy), float(obj.terms(x_f).energy)
    assert e_w < e_f <= e0  # (fresh, the one iteration's steepest-descent trial may not even be accepted)
    assert warm[0].pairs is not mem[0].pairs  # rewritten by the run
    other = copy.copy(obj)
    other.sigma = obj.sigma / 2  # a retry's scale: the pairs are not used, the run is the fresh one
    x_o, _ = minimize(other, nearby, method="lbfgs", iters=3, memory=copy.deepcopy(mem))
    assert torch.equal(x_o, minimize(other, nearby, method="lbfgs", iters=3)[0])
    # batched (lockstep) with one memory per element = each element alone with its memory
    xb = torch.cat([nearby, x1 + 0.001])
    mems = [copy.deepcopy(mem[0]), copy.deepcopy(mem[0])]
    x_b, _ = minimize(obj, xb, method="lbfgs", iters=6, memory=copy.deepcopy(mems))
    for i in range(2):
        x_i, _ = minimize(obj, xb[i : i + 1], method="lbfgs", iters=6, memory=[copy.deepcopy(mems[i])])
        assert torch.allclose(x_b[i], x_i[0], rtol=0, atol=1e-7)
    with pytest.raises(InvalidArgumentError, match="one LBFGSMemory per batch element"):
        minimize(obj, xb, method="lbfgs", iters=2, memory=mem)
    with pytest.raises(InvalidArgumentError, match="lbfgs"):
        minimize(obj, nearby, method="adam", iters=2, memory=mem)


def test_batched_lbfgs_raises_an_evaluation_error(planned):
    x, obj, _ = planned
    xb = x.repeat(2, 1)
    xb[1, 0] = float("nan")  # a NaN pose: the hand model raises

    with pytest.raises(Exception, match="finite|NaN"):
        minimize(obj, xb, method="lbfgs", iters=5)


def test_batched_transfer_runs_each_element(sphere, planned):
    _, xb = _knocked_batch(planned)
    ell = EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME)
    path = ShapePath(sphere, ell)
    trace = transfer_hand(path, xb, np.linspace(0, 1, 4), track=True, final_iters=40)
    last = trace[-1]
    assert last.x.shape == (3, 16) and last.quality.shape == (3,)
    assert bool((last.residual < 0.002).all() and (last.penetration < 0.002).all() and (last.quality > 0).all())
    assert last.terms.select(1).contacts.shape == (1, 3, 3)


def test_a_pinch_is_planned_and_carried_with_its_two_fingers(sphere):
    """The two-finger pinch: planned on the sphere, carried to the ellipsoid with F1 and F3 only (the thumb, folded
    away, makes no contact), every step in contact and force closed (soft contacts: two opposed pads suffice)."""
    from graspmoduli.hands.sdh import GRASP_TYPES
    from graspmoduli.planning import nearest_texels

    x, obj, info = plan_grasp(sphere.value_and_gradient, FRAME.bounds_world(), chains=4, iters=30, refine=80, seed=0,
                              grasp_types="pinch")
    assert info["grasp_type"] == "pinch" and list(obj.contact_texels) == ["F1", "F3"]
    terms = obj.terms(x)
    assert terms.contacts.shape == (1, 2, 3) and obj.quality(terms)[0] > 0
    tex = nearest_texels(load_sdh(), sphere.value_and_gradient, x, fingers=["F3", "F1"])
    assert list(tex) == ["F1", "F3"]  # in the hand's order
    assert list(nearest_texels(load_sdh(), sphere.value_and_gradient, x)) == ["F1", "F2", "F3"]
    ell = EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME)
    trace = transfer_hand(ShapePath(sphere, ell), x, np.linspace(0, 1, 5), texels=GRASP_TYPES["pinch"].contact_texels)
    for st in trace:
        assert st.terms.contacts.shape[1] == 2 and st.residual[0] < 0.002 and st.penetration[0] < 0.002
    assert trace[-1].quality[0] > 0


def test_keep_start_texels_settles_with_the_given_contact_points(sphere, planned):
    """keep_start_texels: the first t uses the texels given (the planner's own), not the ones nearest the surface;
    without it the first t re-chooses them."""
    from graspmoduli.hands.sdh import GRASP_TYPES
    from graspmoduli.planning import nearest_texels, objective_on

    x, _, _ = planned
    hand = load_sdh()
    given = GRASP_TYPES["power"].contact_texels  # not where this grasp touches: the nearest texels are distal
    assert nearest_texels(hand, sphere.value_and_gradient, x) != given
    ell = EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME)
    path = ShapePath(sphere, ell)
    kept = transfer_hand(path, x, [0.0], iters=1, texels=given, keep_start_texels=True)[0]
    rolled = transfer_hand(path, x, [0.0], iters=1, texels=given)[0]
    at = objective_on(hand, path.at(0.0), FRAME.bounds_world(), given).terms(kept.x, with_quality=False)
    assert torch.allclose(kept.terms.contacts, at.contacts, atol=1e-12)
    near = objective_on(hand, path.at(0.0), FRAME.bounds_world(),
                        nearest_texels(hand, path.at(0.0), x)).terms(rolled.x, with_quality=False)
    assert torch.allclose(rolled.terms.contacts, near.contacts, atol=1e-12)


def test_one_element_with_its_texels_as_a_list_rolls_as_with_a_dict(sphere, planned):
    """Per-element texels for a batch of one (a list of one dict, as a carry passes them) give the same steps as the
    dict itself, also where the rolling starts after the kept first t."""
    from graspmoduli.hands.sdh import GRASP_TYPES

    x, _, _ = planned
    given = GRASP_TYPES["three_finger"].contact_texels
    path = ShapePath(sphere, EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME))
    as_dict = transfer_hand(path, x, [0.5, 1.0], iters=2, texels=given, keep_start_texels=True)
    as_list = transfer_hand(path, x, [0.5, 1.0], iters=2, texels=[given], keep_start_texels=True)
    for a, b in zip(as_dict, as_list):
        assert torch.equal(a.x, b.x) and torch.equal(a.terms.contacts, b.terms.contacts)


def test_each_step_records_the_texels_that_make_its_contacts(sphere, planned):
    """A step's ``texels`` are those its contacts were computed with (kept at the first t, rolled after), per element
    for a batch, and selecting elements selects their texels."""
    from graspmoduli.hands.sdh import GRASP_TYPES
    from graspmoduli.planning import objective_on

    x, _, _ = planned
    hand = load_sdh()
    given = GRASP_TYPES["power"].contact_texels
    path = ShapePath(sphere, EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.04, 0.035, 0.05), frame=FRAME))
    trace = transfer_hand(path, x, [0.5, 1.0], iters=2, texels=given, keep_start_texels=True)
    assert trace[0].texels == dict(given)
    for st in trace:
        at = objective_on(hand, path.at(st.t), FRAME.bounds_world(), st.texels).terms(st.x, with_quality=False)
        assert torch.allclose(st.terms.contacts, at.contacts, atol=1e-12)
    _, xb = _knocked_batch(planned)
    batch = transfer_hand(path, xb, [0.5], iters=2)[0]
    assert isinstance(batch.texels, list) and len(batch.texels) == xb.shape[0]
    assert batch.select(1).texels == batch.texels[1]
    assert batch.select(torch.tensor([2, 0])).texels == [batch.texels[2], batch.texels[0]]
