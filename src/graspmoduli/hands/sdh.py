"""The Schunk Dexterous Hand SDH-2: the model, its fingers, tactile pads, collision samples, eigengrasps.

``q`` follows SDHLibrary's axis order (:data:`~graspmoduli.hands.sdh_model.ACTUATED_JOINTS`):
``[a0 rotation of F1/F3 (coupled, opposite ways), a1 F1 proximal, a2 F1 distal, a3 thumb proximal,
a4 thumb distal, a5 F3 proximal, a6 F3 distal]`` in radians; positive flexion closes a finger.

Tactile pads (DSA matrices 0..5: F1 proximal, F1 distal, thumb proximal, thumb distal, F3 proximal,
F3 distal): proximal 6 x 14 texels, distal 6 x 13, pitch 3.4 mm, laid out as in Kiechle's
``forwardKinematics.cpp`` re-expressed in the URDF link frames (reference §4.2): row j = 0 is the row
nearest the tip, column i runs toward +y; texel index = j * 6 + i.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import numpy as np
import torch

from graspmoduli._resources import data_path
from graspmoduli.hands.hand import GraspType, Hand
from graspmoduli.hands.sdh_model import ACTUATED_JOINTS

__all__ = ["FINGERS", "GRASP_TYPES", "PADS", "SDH", "Pad", "load_sdh"]

#: finger -> (proximal link, distal link); F1 and F3 share the rotation axis, F2 is the thumb
FINGERS: dict[str, tuple[str, str]] = {
    "F1": ("sdh_finger_22_link", "sdh_finger_23_link"),
    "F2": ("sdh_thumb_2_link", "sdh_thumb_3_link"),
    "F3": ("sdh_finger_12_link", "sdh_finger_13_link"),
}
TIP = (0.0, 0.0, 0.0685)  # fingertip in the distal link frame (SDHLibrary l2 = 68.5 mm)
PITCH = 0.0034
DISTAL_RADIUS = 0.058  # Kiechle's R (Haase: 60 mm); see models/sdh/README.md


def _proximal_texels() -> tuple[np.ndarray, np.ndarray]:
    j, i = np.meshgrid(np.arange(14), np.arange(6), indexing="ij")
    p = np.stack([np.full(j.shape, 0.0154), PITCH * i - 0.0085, 0.0658 - PITCH * j], axis=-1).reshape(-1, 3)
    return p, np.tile([1.0, 0.0, 0.0], (p.shape[0], 1))


def _distal_texels(R: float = DISTAL_RADIUS) -> tuple[np.ndarray, np.ndarray]:
    pts, nrm = [], []
    for j in range(13):
        for i in range(6):
            y = PITCH * i - 0.0085
            if j >= 9:  # planar rows
                pts.append((0.0148, y, 0.06325 - PITCH * j))
                nrm.append((1.0, 0.0, 0.0))
            else:  # curved rows toward the tip
                phi = (8.5 - j) * PITCH / R
                pts.append((0.0148 - R * (1 - math.cos(phi)), y, 0.03435 + R * math.sin(phi)))
                nrm.append((math.cos(phi), 0.0, math.sin(phi)))
    return np.array(pts), np.array(nrm)


@dataclass(frozen=True, eq=False)
class Pad:
    """A tactile matrix: its link, texel centres and outward normals in that link's frame."""

    name: str
    link: str
    shape: tuple[int, int]  # (rows, columns)
    points: torch.Tensor  # (n, 3) link frame, metres
    normals: torch.Tensor  # (n, 3)


def _pads() -> tuple[Pad, ...]:
    pp, pn = _proximal_texels()
    dp, dn = _distal_texels()
    out = []
    for f in ("F1", "F2", "F3"):
        prox, dist = FINGERS[f]
        out.append(Pad(f"{f}_proximal", prox, (14, 6), torch.from_numpy(pp), torch.from_numpy(pn)))
        out.append(Pad(f"{f}_distal", dist, (13, 6), torch.from_numpy(dp), torch.from_numpy(dn)))
    return tuple(out)


PADS: tuple[Pad, ...] = _pads()


def _texels_at(row: int, pad: str, fingers=("F1", "F2", "F3")) -> dict[str, tuple[str, int]]:
    """Each finger's ``pad`` (``"proximal"`` / ``"distal"``) texel at ``row``, column 2 (the middle)."""
    return {f: (f"{f}_{pad}", row * 6 + 2) for f in fingers}


