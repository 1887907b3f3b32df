"""The :class:`HandGrasp` value type: a hand's grasp — palm pose, joints, contacts, normals and Q.

A hand grasp is what a user keeps and passes on: where the palm is (``T_world_palm``, with
``p_world = T_world_palm @ p_palm``), the actuated joint angles ``q`` in the hand's axis order, the pad
contacts it makes and the object's outward surface normals there (on the surface the grasp was made on),
and that surface's L1 quality Q. It is batch-aware — every tensor has a leading batch dimension B (a single
grasp has B = 1) — and it saves to and loads from ``grasp.json`` (:data:`GRASP_FORMAT`, version
:data:`GRASP_FORMAT_VERSION`).

Joint limits: a grasp for a hand of :data:`~graspmoduli.hands.registry.HANDS` must have every joint within
that hand's limits (to :data:`LIMIT_TOLERANCE`; values within it outside are put onto the limit). A grasp
outside them is refused where it enters — constructing a :class:`HandGrasp` (``from_state`` included) or
reading a ``grasp.json`` — with :class:`~graspmoduli.errors.JointLimitError`, naming the joint, its value
and the limits. The limits are read once per hand name (:func:`joint_limits`).

The optimisers work on a packed state; only the hand knows its layout
(:meth:`~graspmoduli.hands.Hand.pack_state`, :meth:`~graspmoduli.hands.Hand.split_state`):
:meth:`HandGrasp.from_state` and :meth:`HandGrasp.state` convert.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspmoduli.errors import InvalidArgumentError, JointLimitError

__all__ = ["GRASP_FORMAT", "GRASP_FORMAT_VERSION", "LIMIT_TOLERANCE", "HandGrasp", "joint_limits"]

#: the ``format`` field of a grasp.json file
GRASP_FORMAT = "graspmoduli.hand_grasp"
#: the version written; version 1 files and the earlier unversioned files (``palm_pose_9d`` + ``q``) are read
GRASP_FORMAT_VERSION = 1
#: radians: how far past a joint limit a grasp's q may be (round-off) before it is refused
LIMIT_TOLERANCE = 1e-6


def _as(x, name: str, shape: tuple[int | None, ...]) -> torch.Tensor:
    t = torch.as_tensor(x, dtype=torch.float64).detach()
    if t.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, t.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise InvalidArgumentError(f"{name} must have shape {want}; received {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise InvalidArgumentError(f"{name} contains NaN or inf")
    return t


@lru_cache(maxsize=None)
def joint_limits(hand: str) -> dict[str, tuple[float, float]] | None:
    """``{joint: (lower, upper)}`` radians of the actuated joints of the hand called ``hand`` in
    :data:`~graspmoduli.hands.registry.HANDS` (None for a hand not there); read once per name."""
    from graspmoduli.hands.registry import HANDS

    if hand not in HANDS:
        return None
    h = HANDS[hand]()
    return {j: (float(lo), float(hi)) for j, lo, hi in zip(h.actuated, h.lower.tolist(), h.upper.tolist())}


@lru_cache(maxsize=None)
def _limit_table(hand: str, joint_names: tuple[str, ...]) -> tuple[list[int], torch.Tensor, torch.Tensor] | None:
    """The columns of ``joint_names`` the hand has and their ``(lower, upper)`` as ``(n,)`` tensors."""
    limits = joint_limits(hand)
    if limits is None:
        return None
    cols = [i for i, j in enumerate(joint_names) if j in limits]
    lo = torch.tensor([limits[joint_names[i]][0] for i in cols], dtype=torch.float64)
    hi = torch.tensor([limits[joint_names[i]][1] for i in cols], dtype=torch.float64)
    return cols, lo, hi


def _within_limits(hand: str, joint_names: tuple[str, ...], q: torch.Tensor) -> torch.Tensor:
    """``q (B, n)`` float64 with values within :data:`LIMIT_TOLERANCE` past a limit put onto it; raises
    :class:`JointLimitError` for the first joint further out (joints the hand does not have are not checked)."""
    table = _limit_table(hand, joint_names)
    if table is None:
        return q
    cols, lo, hi = table
    qc = q if len(cols) == q.shape[1] else q[:, cols]
    if not bool(((qc < lo) | (qc > hi)).any()):  # the usual case: four small tensor operations
        return q
    out = (qc < lo - LIMIT_TOLERANCE) | (qc > hi + LIMIT_TOLERANCE)
    if bool(out.any()):
        b, k = (int(v) for v in torch.nonzero(out)[0])
        which = f"grasp {b} of {q.shape[0]}: " if q.shape[0] > 1 else ""
        raise JointLimitError(f"{which}joint {joint_names[cols[k]]} = {float(qc[b, k]):.4f} rad is outside the "
                              f"{hand}'s limits [{float(lo[k]):.4f}, {float(hi[k]):.4f}] rad")
    q = q.clone()
    q[:, cols] = torch.clamp(qc, lo, hi)
    return q


def _all_numbers(v: Any) -> bool:
    """Whether ``v`` is a JSON number or (nested) lists of them: not strings, not booleans, not null."""
    if isinstance(v, list):
        return all(_all_numbers(u) for u in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _joint_names(hand: str, q) -> list[str]:
    from graspmoduli.hands.registry import HANDS

    if hand in HANDS:
        return list(HANDS[hand]().actuated)
    return [f"joint_{i}" for i in range(len(q) if isinstance(q, list) else 0)]


@dataclass(frozen=True, eq=False)
class HandGrasp:
    """B grasps of one hand (B = 1 for a single grasp).

    Attributes:
        hand: the hand's name (``"sdh"``); :func:`graspmoduli.hands.load_hand` builds it.
        joint_names: the actuated joints, in the order of ``q``.
        T_world_palm: ``(B, 4, 4)`` palm poses, metres.
        q: ``(B, n_act)`` joint angles, radians.
        contacts: ``(B, K, 3)`` pad contact points, metres (world).
        normals: ``(B, K, 3)`` outward unit surface normals at the contacts, on the surface the grasp was made on.
        quality: ``(B,)`` L1 (Ferrari–Canny) quality of the contacts on that surface (0: not force closed).
        object: the object the grasp was made for (a name or a mesh path), if known.
        made_by: what made it (e.g. ``"plan"``, ``"transfer"``), if known.

    Raises:
        InvalidArgumentError: tensors of the wrong shape, or NaN / inf.
        JointLimitError: a joint more than :data:`LIMIT_TOLERANCE` outside its limits (a hand of
            :data:`~graspmoduli.hands.registry.HANDS`; the message names the joint, its value and the limits).
    """

    hand: str
    joint_names: tuple[str, ...]
    T_world_palm: torch.Tensor
    q: torch.Tensor
    contacts: torch.Tensor
    normals: torch.Tensor
    quality: torch.Tensor
    object: str | None = None
    made_by: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    #: the optimiser's packed state this grasp was made from (``(B, state_dim)``), if it was: kept so that a
    #: grasp handed back to an optimiser restarts from exactly that parameterisation (not saved)
    packed: torch.Tensor | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        T = _as(self.T_world_palm, "T_world_palm", (None, 4, 4))
        B = T.shape[0]
        q = _as(self.q, "q", (B, len(self.joint_names)))
        c = _as(self.contacts, "contacts", (B, None, 3))
        n = _as(self.normals, "normals", (B, c.shape[1], 3))
        Q = _as(self.quality, "quality", (B,))
        q = _within_limits(self.hand, tuple(self.joint_names), q)
        for name, v in (("T_world_palm", T), ("q", q), ("contacts", c), ("normals", n), ("quality", Q)):
            object.__setattr__(self, name, v)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))

    # ------------------------------------------------------------------ batch
    def __len__(self) -> int:
        return self.T_world_palm.shape[0]

    def __getitem__(self, i: int | slice | torch.Tensor) -> HandGrasp:
        """Grasp ``i`` (an int gives a one-grasp batch) or a sub-batch."""
        rows = slice(i, i + 1) if isinstance(i, int) else i
        if isinstance(i, int) and not -len(self) <= i < len(self):
            raise IndexError(f"grasp {i} of a batch of {len(self)}")
        return HandGrasp(self.hand, self.joint_names, self.T_world_palm[rows], self.q[rows], self.contacts[rows],
                         self.normals[rows], self.quality[rows], self.object, self.made_by, dict(self.extra),
                         None if self.packed is None else self.packed[rows])

    @classmethod
    def concat(cls, grasps: Sequence[HandGrasp], *, object: str | None = None,
               made_by: str | None = None) -> HandGrasp:
        """One batch of the grasps (all of one hand, with its joints), in order; ``object``, ``made_by`` (unless
        given) and ``extra`` are the first grasp's.

        Raises:
            InvalidArgumentError: no grasps, or grasps of different hands.
        """
        if not grasps:
            raise InvalidArgumentError("concat needs at least one grasp")
        g0 = grasps[0]
        if any(g.hand != g0.hand or g.joint_names != g0.joint_names for g in grasps):
            raise InvalidArgumentError(f"concat needs grasps of one hand; received {sorted({g.hand for g in grasps})}")
        packed = None if any(g.packed is None for g in grasps) else torch.cat([g.packed for g in grasps])
        return cls(g0.hand, g0.joint_names, torch.cat([g.T_world_palm for g in grasps]),
                   torch.cat([g.q for g in grasps]), torch.cat([g.contacts for g in grasps]),
                   torch.cat([g.normals for g in grasps]), torch.cat([g.quality for g in grasps]),
                   g0.object if object is None else object, g0.made_by if made_by is None else made_by,
                   dict(g0.extra), packed)

    # ------------------------------------------------------------------ the packed state
    @classmethod
    def from_state(cls, hand, x: torch.Tensor, contacts: torch.Tensor, normals: torch.Tensor, quality,
                   **kw) -> HandGrasp:
        """From packed states ``x (B, hand.state_dim)`` of ``hand`` (a :class:`~graspmoduli.hands.Hand`)."""
        x = x.detach()
        T, q = hand.split_state(x)
        return cls(hand.name, hand.actuated, T, q, contacts.detach(), normals.detach(),
                   torch.as_tensor(np.asarray(quality, dtype=float).reshape(-1)), packed=x.clone(), **kw)

    def state(self, hand) -> torch.Tensor:
        """``(B, hand.state_dim)`` packed states for the optimisers of ``hand`` (which must be this grasp's): the
        state it was made from when known, else packed from ``T_world_palm`` and ``q``."""
        self.check_hand(hand)
        if self.packed is not None:
            return self.packed.clone()
        return hand.pack_state(self.T_world_palm, self.q)

    def check_hand(self, hand) -> None:
        """Raise :class:`InvalidArgumentError` unless ``hand`` is this grasp's hand, with its joints."""
        if hand.name != self.hand or tuple(hand.actuated) != self.joint_names:
            raise InvalidArgumentError(f"this grasp is for hand {self.hand!r} (joints {list(self.joint_names)}); "
                                       f"received hand {hand.name!r}")

    # ------------------------------------------------------------------ grasp.json
    def to_json(self, i: int = 0) -> dict[str, Any]:
        """The ``grasp.json`` record of grasp ``i``."""
        g = self[i]
        return {
            "format": GRASP_FORMAT,
            "format_version": GRASP_FORMAT_VERSION,
            "hand": self.hand,
            "actuated_joints": list(self.joint_names),
            "q": g.q[0].tolist(),
            "T_world_palm": g.T_world_palm[0].tolist(),
            "contacts": g.contacts[0].tolist(),
            "normals": g.normals[0].tolist(),
            "quality": float(g.quality[0]),
            "object": self.object,
            "made_by": self.made_by,
            **self.extra,
            "units": {"positions": "m", "angles": "rad"},
        }

    def save(self, path: str | Path, i: int = 0) -> Path:
        """Write grasp ``i`` as ``grasp.json`` (written to a temporary file and renamed: never half a file)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_json(i), indent=2) + "\n")
        tmp.replace(path)
        return path

    @classmethod
    def from_json(cls, rec: Any, *, where: str = "grasp record") -> HandGrasp:
        """Parse a ``grasp.json`` record (this format, or the earlier unversioned one).

        Raises:
            InvalidArgumentError: not a JSON object, values that are not JSON numbers, wrong sizes, NaN / inf.
            JointLimitError: a joint outside its hand's limits (the message starts with ``where``).
        """
        if not isinstance(rec, dict):
            raise InvalidArgumentError(f"{where} must be a JSON object; received a JSON {type(rec).__name__}")
        version = rec.get("format_version", 0)
        if version not in (0, GRASP_FORMAT_VERSION):
            raise InvalidArgumentError(f"{where} has format version {version!r}; this graspmoduli reads versions "
                                       f"0 and {GRASP_FORMAT_VERSION}")
        hand, joints = rec.get("hand"), rec.get("actuated_joints")
        if not isinstance(hand, str):
            raise InvalidArgumentError(f"{where} needs 'hand' (a name); received {hand!r}")
        if joints is None:  # files without the joint names: the named hand's, or by position
            joints = _joint_names(hand, rec.get("q"))
        if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
            raise InvalidArgumentError(f"{where}: 'actuated_joints' must be a list of joint names")

        def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
            v = rec.get(key, [])
            if not _all_numbers(v):  # "1.5" or true would pass np.asarray(dtype=float)
                raise InvalidArgumentError(f"{where}: {key!r} must be numbers; received {v!r:.60}")
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError) as exc:  # ragged lists
                raise InvalidArgumentError(f"{where}: {key!r} must be numbers; received {v!r:.60}") from exc
            if a.shape != shape and not (key in ("contacts", "normals") and a.size == 0):
                raise InvalidArgumentError(f"{where}: {key!r} must have shape {shape}; received {a.shape}")
            if not np.isfinite(a).all():
                raise InvalidArgumentError(f"{where}: {key!r} contains NaN or inf")
            return a

        q = arr("q", (len(joints),))
        if version == 0 and "T_world_palm" not in rec:
            from graspmoduli.hands.hand import palm_pose_to_matrix

            T = palm_pose_to_matrix(torch.from_numpy(arr("palm_pose_9d", (9,)))[None])[0].numpy()
        else:
            T = arr("T_world_palm", (4, 4))
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
            raise InvalidArgumentError(f"{where}: 'T_world_palm' is not a rigid transform (rotation part not orthonormal)")
        c, n = (np.asarray(rec.get(k) or [], dtype=float) if _all_numbers(rec.get(k) or []) else None
                for k in ("contacts", "normals"))
        if (c is None or n is None or c.shape != n.shape or (c.size and (c.ndim != 2 or c.shape[1] != 3))
                or not (np.isfinite(c).all() and np.isfinite(n).all())):
            raise InvalidArgumentError(f"{where}: 'contacts' and 'normals' must be lists of finite [x, y, z] points, "
                                       "of equal length")
        c, n = c.reshape(-1, 3), n.reshape(-1, 3)
        quality = rec.get("quality", 0.0)
        if not _all_numbers(quality) or isinstance(quality, list) or not math.isfinite(quality):
            raise InvalidArgumentError(f"{where}: 'quality' must be a number; received {quality!r}")
        known = {"format", "format_version", "hand", "actuated_joints", "q", "T_world_palm", "palm_pose_9d", "contacts",
                 "normals", "quality", "object", "made_by", "units"}
        try:
            return cls(hand, tuple(joints), torch.from_numpy(T)[None], torch.from_numpy(q)[None],
                       torch.from_numpy(c)[None], torch.from_numpy(n)[None], torch.tensor([float(quality)]),
                       rec.get("object"), rec.get("made_by"), {k: v for k, v in rec.items() if k not in known})
        except JointLimitError as exc:
            raise JointLimitError(f"{where}: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> HandGrasp:
        """Read a ``grasp.json`` written by :meth:`save` (or by an earlier graspmoduli).

        Raises:
            InvalidArgumentError: an unreadable file, not a grasp record (e.g. a JSON list), values that are not
                numbers (strings included), wrong sizes or non-finite values.
            JointLimitError: a joint outside its hand's limits.
        """
        try:
            rec = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise InvalidArgumentError(f"cannot read grasp file {str(path)!r}: {exc}") from exc
        return cls.from_json(rec, where=f"grasp file {str(path)!r}")
