"""Haptic touches with the SDH: approach along a direction, close the fingers until a pad meets the object.

:class:`SDHTouch` implements the :class:`~graspmoduli.sensing.TouchSensor` interface, so it plugs into
:func:`~graspmoduli.sensing.observe` in place of the point probe. One touch (one approach ray):

1. **Pre-touch pose.** The palm's +z axis is set along the approach direction d (its +x as close to
   world +z as possible), the palm origin at the ray's origin, the fingers in the preshape
   (knuckle ``preshape_knuckle``; proximal joints opened to ``preshape_flexion[0]`` and distal joints
   bent by ``preshape_flexion[1]``, so the object fits between the fingers).
2. **Approach.** Rays cast from every hand collision sample along d give how far the hand can move
   before its first contact; the palm advances that far minus ``clearance``. No hit: the touch misses.
3. **Close.** Each finger in ``fingers`` flexes (proximal by ``step``, distal by ``distal_ratio * step``)
   until one of its tactile texels is inside the object — a pad contact — or another sample point of the
   finger is (stopped, no contact), or the joint limit is reached (no contact).
4. **Contact.** The contact point is the surface point closest to the first penetrating texels' mean,
   the normal the face normal there; the texels within ``texel_radius`` of the surface "fire".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import trimesh

from graspmoduli.errors import InvalidPointsError
from graspmoduli.hands.sdh import FINGERS, SDH, load_sdh
from graspmoduli.sensing.touch import TouchResult, check_rays

__all__ = ["HandContact", "HandTouchResult", "SDHTouch", "palm_frame_along"]

#: q index of each SDH finger's proximal joint (its distal joint is the next)
PROXIMAL_JOINT = {"F1": 1, "F2": 3, "F3": 5}


def palm_frame_along(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``(4, 4)`` T_world_palm with palm +z along ``direction`` and palm +x as near world +z as possible."""
    z = np.asarray(direction, dtype=float)
    z = z / np.linalg.norm(z)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = ref - ref.dot(z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, origin
    return T


@dataclass(frozen=True)
class HandContact:
    """One pad contact: world point and outward normal, the pad, the texels that fired (index j*6+i)."""

    point: np.ndarray
    normal: np.ndarray
    finger: str
    pad: str
    texels: tuple[int, ...]


@dataclass(frozen=True, eq=False)
class HandTouchResult(TouchResult):
    """:class:`TouchResult` (first contact per touch) plus every pad contact and the final hand pose.

    Attributes:
        touches: per touch, the list of its :class:`HandContact`.
        q: ``(K, 7)`` final joint angles.
        T_world_palm: ``(K, 4, 4)`` final palm poses.
    """

    touches: tuple[tuple[HandContact, ...], ...] = ()
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    T_world_palm: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))

    @property
    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """``((C, 3), (C, 3))`` all pad contacts of all touches."""
        pts = [c.point for t in self.touches for c in t]
        nrm = [c.normal for t in self.touches for c in t]
        if not pts:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.array(pts), np.array(nrm)


