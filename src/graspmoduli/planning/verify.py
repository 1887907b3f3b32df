"""Touch to check a grasp before it is committed, and carry it onto what the touch felt.

One round (:func:`verify_grasp`): the SDH is put at the grasp's palm pose with each finger opened by
``open_by`` radians and closed again along the line through the grasp's joint angles (:func:`close_along`, on
the real object) until a pad meets the object. A finger agrees when the texel that makes its predicted contact
is where the prediction put it: its travel between the stop and the grasp's joint angles, plus its distance to
the nearest texel that fired, is within ``tolerance`` (2 mm) — what the joint encoders and the tactile pads
tell, no distance to the object. When every finger agrees the grasp is confirmed. Otherwise the GP is updated
by the rank-k extension of its Cholesky factor (:meth:`~graspmoduli.surfaces.GPImplicitSurface.add_observations`)
with

* each pad contact and 4 points ``patch_radius`` from it in the pad's plane (surface points: they pin the
  position and the normal of the estimate there);
* where a part without pads stopped a finger, the point where it met the object (a stall);
* up to ``max_free`` texels and finger samples the closing swept through free space where the estimate said
  "inside" (the deepest first), with target value ``+|∇m|·free_margin``: at least ``free_margin`` outside the
  surface, to first order;

* with ``side_closings`` (``grasp``'s default: 4), what as many more closings beside the grasp felt
  (:func:`close_beside`: the palm moved 10 mm along its y axis both ways, then back and forward along its
  approach axis): their pad contacts as patches, their sweeps among the free-space candidates (one budget of
  ``max_free`` for all the closings);

and the grasp is carried from the old estimate to the new one along γ(t) = (1 − t)·m_old + t·m_new
(:func:`~graspmoduli.planning.transfer.transfer_hand`): the Grasp Moduli Space's deformation, driven by a
sensing update instead of a change of object. The next round touches at the carried grasp, until the fingers
agree or ``touches`` rounds are spent.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from graspmoduli._defaults import VERIFY_SIDE_OFFSET
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.hand import Hand, in_hand_order
from graspmoduli.hands.sdh import FINGERS as FINGER_LINKS
from graspmoduli.hands.touch import PROXIMAL_JOINT
from graspmoduli.planning.criteria import succeeded
from graspmoduli.planning.transfer import HandStep, transfer_hand
from graspmoduli.surfaces.paths import ShapePath

__all__ = ["VERIFY_TOLERANCE", "FingerTouch", "Verified", "VerifyRound", "check_side_closings", "close_along",
           "close_beside", "verify_grasp"]

#: metres: a finger whose touch (:attr:`FingerTouch.error`) is within this of the prediction agrees
VERIFY_TOLERANCE = 0.002
#: the closing line of :func:`close_along`: s in (0, CLOSE_S_MAX] in CLOSE_STEPS steps
CLOSE_S_MAX, CLOSE_STEPS = 2.0, 60
#: steps of a closing tested against the object at a time (each point's test is its own: the result is the same)
CLOSE_CHUNK = 12
#: links that do not close (the palm and the finger bases): a side closing whose start puts one inside is not made
BASE_LINKS = ("sdh_palm_link", "sdh_finger_11_link", "sdh_finger_21_link", "sdh_thumb_1_link")
#: the side closings' palm moves: (palm axis, sign), in the order :func:`close_beside` makes them
SIDE_SHIFTS = ((1, 1.0), (1, -1.0), (2, -1.0), (2, 1.0))


def check_side_closings(count, offset: float | None = None, *, names=("side_closings", "side_offset")) -> None:
    """Raise :class:`InvalidArgumentError` unless ``count`` is a number of side closings :func:`close_beside` makes
    (an integer from 0 to ``len(SIDE_SHIFTS)``) and ``offset`` (where given) a positive distance; ``names``: the
    two arguments' names in the message."""
    if int(count) != count or not 0 <= count <= len(SIDE_SHIFTS):
        raise InvalidArgumentError(f"{names[0]} must be an integer from 0 to {len(SIDE_SHIFTS)}; received {count!r}")
    if offset is not None and not (np.isfinite(offset) and offset > 0):
        raise InvalidArgumentError(f"{names[1]} must be a positive distance in metres; received {offset!r}")


