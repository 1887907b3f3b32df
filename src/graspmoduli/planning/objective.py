"""The hand-grasp objective on an implicit surface, differentiable in the palm pose and the joints.

Unknowns: the hand's packed state ``x = [palm pose (9: translation, 6-D rotation), q (n_act)]`` per batch
element (:meth:`~graspmoduli.hands.Hand.pack_state`). With the surface
S = {f = 0} (f < 0 inside) and the first-order distance ``d(p) = f(p) / |∇f(p)|`` (metres):

* **contact residuals** ``d(c_k)`` of one chosen texel per finger (the contact points ``c_k``, on the pads);
* **normal opposition** ``1 + n_pad,k · n_S(c_k)`` (0 when the pad faces the surface);
* **penetration** ``relu(-d(p))`` of every hand collision sample p, into the object and below the
  table plane z = ``table_height`` (built-in objects stand on it; None: no table);
* **joint limits**: the kinematics (contacts, pad normals, collision samples) see the joints clamped onto
  the hand's limits (:meth:`~graspmoduli.hands.Hand.clamp_q`), and the hand's smooth penalty of the
  unclamped joints pulls a joint past a limit back to it;
* **quality**: the signed L1 quality of the contacts c_k with the surface normals n_S(c_k), the centre of
  mass and torque radius of the shape.

    E = Σ_k d(c_k)² / σ² + w_n Σ_k (1 + n_pad·n_S)² + Σ_p relu(-d(p))² / σ² + w_l · limits
        − w_q · Q_signed + w_m · relu(Q_margin − Q_signed)²

(the last term keeps the grasp away from losing force closure while the shape deforms)

**The GP's uncertainty** (surfaces with a posterior ``variance``, e.g. a GP or a path between GPs). The
positional spread of the surface along its normal, ``σ_d(p) = √v(p) / |∇m(p)|`` (metres; v the posterior
variance of f), enters two ways:

* ``w_spread · Σ_k (σ_d(c_k) / σ)²``: contacts are drawn to where the surface is known (observed or touched);
  its gradient is exact (∇σ_d from ∇v and the Hessian of m);
* the hand is kept clear of the region the surface may occupy: the penetration uses the clearance
  ``d(p) − κ σ_d(p)`` (the level set m − κ√v, to first order), with σ_d at each collision sample taken as a
  constant of the step (a value shift; its slope is the mean's).

With ``w_spread = κ = 0`` (the default) the objective is the mean shape's, term for term.

**Felt contacts** (``anchors``): where a touch felt the real surface under a finger's pad, ``w_anchor · Σ_k |c_k −
a_k|² / σ²`` keeps that finger's contact at the felt point ``a_k`` (fingers without an anchor: NaN, no term).

Within the limits E is the plain energy (the penalty is 0 and the clamp the identity). Beyond them E(x) =
E_kin(clamp(q)) + w_l · penalty(q): continuous, with a gradient that points back onto the limits in each
joint past one, so a box-constrained minimum of the plain energy is a local minimum of E and the
optimisers (:func:`~graspmoduli.planning.minimize`) need no bounds of their own; they return
:meth:`~graspmoduli.hands.Hand.project_state` of where they stop, which has the same kinematics and no penalty.

with σ = 2 mm by default. :class:`~graspmoduli.surfaces.geometry.SurfaceDistance` makes d and n_S differentiable in the points through the
surface's own gradient and Hessian, so ∂E/∂x is exact: the quality and the opposition terms see how the
surface normals turn as the contacts move, and d's gradient includes the change of |∇f|.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli._threads import reproducible
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps import Grasp, l1_quality
from graspmoduli.hands.hand import Hand
from graspmoduli.surfaces.geometry import SurfaceDistance, normalised_distance, surface_functions, volume_centroid

__all__ = ["COM_RESOLUTION", "GraspTerms", "HandGraspObjective", "objective_on"]

#: grid points per axis for the centre of mass of {f < 0}
COM_RESOLUTION = 40


@dataclass(frozen=True, eq=False)
class GraspTerms:
    """The objective's terms for a batch (all ``(B,)`` unless noted)."""

    energy: torch.Tensor
    contact_residual: torch.Tensor  # max_k |d(c_k)|, metres
    penetration: torch.Tensor  # max_p relu(-d(p)), metres
    opposition: torch.Tensor  # max_k (1 + n_pad · n_S)
    signed_quality: torch.Tensor
    contacts: torch.Tensor  # (B, K, 3)
    normals: torch.Tensor  # (B, K, 3) surface normals at the contacts
    clearance: torch.Tensor | None = None  # (B, P) signed clearance d of each checked collision sample, metres
    spread: torch.Tensor | None = None  # (B, K) the surface's positional spread σ_d at the contacts, metres

    def select(self, rows) -> GraspTerms:
        """The terms of batch elements ``rows`` (an index, a slice, a LongTensor or a bool mask)."""
        rows = slice(rows, rows + 1) if isinstance(rows, int) else rows
        return GraspTerms(*(None if v is None else v[rows] for v in
                            (self.energy, self.contact_residual, self.penetration, self.opposition,
                             self.signed_quality, self.contacts, self.normals, self.clearance, self.spread)))