@dataclass
class SDHTouch:
    """Touch by closing SDH fingers (see the module docstring).

    Attributes:
        fingers: which fingers close (``"F1"``, ``"F2"`` thumb, ``"F3"``).
        preshape_knuckle: rotation axis angle of the preshape (π/3: the three fingers point at the palm
            centre, the SDH's spherical preshape).
        preshape_flexion: (proximal, distal) angles of the open preshape, radians.
        step: proximal flexion increment, radians.
        distal_ratio: distal increment per proximal increment.
        clearance: distance kept at the end of the approach, metres.
        texel_radius: texels within this distance of the surface fire, metres.
    """

    fingers: tuple[str, ...] = ("F1", "F2", "F3")
    preshape_knuckle: float = math.pi / 3
    preshape_flexion: tuple[float, float] = (-0.5, 0.0)
    step: float = math.radians(1.5)
    distal_ratio: float = 0.6
    clearance: float = 0.004
    texel_radius: float = 0.0015
    hand: SDH | None = None

    def __post_init__(self) -> None:
        unknown = [f for f in self.fingers if f not in FINGERS]
        if unknown:
            raise InvalidPointsError(f"unknown fingers {unknown}; the SDH's are {sorted(FINGERS)}")

    def touch(self, mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray) -> HandTouchResult:
        """Execute K touches from ``(K, 3)`` start points along ``(K, 3)`` approach directions."""
        hand = self.hand or load_sdh()
        o, d = check_rays(origins, directions)
        K = o.shape[0]
        hit = np.zeros(K, dtype=bool)
        pts, nrms = np.full((K, 3), np.nan), np.full((K, 3), np.nan)
        touches, qs, palms = [], np.zeros((K, 7)), np.zeros((K, 4, 4))
        for k in range(K):
            contacts, q, T = self._one(hand, mesh, o[k], d[k])
            touches.append(tuple(contacts))
            qs[k], palms[k] = q, T
            if contacts:
                hit[k] = True
                pts[k], nrms[k] = contacts[0].point, contacts[0].normal
        return HandTouchResult(hit=hit, points=pts, normals=nrms, origins=o, directions=d,
                               touches=tuple(touches), q=qs, T_world_palm=palms)

    def _one(self, hand: SDH, mesh: trimesh.Trimesh, origin: np.ndarray, d: np.ndarray):
        q = torch.zeros(1, 7, dtype=torch.float64)
        q[0, 0] = self.preshape_knuckle
        q[0, [1, 3, 5]] = self.preshape_flexion[0]
        q[0, [2, 4, 6]] = self.preshape_flexion[1]
        T = palm_frame_along(origin, d)
        samples = hand.collision_samples(q, torch.from_numpy(T)[None])[0].numpy()
        locs, ridx, _ = mesh.ray.intersects_location(samples, np.broadcast_to(d, samples.shape).copy(),
                                                     multiple_hits=False)
        if len(ridx) == 0:
            return [], q[0].numpy(), T
        travel = np.einsum("ij,j->i", locs - samples[ridx], d).min()
        T[:3, 3] = origin + max(travel - self.clearance, 0.0) * d
        contacts, q_closed = self.close(mesh, T, q[0].numpy(), hand=hand)
        return contacts, q_closed, T

    def close(self, mesh: trimesh.Trimesh, T_world_palm: np.ndarray, q: np.ndarray, *, hand: SDH | None = None
              ) -> tuple[list[HandContact], np.ndarray]:
        """Steps 3–4 alone: from joint angles ``q`` (7,) at palm pose ``T_world_palm`` (4, 4), close each
        finger in :attr:`fingers` until a pad meets ``mesh``; returns the pad contacts and the final ``q``.

        Raises:
            InvalidPointsError: wrong shapes or non-finite values.
        """
        hand = hand or self.hand or load_sdh()
        T = np.asarray(T_world_palm, dtype=float)
        qv = np.asarray(q, dtype=float)
        if T.shape != (4, 4) or qv.shape != (hand.n_act,):
            raise InvalidPointsError(f"close needs T_world_palm (4, 4) and q ({hand.n_act},); received "
                                     f"{T.shape} and {qv.shape}")
        if not (np.isfinite(T).all() and np.isfinite(qv).all()):
            raise InvalidPointsError("close: the palm pose or q contains NaN or inf")
        Tt = torch.from_numpy(T)[None]
        qt = torch.from_numpy(qv.copy())[None]
        contacts = []
        for finger in self.fingers:
            contact, qt = self._close(hand, mesh, finger, qt, Tt)
            if contact is not None:
                contacts.append(contact)
        return contacts, qt[0].numpy()

    def _close(self, hand: SDH, mesh: trimesh.Trimesh, finger: str, q: torch.Tensor, Tt: torch.Tensor):
        prox_link, dist_link = FINGERS[finger]
        pads = [p for p in hand.pads if p.name.startswith(finger)]
        j = PROXIMAL_JOINT[finger]
        q = q.clone()
        body = torch.cat([hand.collision_points[prox_link], hand.collision_points[dist_link]])
        n_prox = hand.collision_points[prox_link].shape[0]
        while q[0, j] + self.step <= hand.upper[j]:
            q[0, j] += self.step
            q[0, j + 1] = torch.clamp(q[0, j + 1] + self.distal_ratio * self.step, max=float(hand.upper[j + 1]))
            frames = hand.frames(q, Tt)
            tex = hand.texels(None, frames=frames)
            for pad in pads:
                p_world = tex[pad.name][0][0].numpy()
                inside = mesh.contains(p_world)
                if inside.any():
                    c = p_world[inside].mean(axis=0)
                    cp, _, tri = trimesh.proximity.closest_point(mesh, c[None])
                    dist = np.abs(trimesh.proximity.signed_distance(mesh, p_world))
                    fired = tuple(int(i) for i in np.flatnonzero(inside | (dist < self.texel_radius)))
                    return HandContact(cp[0], mesh.face_normals[tri[0]].copy(), finger, pad.name, fired), q
            w_prox = hand.points(None, prox_link, body[:n_prox], frames=frames)[0].numpy()
            w_dist = hand.points(None, dist_link, body[n_prox:], frames=frames)[0].numpy()
            if mesh.contains(np.vstack([w_prox, w_dist])).any():
                return None, q  # stopped by a part of the finger that has no tactile pad
        return None, q