@dataclass(frozen=True)
class VerifyRound:
    """One touch at a grasp: what was predicted, what was felt, and what the grasp became."""

    index: int
    predicted: np.ndarray  # (K, 3) the grasp's contacts on the estimate, finger order
    felt: np.ndarray  # (K, 3) felt contacts (NaN where a finger met nothing)
    error: np.ndarray  # (K,) FingerTouch.error per finger, metres (inf where a finger's pads met nothing)
    agreed: bool
    added_surface: int  # surface points added to the GP
    added_free: int  # free-space points added
    quality_before: float  # Q on the old estimate
    quality_after: float | None  # Q on the updated estimate after the carry (None: no carry, the round ended it)
    residual_after: float | None
    seconds: float
    side_closings: int = 0  # side closings made (those whose start put the palm or a finger base inside: not made)
    side_felt: np.ndarray | None = None  # (M, 3) their pad contacts (the patches inside the model cube are added)

    @property
    def side_contacts(self) -> int:
        """Pad contacts felt by the side closings."""
        return 0 if self.side_felt is None else int(self.side_felt.shape[0])

    def to_json(self) -> dict:
        fin = np.isfinite(self.error)
        return {"round": self.index, "predicted": self.predicted.tolist(),
                "felt": [None if not np.isfinite(p).all() else p.tolist() for p in self.felt],
                "error_mm": [float(e * 1e3) if f else None for e, f in zip(self.error, fin)],
                "max_error_mm": float(self.error.max() * 1e3) if fin.all() else None,
                "agreed": self.agreed, "added_surface_points": self.added_surface,
                "added_free_points": self.added_free, "quality_before": self.quality_before,
                "quality_after": self.quality_after,
                "residual_after_mm": None if self.residual_after is None else self.residual_after * 1e3,
                "side_closings": self.side_closings, "side_contacts": self.side_contacts,
                "side_felt": [] if self.side_felt is None else self.side_felt.tolist(),
                "seconds": self.seconds}


@dataclass(frozen=True, eq=False)
class Verified:
    """The grasp after the verify rounds: its final state on the final estimate, and every round."""

    step: HandStep  # the grasp on ``surface`` (one element)
    surface: object  # the updated GP (the input one when nothing was added)
    rounds: list[VerifyRound] = field(default_factory=list)

    @property
    def agreed(self) -> bool:
        return bool(self.rounds) and self.rounds[-1].agreed

    @property
    def touches(self) -> int:
        return len(self.rounds)


def _opened(q: np.ndarray, fingers, open_by: float, lower: np.ndarray) -> np.ndarray:
    """``q`` with each of ``fingers``' proximal and distal joints opened by ``open_by`` (not past the limits)."""
    q = q.copy()
    for f in fingers:
        for j in (PROXIMAL_JOINT[f], PROXIMAL_JOINT[f] + 1):
            q[j] = max(q[j] - open_by, lower[j])
    return q


def _inside_fn(mesh):
    """``points (N, 3) -> (N,) bool`` inside the real object (watertight: ray tests; else as the true-mesh score)."""
    from graspmoduli.planning.criteria import _inside_open, _solid

    how, solid, _ = _solid(mesh, 0)
    if how is None or how == "winding number":
        return lambda p: _inside_open(mesh, p)
    return solid.contains


def _patches(touches, radius: float) -> np.ndarray:
    """Each felt contact and 4 points ``radius`` from it in the pad's plane (the pad lies flat on the surface
    there): ``(5 C, 3)`` surface points that pin the position and the normal of the estimate at the contact."""
    pts = []
    for t in touches:
        n = t.normal
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        pts.append(t.point[None] + radius * np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]]) @ np.stack([a, b]))
    return np.concatenate(pts) if pts else np.zeros((0, 3))