#: the SDH's grasp types (:class:`~graspmoduli.hands.hand.GraspType`), in the planner's order
GRASP_TYPES: dict[str, GraspType] = {t.name: t for t in (
    GraspType("three_finger", "three fingers, each on the flat middle of its distal pad", _texels_at(10, "distal")),
    GraspType("precision", "three fingertips: the curved distal pads 18 deg short of the tips",
              _texels_at(3, "distal")),
    GraspType("power", "three fingers on the middle of their proximal pads, the object close to the palm",
              _texels_at(7, "proximal")),
    GraspType("pinch", "two fingertips, F1 and F3 turned to face each other; the thumb folded back out of the way",
              _texels_at(3, "distal", ("F1", "F3")), {0: math.pi / 2, 3: -math.pi / 2, 4: 0.0}),
)}


class SDH(Hand):
    """The SDH-2 as a :class:`Hand`, with pads, fingertips, collision samples and eigengrasps.

    Args:
        collision_spacing: approximate spacing (metres) of the collision sample points on each link.
    """

    def __init__(self, *, collision_spacing: float = 0.006, dtype: torch.dtype = torch.float64) -> None:
        super().__init__(data_path("models/sdh/sdh.urdf").read_text(), ACTUATED_JOINTS, name="sdh", dtype=dtype,
                         collision_spacing=collision_spacing)
        self.pads = PADS
        # GraspIt!'s three SDH eigengrasps as joint-space directions: spread, proximal, distal
        E = torch.zeros(3, 7, dtype=dtype)
        E[0, 0] = 1.0
        E[1, [1, 3, 5]] = 1.0 / math.sqrt(3)
        E[2, [2, 4, 6]] = 1.0 / math.sqrt(3)
        self.register_buffer("eigengrasps", E)
        self.register_buffer("eigengrasp_origin", torch.tensor([math.pi / 3, 0, 0, 0, 0, 0, 0], dtype=dtype))

    #: the fingers, in contact order; each finger's pads are ``{finger}_proximal`` and ``{finger}_distal``
    fingers: ClassVar[tuple[str, ...]] = ("F1", "F2", "F3")
    #: the contact point of each finger: the middle of the distal pad's planar part (row 10, column 2)
    default_contact_texels: ClassVar[dict[str, tuple[str, int]]] = dict(GRASP_TYPES["three_finger"].contact_texels)
    #: the grasp types the planner searches (:data:`GRASP_TYPES`)
    grasp_types: ClassVar[dict[str, GraspType]] = GRASP_TYPES
    #: the planner's sampling box: palm distance from the object's centre (metres) and eigengrasp amplitudes
    #: (spread, proximal, distal; radians along :attr:`eigengrasps`)
    approach_distance: ClassVar[tuple[float, float]] = (0.10, 0.20)
    #: metres: the farthest sampled palm is at least this beyond the object's radius (its farthest surface point
    #: from the centre of mass), so that a tall object is reached from above with the fingers at full length
    approach_standoff: ClassVar[float] = 0.15
    eigengrasp_bounds: ClassVar[tuple[tuple[float, ...], tuple[float, ...]]] = ((-0.8, -0.3, -0.3), (0.8, 1.2, 1.2))

    def finger_pads(self, finger: str) -> tuple[str, str]:
        """The pads of one finger (proximal, distal)."""
        return f"{finger}_proximal", f"{finger}_distal"

    def fingertips(self, q, T_world_palm=None, *, limits: str = "clamp") -> torch.Tensor:
        """``(B, 3, 3)`` fingertip positions of F1, F2, F3."""
        T = self.frames(q, T_world_palm, limits=limits)
        tip = torch.tensor([TIP], dtype=T.dtype)
        return torch.cat([self.points(None, FINGERS[f][1], tip, frames=T) for f in ("F1", "F2", "F3")], dim=1)

    def texels(self, q, T_world_palm=None, *, limits: str = "clamp", frames: torch.Tensor | None = None
               ) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        """``{pad: ((B, n, 3) centres, (B, n, 3) outward normals)}`` in the world frame (from ``frames``
        of :meth:`frames` when given, to avoid a second forward-kinematics pass)."""
        T = self.frames(q, T_world_palm, limits=limits) if frames is None else frames
        out = {}
        for pad in self.pads:
            Tl = T[self.link_index(pad.link)]
            R = Tl[:, :3, :3]
            out[pad.name] = (pad.points.to(T) @ R.transpose(-1, -2) + Tl[:, None, :3, 3],
                             pad.normals.to(T) @ R.transpose(-1, -2))
        return out

    def from_eigengrasps(self, amplitudes: torch.Tensor) -> torch.Tensor:
        """``(B, 3)`` eigengrasp amplitudes (spread, proximal, distal) → ``(B, 7)`` joints (clamped to limits)."""
        q = self.eigengrasp_origin + amplitudes @ self.eigengrasps
        return torch.maximum(torch.minimum(q, self.upper), self.lower)


@lru_cache(maxsize=1)
def load_sdh() -> SDH:
    """The SDH-2 hand (built once per process)."""
    return SDH()
