"""The grasp planner from scratch: simulated annealing over approach and preshape, then local refinement.

The seed's contrast to transfer: GraspIt!-style sampling re-run for every object. Simulated annealing over
the approach direction (2 angles: from straight above the object to a little below its centre), the palm's
roll and distance (out to the hand's standoff beyond the object's radius, so a tall object can be reached
from above), and the hand's eigengrasp amplitudes, on the energy of
:class:`~graspmoduli.planning.objective.HandGraspObjective`. The chains are dealt to the hand's grasp types
(:attr:`~graspmoduli.hands.SDH.grasp_types`: which pad point of which finger makes each contact, and joints a
type holds, e.g. the pinch's folded thumb), and every sampled state has its contact fingers closed onto the
surface before it is scored (:func:`close_fingers`, GraspIt!'s auto-grasp). The best chain of each type (and,
for a hand with fewer than 4 types, the next best of any, 4 in all) is refined by the local optimiser and the best
successful one is returned. It supplies source grasps and is the baseline the transfer is measured against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from graspmoduli._threads import reproducible
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.hand import GraspType, Hand, in_hand_order
from graspmoduli.hands.registry import load_hand
from graspmoduli.hands.touch import PROXIMAL_JOINT, palm_frame_along
from graspmoduli.planning.criteria import succeeded
from graspmoduli.planning.objective import HandGraspObjective, objective_on
from graspmoduli.planning.optimizers import minimize

__all__ = ["close_fingers", "plan_grasp", "preshape_states", "resolve_grasp_types"]


def preshape_states(hand: Hand, center: np.ndarray, params: torch.Tensor,
                    fixed: list[dict[int, float]] | None = None) -> torch.Tensor:
    """Packed states from ``(B, 4 + E)`` [azimuth, elevation, roll, distance, E eigengrasp amplitudes]: the palm
    ``distance`` metres from ``center`` along the approach direction, looking at it, rolled by ``roll``;
    ``fixed[b]`` ``{q index: radians}`` overrides element b's joints (a grasp type's fixed joints)."""
    xs = []
    for p in params.numpy():
        az, el, roll, dist = p[:4]
        u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])  # palm -> object
        T = palm_frame_along(center - dist * u, u)
        c, s = math.cos(roll), math.sin(roll)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        T[:3, :3] = T[:3, :3] @ Rz
        xs.append(torch.from_numpy(T))
    q = hand.from_eigengrasps(params[:, 4:])
    if fixed is not None and any(fixed):
        q = q.clone()
        for b, joints in enumerate(fixed):
            for j, v in joints.items():
                q[b, j] = v
    return hand.pack_state(torch.stack(xs), q)


def resolve_grasp_types(hand: Hand, grasp_types, texels) -> list[GraspType]:
    """The grasp types to search: ``texels`` given -> one type with them; else ``grasp_types`` (names or
    :class:`GraspType`; None: every type the hand has, or its default contact texels). Each type's contact
    texels come back in the hand's finger order (the order of a grasp's contacts).

    Raises:
        InvalidArgumentError: an unknown type name, none at all, or contacts on fingers the hand does not have.
    """
    if texels is not None:
        out = [GraspType("custom", "the given contact texels", dict(texels))]
    else:
        known = dict(getattr(hand, "grasp_types", None) or {})
        if grasp_types is None:
            out = list(known.values()) or [GraspType("default", "the hand's default contact texels",
                                                     dict(hand.default_contact_texels))]
        else:
            names = [grasp_types] if isinstance(grasp_types, (str, GraspType)) else list(grasp_types)
            out = []
            for t in names:
                if isinstance(t, GraspType):
                    out.append(t)
                elif t in known:
                    out.append(known[t])
                else:
                    raise InvalidArgumentError(f"unknown grasp type {t!r} for the {hand.name}; known: "
                                               f"{', '.join(known)}")
    if not out:
        raise InvalidArgumentError("grasp_types must name at least one grasp type")
    ordered = []
    for t in out:
        extra = [f for f in t.contact_texels if f not in hand.fingers]
        if extra or not t.contact_texels:
            raise InvalidArgumentError(f"grasp type {t.name!r} has contacts on {extra or 'no'} fingers; the "
                                       f"{hand.name}'s are {', '.join(hand.fingers)}")
        tex = {f: t.contact_texels[f] for f in in_hand_order(hand, t.contact_texels)}
        ordered.append(t if list(tex) == list(t.contact_texels) else
                       GraspType(t.name, t.description, tex, dict(t.fixed_joints)))
    return ordered


@reproducible
def plan_grasp(surface, bounds: np.ndarray, *, chains: int = 16, iters: int = 100, refine: int = 150,
               seed: int = 0, texels: dict[str, tuple[str, int]] | None = None, hand: Hand | str | None = None,
               grasp_types=None, autograsp: bool = True, method: str = "lbfgs",
               progress: Callable[[int, int, str], None] | None = None,
               **objective_kw) -> tuple[torch.Tensor, HandGraspObjective, dict]:
    """Simulated annealing over approach, roll, distance and eigengrasps, then local refinement.

    Args:
        surface: the implicit surface (or an ``x -> (f, ∇f)`` callable; its Hessian then by differences).
        bounds: ``(2, 3)`` world box for the centre of mass grid (the model cube).
        chains: parallel annealing chains, dealt to the grasp types in turn (chain i searches type i mod T; with
            fewer chains than types only the first ``chains`` types are searched); iters: annealing steps;
            refine: optimiser iterations for each refined chain: the lowest-energy chain of every type, then
            the next lowest of any, max(4, T) in all (one per type for the SDH's four).
        seed: seeds the proposals. The result depends on it alone, not on ``torch.set_num_threads``: the
            planner runs with one thread (:func:`~graspmoduli._threads.reproducible`).
        texels: the contact texels of a single searched type (overrides ``grasp_types``).
        grasp_types: the :class:`~graspmoduli.hands.hand.GraspType` s (or their names) to search; None: all the
            hand's (:attr:`~graspmoduli.hands.SDH.grasp_types`).
        autograsp: every annealed state's contact fingers are closed onto the surface before it is scored and
            refined (:func:`close_fingers`); False scores the preshape as sampled.

    Returns:
        ``(x (1, state_dim) best grasp's packed state, its objective, info)`` with the energies and timings in
        ``info``, ``info["grasp_type"]`` the best grasp's type, ``info["fingers"]`` its contact fingers,
        ``info["refined"]`` each refined chain's type and outcome, and ``info["candidates"]`` ``(k, state_dim)``: the
        refined chains that succeeded, best first (the first is x), with ``info["candidate_types"]`` and
        ``info["candidate_texels"]`` (one per candidate: :meth:`HandGraspObjective.with_texels` scores them).
    """
    hand = load_hand(hand)
    types = resolve_grasp_types(hand, grasp_types, texels)[:chains]  # a type without a chain is not searched
    t0 = time.perf_counter()
    kind = [i % len(types) for i in range(chains)]
    # one objective per set of contact fingers, with each chain's own texels (its type's)
    groups: dict[tuple[str, ...], list[int]] = {}
    for i, k in enumerate(kind):
        groups.setdefault(tuple(types[k].contact_texels), []).append(i)
    rows = {f: torch.tensor(r) for f, r in groups.items()}
    obj0 = objective_on(hand, surface, bounds, types[0].contact_texels, **objective_kw)  # one centre of mass
    objs = {f: obj0.with_texels([types[kind[i]].contact_texels for i in r]) for f, r in groups.items()}
    g = torch.Generator().manual_seed(seed)
    center = obj0.z.numpy()
    (d_lo, d_hi), (e_lo, e_hi) = hand.approach_distance, hand.eigengrasp_bounds
    # a large object is reached from farther away: the palm up to the hand's standoff beyond its radius
    d_hi = max(d_hi, obj0.rho + getattr(hand, "approach_standoff", 0.0))
    # elevation of the palm -> object direction: from straight down (the palm above the object) to 0.3 rad
    # up (the palm a little below the centre, beside a tall object)
    lo = torch.tensor([-math.pi, -math.pi / 2, -math.pi, d_lo, *e_lo], dtype=torch.float64)
    hi = torch.tensor([math.pi, 0.3, math.pi, d_hi, *e_hi], dtype=torch.float64)
    fixed = [types[k].fixed_joints for k in kind]

    def states(p: torch.Tensor) -> torch.Tensor:
        return preshape_states(hand, center, p, fixed)

    def closed(p: torch.Tensor) -> torch.Tensor:
        x = states(p)
        if autograsp:
            x = x.clone()
            for f, r in rows.items():
                x[r] = close_fingers(objs[f], x[r])
        return x

    def energy(p: torch.Tensor) -> torch.Tensor:
        x, e = closed(p), torch.empty(chains, dtype=torch.float64)
        with torch.no_grad():
            for f, r in rows.items():
                e[r] = objs[f].terms(x[r]).energy
        return e

    scale = (hi - lo) * 0.08
    state = lo + (hi - lo) * torch.rand(chains, lo.numel(), generator=g, dtype=torch.float64)
    e = energy(state)
    best_state, best_e = state.clone(), e.clone()
    for k in range(iters):
        T = 50.0 * 0.97**k
        prop = state + scale * torch.randn(chains, lo.numel(), generator=g, dtype=torch.float64)
        prop = torch.maximum(torch.minimum(prop, hi), lo)
        e_new = energy(prop)
        accept = (e_new < e) | (torch.rand(chains, generator=g, dtype=torch.float64) < torch.exp(-(e_new - e) / T))
        state = torch.where(accept[:, None], prop, state)
        e = torch.where(accept, e_new, e)
        improved = e < best_e
        best_state = torch.where(improved[:, None], state, best_state)
        best_e = torch.where(improved, e, best_e)
        if progress is not None and (k + 1) % 10 == 0:
            progress(k + 1, iters + refine, f"anneal E={float(best_e.min()):.2f}")
    t_anneal = time.perf_counter() - t0
    top = _refined_chains(best_e, kind, max(4, len(types)))
    x0 = closed(best_state)[top]
    # each refined chain's own objective: its fingers' objective, its texels
    own = [obj0.with_texels(types[kind[int(c)]].contact_texels) for c in top]
    # one optimiser run per chain: L-BFGS on the sum of independent problems shares one line search and
    # mixes their curvature pairs (measured: 1 of 4 GP objects planned successfully that way, 3 of 4 so)
    refined, terms = [], []
    for i in range(x0.shape[0]):
        refined.append(minimize(own[i], x0[i : i + 1], method=method, iters=refine)[0])
        with torch.no_grad():
            terms.append(own[i].terms(refined[-1]))
        if progress is not None:
            progress(iters + (i + 1) * refine // x0.shape[0], iters + refine, f"refine chain {i + 1}/{x0.shape[0]}")
    x = torch.cat(refined)
    q = np.concatenate([own[i].quality(t) for i, t in enumerate(terms)])
    energies = np.array([float(t.energy[0]) for t in terms])
    ok = np.array([bool(succeeded(q[i], t.contact_residual.numpy(), t.penetration.numpy())[0])
                   for i, t in enumerate(terms)])
    score = np.where(ok, q, -1.0) - 1e-3 * energies
    i = int(np.argmax(score))
    order = np.argsort(-score, kind="stable")
    good = order[ok[order]]
    names = [types[kind[int(c)]].name for c in top]
    info = {"anneal_s": t_anneal, "total_s": time.perf_counter() - t0, "energy": float(energies[i]),
            "chains_successful": int(ok.sum()), "chains": chains, "grasp_type": names[i],
            "fingers": list(own[i].contact_texels),
            "grasp_types": [t.name for t in types],
            "refined": [{"grasp_type": names[j], "success": bool(ok[j]), "quality": float(q[j]),
                         "residual_m": float(terms[j].contact_residual[0]),
                         "penetration_m": float(terms[j].penetration[0])} for j in range(len(top))],
            "candidates": x[torch.from_numpy(good.copy())], "candidate_types": [names[j] for j in good],
            "candidate_texels": [own[j].contact_texels for j in good]}
    return x[i : i + 1], own[i], info


@torch.no_grad()
def close_fingers(obj: HandGraspObjective, x: torch.Tensor, lo: float = -0.6, hi: float = 1.2,
                  n: int = 19) -> torch.Tensor:
    """Each contact finger of ``obj`` closed onto its surface (GraspIt!'s auto-grasp, on the implicit surface):
    its proximal and distal joints moved together by s in [``lo``, ``hi``] rad (``n`` steps) from ``x``'s, to the
    first s (from the open end) where its contact texel reaches the surface, interpolated on the texel's
    first-order distance; a finger whose texel is inside at every s, or outside at every s, takes the s of the
    smallest distance. ``x (B, state_dim)``; returns the closed states (joints within the limits)."""
    hand = obj.hand
    B = x.shape[0]
    T, q = hand.split_state(x)
    texels = obj.contact_texels
    fingers = list(texels if isinstance(texels, dict) else texels[0])
    if any(f not in PROXIMAL_JOINT for f in fingers):
        raise InvalidArgumentError(f"close_fingers knows the SDH's finger joints ({', '.join(PROXIMAL_JOINT)}); "
                                   f"received fingers {fingers} (plan with autograsp=False)")
    s = torch.linspace(lo, hi, n, dtype=x.dtype)
    qs = q[:, None, :].repeat(1, n, 1)
    for f in fingers:
        j = PROXIMAL_JOINT[f]
        qs[..., j] += s
        qs[..., j + 1] += s
    qs = hand.clamp_q(qs.reshape(B * n, -1))
    frames = hand.frames(qs, T.repeat_interleave(n, 0), limits="ignore")
    rep = obj if isinstance(texels, dict) else obj.with_texels([t for t in texels for _ in range(n)])
    c, _ = rep._contacts(qs, frames)  # (B n, K, 3)
    f_, g_ = obj.vg(c.reshape(-1, 3))
    d = (f_ / torch.linalg.norm(g_, dim=-1).clamp_min(1e-12)).reshape(B, n, len(fingers))
    inside = d <= 0
    first = torch.where(inside.any(1), inside.int().argmax(1), -1)  # (B, K)
    rows = torch.arange(B)[:, None].expand(B, len(fingers))
    cols = torch.arange(len(fingers))[None].expand(B, len(fingers))
    i1 = first.clamp(min=1)
    d0, d1 = d[rows, i1 - 1, cols], d[rows, i1, cols]
    s_cross = s[i1 - 1] + (s[i1] - s[i1 - 1]) * (d0 / (d0 - d1).clamp_min(1e-12))
    s_near = s[d.abs().argmin(1)]
    s_star = torch.where(first >= 1, s_cross, s_near)
    q_new = q.clone()
    for k, f in enumerate(fingers):
        j = PROXIMAL_JOINT[f]
        q_new[:, j] += s_star[:, k]
        q_new[:, j + 1] += s_star[:, k]
    return hand.pack_state(T, hand.clamp_q(q_new))


def _refined_chains(energy: torch.Tensor, kind: list[int], n: int) -> torch.Tensor:
    """The chains to refine: the lowest-energy chain of every grasp type (in type order), then the lowest of
    the rest, ``n`` in all (fewer if there are fewer chains)."""
    order = [int(i) for i in torch.argsort(energy)]
    first = [next(i for i in order if kind[i] == k) for k in sorted(set(kind))]
    rest = [i for i in order if i not in first]
    return torch.tensor((first + rest)[: min(n, len(order))], dtype=torch.long)