@dataclass(frozen=True)
class FingerTouch:
    """One finger closed along its line from the opened pose through the grasp: the felt contact (None:
    it met nothing, or a part without pads touched first) and the pad texels it swept through free space."""

    finger: str
    point: np.ndarray | None
    normal: np.ndarray | None  # the pad's outward normal at the contact, flipped: the felt surface's normal
    s: float  # where it stopped on the line (1: at the grasp's joint angles)
    swept: np.ndarray  # (M, 3) pad texels and finger samples before the stop
    stall: np.ndarray | None = None  # where a part without pads stopped the finger (the stall's contact)
    #: how far the touch is from the prediction (metres; inf: no pad contact): the predicted contact texel's travel
    #: between the stop and the grasp's joint angles, plus its distance at the stop to the nearest texel that fired
    error: float = float("inf")
    step: int = -1  # the step of the line it stopped at (0: its first; the number of steps: it never stopped)


def close_along(hand: Hand, mesh, T_world_palm: np.ndarray, q_open: np.ndarray, q_grasp: np.ndarray, *,
                fingers=("F1", "F2", "F3"), predicted: np.ndarray | None = None, s_max: float = CLOSE_S_MAX,
                n: int = CLOSE_STEPS, inside=None, floor: float | None = None) -> list[FingerTouch]:
    """Close each finger on the line q(s) = q_open + s (q_grasp − q_open), s in (0, ``s_max``] (``n`` steps, s = 1
    among them; the other joints as in ``q_grasp``), until one of its pad texels is inside ``mesh`` (a contact: the
    surface point nearest the penetrating texels' mean; those texels fire) or another part of the finger is (a
    stop, no contact). ``predicted (K, 3)``: the grasp's contacts, one per finger of ``fingers`` — each
    touch's :attr:`FingerTouch.error` is measured from the texel that makes it (what the joint angles and the
    tactile pads tell; no distance to the object is used). Each finger's steps are evaluated in one batch. With
    ``floor`` (the table's height) a finger also stops where one of its points would go below it: no contact
    there, the table stopped it."""
    import trimesh

    inside = inside or _inside_fn(mesh)
    s = np.linspace(0.0, s_max, n + 1)[1:]
    at_grasp = int(np.argmin(np.abs(s - 1.0)))
    T = torch.from_numpy(np.asarray(T_world_palm, dtype=float))[None].expand(n, 4, 4)
    out = []
    for f in fingers:
        j = [PROXIMAL_JOINT[f], PROXIMAL_JOINT[f] + 1]
        qs = np.repeat(q_grasp[None], n, axis=0)
        qs[:, j] = q_open[j] + s[:, None] * (q_grasp[j] - q_open[j])
        qs[:, j] = np.clip(qs[:, j], hand.lower.numpy()[j], hand.upper.numpy()[j])
        qt = torch.from_numpy(qs)
        frames = hand.frames(qt, T, limits="ignore")
        pads = hand.finger_pads(f)
        tex = hand.texels(None, frames=frames)
        pad_pts = torch.cat([tex[p][0] for p in pads], dim=1).numpy()  # (n, P, 3)
        links = FINGER_LINKS[f]
        body = torch.cat([hand.points(None, link, hand.collision_points[link], frames=frames) for link in links],
                         dim=1).numpy()
        P = pad_pts.shape[1]
        pts = np.concatenate([pad_pts, body], axis=1)
        flags = np.zeros(pts.shape[:2], dtype=bool)
        stop = n
        for a in range(0, n, CLOSE_CHUNK):  # the steps in order, a chunk at a time, up to the first that meets it
            b = min(n, a + CLOSE_CHUNK)
            flags[a:b] = np.asarray(inside(pts[a:b].reshape(-1, 3))).reshape(b - a, -1)
            stops = flags[a:b] if floor is None else flags[a:b] | (pts[a:b, :, 2] < floor)
            met = np.flatnonzero(stops.any(1))
            if met.size:
                stop = a + int(met[0])
                break
        pad_in, body_in = flags[:, :P], flags[:, P:]
        swept = np.concatenate([pad_pts[:stop], body[:stop]], axis=1).reshape(-1, 3)
        point = normal = None
        if stop < n and pad_in[stop].any():
            fired = pad_in[stop]
            c = pad_pts[stop][fired].mean(axis=0)
            point = trimesh.proximity.closest_point(mesh, c[None])[0][0]
            pad_n = torch.cat([tex[p][1] for p in pads], dim=1).numpy()[stop][fired].mean(axis=0)
            normal = -pad_n / np.linalg.norm(pad_n)
        stall = None
        if stop < n and point is None and body_in[stop].any():  # a part without pads: the samples that crossed in
            stall = trimesh.proximity.closest_point(mesh, body[stop][body_in[stop]].mean(axis=0)[None])[0][0]
        error = float("inf")
        if point is not None and predicted is not None:
            c = predicted[list(fingers).index(f)]
            j = int(np.argmin(np.linalg.norm(pad_pts[at_grasp] - c, axis=1)))  # the predicted contact's texel
            here = pad_pts[stop, j]
            error = float(np.linalg.norm(here - pad_pts[at_grasp, j])
                          + np.linalg.norm(pad_pts[stop][pad_in[stop]] - here, axis=1).min())
        out.append(FingerTouch(f, point, normal, float(s[min(stop, n - 1)]), swept, stall, error, stop))
    return out