class HandGraspObjective:
    """E(x) for a hand on one implicit surface (see the module docstring).

    Args:
        hand: the hand (a :class:`~graspmoduli.hands.Hand` with pads and collision samples, e.g. the SDH).
        surface: the implicit surface (anything with ``value``/``gradient``, ideally
            ``value_gradient_hessian``), or a bare ``x -> (f, ∇f)`` callable on ``(..., 3)`` world points.
        center_of_mass: ``(3,)`` z of the shape; ``torque_radius``: its ρ.
        contact_texels: ``{finger: (pad name, texel index)}`` — the pad point that makes each contact;
            or a list of B such dicts, one per batch element (the same fingers in each), for batches
            ``x (B, state_dim)`` of exactly that size.
        mu, n_edges: the quality's friction model.
        torsion: soft-contact torsion length γ (metres) of the pads (the SDH's pads are 20 mm wide
            elastic matrices, not points); None for hard point contacts.
        table_height: z of the table plane the hand must stay above (None: no table).
        sigma: length scale of the residuals (metres).
        w_normal, w_limits, w_quality: weights.
        q_margin, w_margin: the quality margin and the weight of falling below it.
        w_spread: weight of the contacts' spread σ_d (0: off). kappa: the clearance's κ (0: off). Both need a
            surface with ``variance`` and ``variance_gradient``.
        anchors: ``(B or 1, K, 3)`` world points the contacts are held to (NaN rows: none), with weight
            ``w_anchor``; None: no such term.
    """

    def __init__(self, hand: Hand, surface, center_of_mass: torch.Tensor, torque_radius: float,
                 contact_texels: dict[str, tuple[str, int]], *, mu: float = 0.5, n_edges: int = 8,
                 torsion: float | None = 0.005, table_height: float | None = 0.0, sigma: float = 0.002,
                 w_normal: float = 1.0, w_limits: float = 100.0, w_quality: float = 10.0,
                 q_margin: float = 0.02, w_margin: float = 0.0, w_spread: float = 0.0, kappa: float = 0.0,
                 anchors: torch.Tensor | None = None, w_anchor: float = 0.0) -> None:
        self.hand = hand
        if not (np.isfinite(w_anchor) and w_anchor >= 0):
            raise InvalidArgumentError(f"w_anchor must be a finite number >= 0; received {w_anchor!r}")
        self.w_anchor = float(w_anchor)
        self.anchors = None
        if anchors is not None:
            a = torch.as_tensor(anchors, dtype=torch.float64)
            if a.ndim != 3 or a.shape[1:] != (len(contact_texels if isinstance(contact_texels, dict)
                                                   else contact_texels[0]), 3):
                raise InvalidArgumentError(f"anchors must have shape (B, K, 3), one point per finger in contact; "
                                           f"received {tuple(a.shape)}")
            self.anchors = a if self.w_anchor else None
        self.vg, self.fgh = surface_functions(surface)
        for name, v in (("w_spread", w_spread), ("kappa", kappa)):
            if not (np.isfinite(v) and v >= 0):
                raise InvalidArgumentError(f"{name} must be a finite number >= 0; received {v!r}")
        self.w_spread, self.kappa = float(w_spread), float(kappa)
        self._var = None
        if self.w_spread or self.kappa:
            if not (hasattr(surface, "variance") and hasattr(surface, "variance_gradient")):
                raise InvalidArgumentError("w_spread and kappa need a surface with a posterior variance (a GP "
                                           f"surface or a path between GPs); received {type(surface).__name__}")
            self._var = surface
        self.z, self.rho = center_of_mass.detach(), float(torque_radius)
        self.mu, self.n_edges, self.torsion, self.sigma = mu, n_edges, torsion, sigma
        self.table_height = table_height
        self.w_normal, self.w_limits, self.w_quality = w_normal, w_limits, w_quality
        self.q_margin, self.w_margin = q_margin, w_margin
        self.active: torch.Tensor | None = None  # collision samples checked for penetration (None: all)
        self._all_samples = (  # every collision sample: (P,) frame index, (P, 3) position in its link frame
            torch.cat([torch.full((p.shape[0],), hand.link_index(link), dtype=torch.long)
                       for link, p in hand.collision_points.items()]),
            torch.cat(list(hand.collision_points.values())))
        self._set_texels(contact_texels)

    def _set_texels(self, contact_texels) -> None:
        hand = self.hand
        pads = {p.name: p for p in hand.pads}
        if isinstance(contact_texels, dict):
            self.contact_texels = dict(contact_texels)
            self._pts = [(pads[name].link, pads[name].points[i], pads[name].normals[i])
                         for name, i in self.contact_texels.values()]
            self._pts_b = None
        else:  # one texel set per batch element: per finger (link frame indices (B,), points (B, 3), normals (B, 3))
            sets = [dict(c) for c in contact_texels]
            if not sets or any(list(c) != list(sets[0]) for c in sets):
                raise InvalidArgumentError("per-element contact_texels must be a non-empty list of dicts over the same "
                                           f"fingers; received {contact_texels!r}")
            self.contact_texels = sets
            self._pts = None
            self._pts_b = [(torch.tensor([hand.link_index(pads[c[f][0]].link) for c in sets]),
                            torch.stack([pads[c[f][0]].points[c[f][1]] for c in sets]),
                            torch.stack([pads[c[f][0]].normals[c[f][1]] for c in sets])) for f in sets[0]]

    def with_texels(self, contact_texels) -> HandGraspObjective:
        """A shallow copy on the same surface, centre of mass and weights with other ``contact_texels`` (one dict,
        or one per batch element, as in the constructor); ``active`` samples are shared until changed."""
        sub = copy.copy(self)
        sub._set_texels(contact_texels)
        return sub

    @property
    def per_element(self) -> bool:
        """Whether this objective holds data of each batch element (texels or anchors): it then evaluates exactly its
        batch size, never a concatenation of two batches."""
        return self._pts_b is not None or (self.anchors is not None and self.anchors.shape[0] > 1)

    def subset(self, rows: torch.Tensor) -> HandGraspObjective:
        """A shallow copy for the batch elements ``rows`` (LongTensor): per-element texels are indexed, and
        ``sigma`` and the checked samples (``active``) can be changed on the copy without touching this one."""
        sub = copy.copy(self)
        if self.anchors is not None and self.anchors.shape[0] > 1:
            sub.anchors = self.anchors[rows]
        if self._pts_b is not None:
            sub.contact_texels = [self.contact_texels[int(i)] for i in rows]
            sub._pts_b = [(li[rows], p[rows], n[rows]) for li, p, n in self._pts_b]
        return sub

    @reproducible
    def restrict_to_near(self, x: torch.Tensor, margin: float = 0.01) -> int:
        """Check penetration only on collision samples within ``margin`` (metres) of the surface or the
        table at ``x`` (any batch element) from now on — a local optimisation moves the hand far less.
        Returns the number of samples kept."""
        T_palm, q = self.split(x)
        with torch.no_grad():
            samples = self.hand.collision_samples(self.hand.clamp_q(q), T_palm, limits="ignore")
            f, g = self.fgh(samples, hessian=False)
            d = normalised_distance(f, g)[0]
            if self.kappa:
                d = d - self.kappa * self._spread(samples, g)
            if self.table_height is not None:  # the table is an obstacle too
                d = torch.minimum(d, samples[..., 2] - self.table_height)
        return self.restrict_by_clearance(d, margin)

    def restrict_by_clearance(self, clearance: torch.Tensor, margin: float) -> int:
        """As :meth:`restrict_to_near`, from known clearances ``(B, P)`` of every collision sample (e.g. the
        ``clearance`` of :meth:`terms` evaluated with no restriction). Returns the number of samples kept."""
        n = self._all_samples[0].numel()
        if clearance.shape[-1] != n:
            raise InvalidArgumentError(f"clearance must have one value per collision sample ({n}); "
                                       f"received shape {tuple(clearance.shape)}")
        self.active = (clearance.reshape(-1, n) < margin).any(0)
        return int(self.active.sum())

    def _spread(self, p: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """σ_d = √v / |∇m| at points ``p (..., 3)`` with mean gradients ``g`` (values only)."""
        v = self._var.variance(p).clamp_min(0.0)
        return v.sqrt() / torch.linalg.norm(g, dim=-1).clamp_min(1e-12)

    def _contact_spread(self, c: torch.Tensor, g: torch.Tensor, H: torch.Tensor | None) -> torch.Tensor:
        """``(B, K)`` σ_d at the contacts, with its exact gradient in ``c`` when ``H`` (the Hessians) is given:
        ∇σ_d = ∇v / (2 √v |∇m|) − √v H ∇m / |∇m|³, applied as a first-order term around the detached
        contacts (the value is exact)."""
        c0 = c.detach()
        with torch.no_grad():
            v = self._var.variance(c0).clamp_min(1e-30)
            gn = torch.linalg.norm(g, dim=-1).clamp_min(1e-12)
            sd = v.sqrt() / gn
            if H is None or not c.requires_grad:
                return sd
            dv = self._var.variance_gradient(c0)
            Hg = (H @ g.unsqueeze(-1)).squeeze(-1)
            dsd = dv / (2 * v.sqrt() * gn).unsqueeze(-1) - (v.sqrt() / gn**3).unsqueeze(-1) * Hg
        return sd + ((c - c0) * dsd).sum(-1)

    def _sample_table(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(P,)`` frame index and ``(P, 3)`` link-frame position of each checked collision sample."""
        links, local = self._all_samples
        if self.active is None:
            return links, local
        key = (self.active, self.active._version)  # the selection, kept until active is replaced or changed
        cached = getattr(self, "_table", None)
        if cached is None or cached[0] is not key[0] or cached[1] != key[1]:
            cached = (*key, links[self.active], local[self.active])
            self._table = cached
        return cached[2], cached[3]

    def _samples(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, P, 3)`` world positions of the checked collision samples (one gather over the link frames)."""
        links, local = self._sample_table()
        T = frames[links]  # (P, B, 4, 4)
        return (torch.einsum("pbij,pj->bpi", T[..., :3, :3], local.to(T)) + T[..., :3, 3].transpose(0, 1))

    def split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, hand.state_dim)`` packed states → ``(B, 4, 4)`` T_world_palm and ``(B, n_act)`` q."""
        return self.hand.split_state(x)

    def _contacts(self, x: torch.Tensor, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, K, 3)`` contact points and pad normals (world) of the contact texels."""
        cs, nps = [], []
        if self._pts_b is None:
            for link, p, n in self._pts:
                Tl = frames[self.hand.link_index(link)]
                cs.append(Tl[:, :3, :3] @ p.to(Tl) + Tl[:, :3, 3])
                nps.append(Tl[:, :3, :3] @ n.to(Tl))
        else:
            B = x.shape[0]
            if self._pts_b[0][0].shape[0] != B:
                raise InvalidArgumentError(f"this objective has contact texels for {self._pts_b[0][0].shape[0]} batch "
                                           f"elements; received x of shape {tuple(x.shape)}")
            rows = torch.arange(B)
            for li, p, n in self._pts_b:
                Tl = frames[li, rows]  # (B, 4, 4): each element's own pad link
                cs.append((Tl[:, :3, :3] @ p.to(Tl).unsqueeze(-1)).squeeze(-1) + Tl[:, :3, 3])
                nps.append((Tl[:, :3, :3] @ n.to(Tl).unsqueeze(-1)).squeeze(-1))
        return torch.stack(cs, dim=1), torch.stack(nps, dim=1)

    def _geometry(self, x: torch.Tensor):
        """Contacts, pad normals, contact distances, surface normals and penetrations at ``x``.

        Returns ``(q, c, d_c, n_s, opp, pen, clear, pen_sq)``: ``pen`` and ``clear`` ``(B, P)`` are values only
        (reports); ``pen_sq (B,)`` = Σ_p pen², differentiable in x. With gradients on, the graph holds the
        contacts and only the penetrating samples — relu(−clearance)² has zero gradient at every other sample,
        so building it for all of them (hundreds per element) would only cost time — with the same value."""
        T_palm, q = self.split(x)  # q unclamped: the limit penalty's
        frames = self.hand.frames(self.hand.clamp_q(q), T_palm, limits="ignore")
        c, n_pad = self._contacts(x, frames)  # (B, K, 3)
        B, K = c.shape[:2]
        grad = torch.is_grad_enabled() and x.requires_grad
        with torch.no_grad():
            samples = self._samples(frames.detach())  # (B, P, 3)
            P = samples.shape[1]
            f, g = self.fgh(torch.cat([c.detach(), samples], dim=1), hessian=False)
            d_all, n_all, _ = normalised_distance(f, g)
            clear = d_all[:, K:]
            shift = self.kappa * self._spread(samples, g[:, K:]) if (self.kappa and P) else None
            if shift is not None:
                clear = clear - shift
            if P and self.table_height is not None:
                clear = torch.minimum(clear, samples[..., 2] - self.table_height)
            pen = torch.relu(-clear) if P else torch.zeros(B, 1, dtype=c.dtype)
            if not P:
                clear = torch.zeros(B, 1, dtype=c.dtype)
        if not grad:
            d_c, n_s = d_all[:, :K], n_all[:, :K]
            opp = 1.0 + (n_pad * n_s).sum(-1)
            spread = self._contact_spread(c, g[:, :K], None) if self._var is not None else None
            return q, c, d_c, n_s, opp, pen, clear, (pen**2).sum(-1), spread
        with torch.no_grad():  # Hessians at the contacts and at the samples inside the surface
            bi, pi = torch.nonzero(clear < 0, as_tuple=True) if P else (torch.zeros(0, dtype=torch.long),) * 2
            inside = d_all[:, K:][bi, pi] < 0
            H_pts = torch.cat([c.detach().reshape(-1, 3), samples[bi[inside], pi[inside]]])
            H = self.fgh(H_pts)[2]
            H_s = torch.zeros(bi.shape[0], 3, 3, dtype=H.dtype)
            H_s[inside] = H[B * K:]
        d_c, n_s = SurfaceDistance.apply(c, f[:, :K], g[:, :K], H[: B * K].reshape(B, K, 3, 3))
        opp = 1.0 + (n_pad * n_s).sum(-1)  # (B, K)
        pen_sq = torch.zeros(B, dtype=c.dtype)
        if bi.numel():  # the penetrating samples again, differentiable: their link frames gathered per sample
            links, local = self._sample_table()
            T = frames[links[pi], bi]  # (M, 4, 4)
            p = (T[:, :3, :3] @ local[pi].to(T).unsqueeze(-1)).squeeze(-1) + T[:, :3, 3]
            cl, _ = SurfaceDistance.apply(p, f[:, K:][bi, pi], g[:, K:][bi, pi], H_s)
            if shift is not None:
                cl = cl - shift[bi, pi]
            if self.table_height is not None:
                cl = torch.minimum(cl, p[:, 2] - self.table_height)
            pen_sq = pen_sq.index_add(0, bi, torch.relu(-cl) ** 2)
        spread = (self._contact_spread(c, g[:, :K], H[: B * K].reshape(B, K, 3, 3))
                  if self._var is not None else None)
        return q, c, d_c, n_s, opp, pen, clear, pen_sq, spread

    @reproducible
    def terms(self, x: torch.Tensor, *, with_quality: bool = True) -> GraspTerms:
        """Every term of the objective for ``x (B, state_dim)``."""
        q, c, d_c, n_s, opp, pen, clear, pen_sq, spread = self._geometry(x)
        s2 = self.sigma**2
        energy = (d_c**2).sum(-1) / s2 + self.w_normal * (opp**2).sum(-1) + pen_sq / s2
        if self.w_spread:
            energy = energy + self.w_spread * (spread**2).sum(-1) / s2
        if self.anchors is not None:
            if self.anchors.shape[0] not in (1, c.shape[0]):
                raise InvalidArgumentError(f"this objective has anchors for {self.anchors.shape[0]} batch elements; "
                                           f"received x of shape {tuple(x.shape)}")
            a = self.anchors.to(c)
            a = torch.where(torch.isfinite(a).all(-1, keepdim=True), a, c.detach())  # no anchor: no term, no slope
            energy = energy + self.w_anchor * ((c - a) ** 2).sum((-1, -2)) / s2
        energy = energy + self.w_limits * self.hand.limit_penalty(q)
        if with_quality:
            g = Grasp(c, n_s, self.z.expand(c.shape[0], 3), torque_radius=self.rho)
            qs = l1_quality(g, mu=self.mu, n_edges=self.n_edges, torsion=self.torsion, signed=True)
            energy = energy - self.w_quality * qs + self.w_margin * torch.relu(self.q_margin - qs) ** 2
        else:
            qs = torch.zeros(c.shape[0], dtype=c.dtype)
        return GraspTerms(energy, d_c.abs().amax(-1), pen.amax(-1), opp.amax(-1), qs, c, n_s, clear,
                          None if spread is None else spread.detach())

    @reproducible
    def quality(self, terms: GraspTerms) -> np.ndarray:
        """``(B,)`` the (unsigned) L1 quality of the terms' contacts under this objective's friction model."""
        B = terms.contacts.shape[0]
        g = Grasp(terms.contacts.detach(), terms.normals.detach(), self.z.expand(B, 3), torque_radius=self.rho)
        return l1_quality(g, mu=self.mu, n_edges=self.n_edges, torsion=self.torsion).detach().numpy()

    @reproducible
    def residuals(self, x: torch.Tensor, *, jacobian: bool = False):
        """The least-squares part of E as a residual vector r, ``Σ r² = E + w_q Q_signed − w_m · margin`` (Gauss–
        Newton / Levenberg–Marquardt): contacts ``d(c_k)/σ``, opposition ``√w_n (1 + n_pad·n_S)``, penetrations
        ``relu(−d(p))/σ`` and limits ``√w_l (relu(lower − q) + relu(q − upper))``.

        Default: ``(B, R)`` values, one penetration row per checked collision sample (R = 2K + P + 7).

        With ``jacobian``: ``(r (B, R'), J (B, R', state_dim))``, only the rows that can be non-zero — the 2K contact
        and opposition rows, each element's penetrating samples (zero-padded to the batch's largest count) and
        the limit rows of joints past a limit in some element — and their exact Jacobian
        ``J[b, i, j] = ∂r_{b,i} / ∂x_{b,j}`` (the other rows are 0 with a zero Jacobian, so JᵀJ and Jᵀr are
        the full vector's). The chain rule through the surface uses :class:`SurfaceDistance`'s derivatives,
        ``∂d/∂p = n − f H n / |g|²`` and ``∂n/∂p = (I − n nᵀ) H / |g|``; the points' derivatives ``∂p/∂x``
        come from one forward-mode pass of the kinematics over state_dim copies of each element, copy j with
        tangent e_j."""
        with torch.no_grad():
            return self._residuals(x, jacobian)

    def _residuals(self, x: torch.Tensor, jacobian: bool = False):
        import torch.autograd.forward_ad as fwd

        if self.w_spread or self.anchors is not None:
            raise InvalidArgumentError("the residual form has no spread or anchor term; use L-BFGS with them")
        q, c, d_c, n_s, opp, pen, clear, _, _ = self._geometry(x)
        lim = torch.relu(self.hand.lower - q) + torch.relu(q - self.hand.upper)
        if not jacobian:
            return torch.cat([d_c / self.sigma, self.w_normal**0.5 * opp, pen / self.sigma,
                              self.w_limits**0.5 * lim], dim=-1)
        B, n = x.shape
        K = c.shape[1]
        bi, pi = torch.nonzero(clear < 0, as_tuple=True)  # the penetrating samples (M), element-major
        links, local = self._sample_table()
        copies = torch.arange(B).repeat_interleave(n)  # element b's copy j is row b n + j
        with fwd.dual_level():
            xd = fwd.make_dual(x[copies], torch.eye(n, dtype=x.dtype).repeat(B, 1))
            T_palm, qd = self.split(xd)
            frames = self.hand.frames(self.hand.clamp_q(qd), T_palm, limits="ignore")  # tangent 0 past a limit
            cd, npd = self.subset(copies)._contacts(xd, frames)  # (B n, K, 3)
            T = frames[links[pi][:, None], (bi * n)[:, None] + torch.arange(n)]  # (M, n, 4, 4)
            pd = (T[..., :3, :3] @ local[pi].to(T)[:, None, :, None]).squeeze(-1) + T[..., :3, 3]  # (M, n, 3)
            dc, dn, dp = (fwd.unpack_dual(v).tangent for v in (cd, npd, pd))
            n_pad, p = fwd.unpack_dual(npd).primal[::n], fwd.unpack_dual(pd).primal[:, 0]  # (B, K, 3), (M, 3)
        dc = dc.reshape(B, n, K, 3).permute(0, 2, 3, 1)  # (B, K, 3, n): ∂c_k/∂x
        dn = dn.reshape(B, n, K, 3).permute(0, 2, 3, 1)
        dp = dp.permute(0, 2, 1)  # (M, 3, n)

        def slope(pts: torch.Tensor):
            """∂d/∂p (m, 3), n (m, 3) and ∂n/∂p (m, 3, 3) at points on or near the surface."""
            f, g, H = self.fgh(pts)
            d, nrm, gn = normalised_distance(f, g)
            Hn = (H @ nrm.unsqueeze(-1)).squeeze(-1)
            proj = torch.eye(3, dtype=pts.dtype) - nrm.unsqueeze(-1) * nrm.unsqueeze(-2)
            return nrm - (f / gn**2).unsqueeze(-1) * Hn, nrm, proj @ H / gn[:, None, None], d

        a_c, _, N_c, _ = slope(c.reshape(-1, 3))
        a_c, N_c = a_c.reshape(B, K, 3), N_c.reshape(B, K, 3, 3)
        J_d = torch.einsum("bki,bkin->bkn", a_c, dc) / self.sigma
        J_o = self.w_normal**0.5 * (torch.einsum("bki,bkin->bkn", n_s, dn)
                                    + torch.einsum("bki,bkij,bkjn->bkn", n_pad, N_c, dc))
        counts = torch.bincount(bi, minlength=B)
        width = int(counts.max()) if bi.numel() else 0
        r_p, J_p = x.new_zeros(B, width), x.new_zeros(B, width, n)
        if bi.numel():
            a_p, _, _, d_p = slope(p)
            if self.table_height is not None:  # the table is the nearer obstacle there: ∂(z − h)/∂p = e_z
                a_p = torch.where((p[:, 2] - self.table_height < d_p)[:, None], torch.tensor([0.0, 0.0, 1.0]).to(p), a_p)
            slot = torch.arange(bi.numel()) - (torch.cumsum(counts, 0) - counts)[bi]  # position within its element
            r_p[bi, slot] = pen[bi, pi] / self.sigma
            J_p[bi, slot] = -torch.einsum("mi,min->mn", a_p, dp) / self.sigma  # relu(−cl) with cl < 0
        n_act = self.hand.n_act
        past = (lim > 0).any(0)  # (n_act,) joints past a limit in some element
        sign = (q > self.hand.upper).to(x.dtype) - (q < self.hand.lower).to(x.dtype)  # (B, n_act)
        J_l = x.new_zeros(B, n_act, n)
        J_l[:, torch.arange(n_act), self.hand.joint_columns] = self.w_limits**0.5 * sign
        r = torch.cat([d_c / self.sigma, self.w_normal**0.5 * opp, r_p, self.w_limits**0.5 * lim[:, past]], dim=-1)
        return r, torch.cat([J_d, J_o, J_p, J_l[:, past]], dim=1)


@reproducible
def objective_on(hand: Hand, surface, bounds: np.ndarray, texels, grid_values: torch.Tensor | None = None,
                 **kw) -> HandGraspObjective:
    """The objective on ``surface`` with the centre of mass and torque radius of its volume {f < 0} on a
    :data:`COM_RESOLUTION`³ grid over ``bounds (2, 3)`` (``grid_values``: that grid's values, if known)."""
    z, rho = volume_centroid(surface_functions(surface)[0], bounds, COM_RESOLUTION, grid_values)
    return HandGraspObjective(hand, surface, z, rho, texels, **kw)