def close_beside(hand: Hand, mesh, T_world_palm: np.ndarray, q_open: np.ndarray, q_grasp: np.ndarray, count: int,
                 offset: float, *, fingers=("F1", "F2", "F3"), inside=None,
                 table_height: float | None = None) -> tuple[list[FingerTouch], int]:
    """The closing of :func:`close_along` made again beside the grasp: the palm moved ``offset`` metres along its
    y axis (+y, −y; across the fingers' closing at the SDH's default knuckle) and then along its approach axis z
    (back, −z, then forward, +z): the first ``count`` of the four, so that the pads meet the object next to the
    grasp's contacts. A closing whose start has the palm or a finger base inside the object (or below
    ``table_height``) is not made (the hand would collide on the way there), a finger stops at the table as at the
    object (:func:`close_along`'s ``floor``), and a finger that stops at its first step is dropped:
    ``(the touches that met the object while closing or swept free space, the number of closings made)``."""
    check_side_closings(count, offset, names=("count", "offset"))
    inside = inside or _inside_fn(mesh)
    out, made = [], 0
    for k in range(int(count)):
        axis, sign = SIDE_SHIFTS[k]
        T = np.array(T_world_palm, dtype=float)
        T[:3, 3] += sign * offset * T[:3, axis]
        Tt = torch.from_numpy(T)[None]
        frames = hand.frames(torch.from_numpy(np.asarray(q_open, dtype=float))[None], Tt, limits="ignore")
        base = torch.cat([hand.points(None, link, hand.collision_points[link], frames=frames) for link in BASE_LINKS
                          if link in hand.collision_points], dim=1)[0].numpy()
        if base.shape[0] and (inside(base).any() or (table_height is not None and (base[:, 2] < table_height).any())):
            continue
        made += 1
        out += [t for t in close_along(hand, mesh, T, q_open, q_grasp, fingers=fingers, inside=inside,
                                       floor=table_height) if t.step > 0]
    return out, made


def verify_grasp(hand: Hand, surface, step: HandStep, mesh, *, touches: int = 3, tolerance: float = VERIFY_TOLERANCE,
                 open_by: float = 0.25, steps: int = 3, iters: int = 20, final_iters: int = 40,
                 free_margin: float = 0.002, max_free: int = 12, patch_radius: float = 0.004,
                 table_height: float | None = 0.0, fingers=None, own_texels: bool = False,
                 anchor_weight: float = 0.0, anchor_keep: float | None = None, polish_last_only: bool = False,
                 retry_last_only: bool = False, side_closings: int = 0, side_offset: float = VERIFY_SIDE_OFFSET,
                 **objective_kw) -> Verified:
    """Touch at the grasp ``step`` (one element, on GP ``surface``) up to ``touches`` times (see the module
    docstring). ``mesh`` is the real object the hand touches (a trimesh). The input surface is not changed.
    ``fingers``: the grasp's fingers in contact (default every finger of the hand; its contacts are in the hand's
    finger order, as the planner and the transfer make them); only they close, and the carries keep contact with
    them.

    Variants of the carry (off by default; measured on the held-out benchmark, none held more grasps):
    ``own_texels`` carries from the texels that make the grasp's contacts (``step.texels``) instead of re-choosing
    the nearest at the first step; ``anchor_weight`` > 0 holds each finger that felt a pad contact at the felt
    point (the objective's ``anchors``); with ``anchor_keep`` a free copy is carried beside the anchored one and the
    anchored is kept where it succeeds on the estimate with at least ``anchor_keep`` times the free one's Q.

    Lighter carries (off by default): with ``polish_last_only`` a round that another touch follows ends its carry
    at t = 1 as at the steps before it (``iters``, stopping once the grasp is back in the tracking region) instead
    of spending ``final_iters`` on Q; only the last round's carry is polished — or, when a touch felt nothing to
    update the estimate with, the grasp is polished on the final estimate then (a grasp the fingers agreed with is
    kept as it was touched: that one was confirmed on the object). With
    ``retry_last_only`` a carry's steps before t = 1 make one attempt each
    (:func:`~graspmoduli.planning.transfer.transfer_hand`'s ``retry_last_only``).

    ``side_closings`` (0-4): in a round whose fingers disagree, the hand also closes that many times beside the
    grasp, the palm moved ``side_offset`` across the closing or along the approach (:func:`close_beside`); their
    pad contacts join the update as surface patches and their sweeps as free-space candidates, so the estimate is
    pinned around the contacts, where the carry's polish moves them, and not only at them. The agreement is
    judged on the closing at the grasp alone."""
    if int(touches) != touches or touches < 0:
        raise InvalidArgumentError(f"verify touches must be a non-negative integer; received {touches!r}")
    if step.x.shape[0] != 1:
        raise InvalidArgumentError(f"verify_grasp takes one grasp; received a batch of {step.x.shape[0]}")
    check_side_closings(side_closings, side_offset)
    inside = _inside_fn(mesh)
    fingers = in_hand_order(hand, fingers)
    if step.terms.contacts.shape[1] != len(fingers):
        raise InvalidArgumentError(f"the grasp has {step.terms.contacts.shape[1]} contacts and {len(fingers)} "
                                   f"fingers were given ({', '.join(fingers)})")
    lower = hand.lower.numpy()
    rounds = []
    current, gp = step, surface
    texels = step.texels if own_texels else None
    if own_texels and texels is None:
        raise InvalidArgumentError("own_texels needs a step that records its contact texels (HandStep.texels)")
    polished = True  # the grasp given is a finished one
    for r in range(int(touches)):
        t0 = time.perf_counter()
        T, q = hand.split_state(current.x)
        Tn, qn = T[0].detach().numpy(), hand.clamp_q(q)[0].detach().numpy()
        q_open = _opened(qn, fingers, open_by, lower)
        pred = current.terms.contacts[0].detach().numpy()
        felt_fingers = close_along(hand, mesh, Tn, q_open, qn, fingers=fingers, predicted=pred, inside=inside)
        felt = np.array([np.full(3, np.nan) if t.point is None else t.point for t in felt_fingers])
        err = np.array([t.error for t in felt_fingers])
        agreed = bool((err <= tolerance).all())
        q_before = float(current.quality[0])
        if agreed:
            rounds.append(VerifyRound(r, pred, felt, err, True, 0, 0, q_before, None, None, time.perf_counter() - t0))
            polished = True  # the grasp the fingers agreed with is the one kept
            break
        side, n_closings = close_beside(hand, mesh, Tn, q_open, qn, int(side_closings), side_offset,
                                        fingers=fingers, inside=inside, table_height=table_height)
        side_felt = np.array([t.point for t in side if t.point is not None]).reshape(-1, 3)
        # the update: felt contacts on the surface, swept pad positions that the estimate put inside as free
        surf = _patches([t for t in felt_fingers + side if t.point is not None], patch_radius)
        stalls = [t.stall for t in felt_fingers + side if t.stall is not None]
        if stalls:
            surf = np.concatenate([surf, np.array(stalls)])
        if surf.shape[0]:  # the model cube bounds what the GP can take (the object lies well inside it)
            surf = surf[(gp.frame.to_model(torch.from_numpy(surf)).abs() <= gp.frame.side / 2).all(-1).numpy()]
        free = torch.from_numpy(np.concatenate([t.swept for t in felt_fingers + side]))
        new = copy.deepcopy(gp)
        n_free = 0
        with torch.no_grad():
            if free.shape[0]:
                m, g = gp.value_and_gradient(free)
                wrong = (m < 0) & (gp.frame.to_model(free).abs() <= gp.frame.side / 2).all(-1)
                if surf.shape[0] and bool(wrong.any()):  # not within the pads' reach of a felt contact (those are
                    cand = torch.nonzero(wrong).flatten()  # on the surface); measured for the candidates only
                    wrong[cand] = torch.cdist(free[cand], torch.from_numpy(surf)).min(-1).values > 2 * free_margin
                idx = torch.nonzero(wrong).flatten()
                idx = idx[torch.argsort(m[idx])][:max_free]  # the deepest inside the estimate: the most wrong
                if idx.numel():
                    gn = float(torch.linalg.norm(g[idx], dim=-1).median())
                    new.add_observations(free[idx], value=gn * free_margin)
                    n_free = int(idx.numel())
            if surf.shape[0]:
                new.add_observations(torch.from_numpy(surf))
        if not (surf.shape[0] or n_free):  # nothing felt and nothing contradicted: the same touch would repeat
            rounds.append(VerifyRound(r, pred, felt, err, False, 0, 0, q_before, None, None, time.perf_counter() - t0,
                                      n_closings, side_felt))
            break
        path = ShapePath(gp, new)
        ts = np.linspace(0.0, 1.0, steps + 1)[1:]
        kw, x_start = dict(objective_kw), current.x
        anchored = bool(anchor_weight) and bool(np.isfinite(felt).all(-1).any())
        if anchored:  # hold each felt finger's contact where it felt (with anchor_keep, a free copy beside it)
            a = torch.from_numpy(felt)[None]
            if anchor_keep is not None:
                a = torch.cat([a, torch.full_like(a, float("nan"))])
                x_start = current.x.expand(2, -1).clone()
            kw.update(anchors=a, w_anchor=float(anchor_weight))
        if texels is not None:
            kw.update(texels=texels if x_start.shape[0] == 1 else [texels] * x_start.shape[0], keep_start_texels=True)
        polished = not (polish_last_only and r < int(touches) - 1)  # another touch follows: no polish
        trace = transfer_hand(path, x_start, ts, iters=iters, final_iters=final_iters, track=True, warm_start=True,
                              polish=polished, retry_last_only=retry_last_only, hand=hand, table_height=table_height,
                              fingers=fingers, **kw)
        end = trace[-1]
        if anchored and anchor_keep is not None:
            ok = succeeded(end.quality, end.residual, end.penetration)
            pick = 0 if (ok[0] and (not ok[1] or end.quality[0] >= anchor_keep * end.quality[1])) else 1
            end = end.select(pick)
        current, gp = end, new
        if own_texels:
            texels = current.texels
        rounds.append(VerifyRound(r, pred, felt, err, False, int(surf.shape[0]), n_free, q_before,
                                  float(current.quality[0]), float(current.residual[0]), time.perf_counter() - t0,
                                  n_closings, side_felt))
    if not polished:  # nothing to update with before the last round's polish: polish the grasp on the final estimate
        kw = dict(objective_kw)
        if texels is not None:
            kw.update(texels=texels, keep_start_texels=True)
        current = transfer_hand(ShapePath(gp, gp), current.x, [1.0], iters=iters, final_iters=final_iters, track=True,
                                warm_start=True, hand=hand, table_height=table_height, fingers=fingers, **kw)[-1]
    return Verified(current, gp, rounds)
