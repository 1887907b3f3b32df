"""Figures (matplotlib, Agg backend): point clouds and meshes rendered with simple Lambert shading.

Colours follow the seed's Fig. 2: visual (depth camera) points red, haptic points blue.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import trimesh
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

__all__ = [
    "draw_mesh",
    "draw_points",
    "save_deformation_figure",
    "save_exploration_figure",
    "save_hand_figure",
    "save_hand_pose",
    "save_image_strip",
    "save_reconstruction_figure",
    "save_transfer_figure",
    "save_validation_figure",
]

VISUAL_COLOR = "#d62728"
HAPTIC_COLOR = "#1f4fd6"
_LIGHT = np.array([0.4, -0.5, 0.75]) / np.linalg.norm([0.4, -0.5, 0.75])
_VIEW = dict(elev=22, azim=-50)


def _set_equal(ax, lo: np.ndarray, hi: np.ndarray) -> None:
    c, r = (lo + hi) / 2, float(np.max(hi - lo)) / 2 * 1.05
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1), zoom=1.35)


def _finish(fig, path: Path, title: str, *, tight: bool = True) -> Path:
    """Title, layout, save and close a figure."""
    if title:
        fig.suptitle(title, fontsize=10)
    if tight:
        fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def draw_mesh(ax, mesh: trimesh.Trimesh, color=(0.75, 0.78, 0.85), max_faces: int = 12000, alpha: float = 1.0) -> None:
    """Add a Lambert-shaded mesh to a 3D axes (faces subsampled beyond ``max_faces``)."""
    faces = mesh.faces
    if len(faces) > max_faces:
        faces = faces[np.linspace(0, len(faces) - 1, max_faces).astype(int)]
    tris = mesh.vertices[faces]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.clip(n @ _LIGHT, 0, 1)
    fc = np.clip(np.asarray(color)[None, :] * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tris, facecolors=np.column_stack([fc, np.full(len(fc), alpha)]),
                                         edgecolors="none", linewidths=0))


def draw_points(ax, visual: np.ndarray, haptic: np.ndarray, size: float = 4.0) -> None:
    """Scatter visual points (red) and haptic points (blue, larger)."""
    if len(visual):
        ax.scatter(*visual.T, s=size, c=VISUAL_COLOR, depthshade=False, label=f"visual ({len(visual)})")
    if len(haptic):
        ax.scatter(*haptic.T, s=size * 8, c=HAPTIC_COLOR, depthshade=False, edgecolors="k", linewidths=0.4,
                   label=f"haptic ({len(haptic)})")


def _clean(ax, title: str | None = None) -> None:
    ax.view_init(**_VIEW)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_zticks([])
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)


def save_reconstruction_figure(path: str | Path, *, visual: np.ndarray, haptic: np.ndarray,
                               surface: trimesh.Trimesh, truth: trimesh.Trimesh | None = None,
                               title: str = "") -> Path:
    """Three panels: data points, the reconstructed surface with the data, and the ground truth."""
    path = Path(path)
    ncols = 3 if truth is not None else 2
    fig = plt.figure(figsize=(4 * ncols, 4.2), dpi=110)
    pts = np.vstack([visual, haptic]) if len(haptic) else visual
    lo, hi = np.minimum(pts.min(0), surface.bounds[0]), np.maximum(pts.max(0), surface.bounds[1])
    ax = fig.add_subplot(1, ncols, 1, projection="3d")
    draw_points(ax, visual, haptic)
    ax.legend(loc="lower left", fontsize=7)
    _set_equal(ax, lo, hi)
    _clean(ax, "observations")
    ax = fig.add_subplot(1, ncols, 2, projection="3d")
    draw_mesh(ax, surface, alpha=0.85)
    draw_points(ax, visual, haptic, size=2.0)
    _set_equal(ax, lo, hi)
    _clean(ax, "GP zero level set")
    if truth is not None:
        ax = fig.add_subplot(1, ncols, 3, projection="3d")
        draw_mesh(ax, truth, color=(0.7, 0.85, 0.7))
        _set_equal(ax, lo, hi)
        _clean(ax, "ground truth")
    return _finish(fig, path, title)


def save_deformation_figure(path: str | Path, *, observations: Sequence[tuple[np.ndarray, np.ndarray]],
                            rows: dict[str, list[trimesh.Trimesh]], ts: Sequence[float],
                            row_labels: dict[str, str] | None = None, title: str = "") -> Path:
    """The seed's Fig. 2 layout: a data row (source left, target right), then one row of γ(t) per kernel."""
    path = Path(path)
    ncols = len(ts)
    nrows = 1 + len(rows)
    fig = plt.figure(figsize=(2.6 * ncols, 2.7 * nrows), dpi=110)
    allv = [m.vertices for r in rows.values() for m in r] + [np.vstack([v, h]) if len(h) else v for v, h in observations]
    allv = np.vstack(allv)
    lo, hi = allv.min(0), allv.max(0)
    for j, (vis, hap) in zip((0, ncols - 1), observations):
        ax = fig.add_subplot(nrows, ncols, j + 1, projection="3d")
        draw_points(ax, vis, hap, size=3.0)
        _set_equal(ax, lo, hi)
        _clean(ax, "source data" if j == 0 else "target data")
    for i, (key, meshes) in enumerate(rows.items(), start=1):
        for j, (t, mesh) in enumerate(zip(ts, meshes)):
            ax = fig.add_subplot(nrows, ncols, i * ncols + j + 1, projection="3d")
            draw_mesh(ax, mesh)
            _set_equal(ax, lo, hi)
            label = (row_labels or {}).get(key, key)
            _clean(ax, f"{label}, t = {t:g}")
    return _finish(fig, path, title)


def save_hand_figure(path: str | Path, *, meshes: Sequence[trimesh.Trimesh], texels: dict[str, np.ndarray],
                     tips: np.ndarray, title: str = "") -> Path:
    """Two views of a posed hand: link primitives (grey), tactile texels (coloured by pad), fingertips."""
    path = Path(path)
    fig = plt.figure(figsize=(10, 5), dpi=110)
    allv = np.vstack([m.vertices for m in meshes])
    lo, hi = allv.min(0), allv.max(0)
    colors = plt.get_cmap("tab10")
    for k, view in enumerate(({"elev": 20, "azim": -60}, {"elev": 5, "azim": 30})):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        for m in meshes:
            draw_mesh(ax, m, color=(0.72, 0.74, 0.78), alpha=0.55)
        for i, (name, pts) in enumerate(texels.items()):
            ax.scatter(*pts.T, s=2.5, color=colors(i), depthshade=False, label=name if k == 0 else None)
        ax.scatter(*tips.T, s=30, c="k", marker="^", depthshade=False, label="fingertips" if k == 0 else None)
        _set_equal(ax, lo, hi)
        ax.view_init(**view)
        ax.set_axis_off()
        if k == 0:
            ax.legend(loc="upper left", fontsize=6, markerscale=2)
    return _finish(fig, path, title)


def save_transfer_figure(path: str | Path, *, ts: Sequence[float], quality: Sequence[float],
                         residual_mm: Sequence[float], penetration_mm: Sequence[float],
                         snapshots: Sequence[tuple[float | str, trimesh.Trimesh, Sequence[trimesh.Trimesh]]],
                         title: str = "", after: tuple[float, float, float] | None = None) -> Path:
    """Q and contact residual / penetration against t, above hand-and-surface snapshots (each titled by its t, or by
    the text given in its place). ``after``: ``(Q, residual
    mm, penetration mm)`` of the grasp after the verify touches (on the touched estimate), drawn apart at t = 1."""
    path = Path(path)
    n = len(snapshots)
    fig = plt.figure(figsize=(3.6 * max(n, 2), 7.2), dpi=110)
    label = "after the verify touches (on the touched estimate)"
    ax = fig.add_subplot(2, 2, 1)
    ax.plot(ts, quality, "o-", color="#1f77b4", label="along the transfer")
    if after is not None:
        ax.plot([1.0], [after[0]], "*", color="#d62728", ms=11, label=label)
        ax.legend(fontsize=7)
    ax.set_xlabel("t")
    ax.set_ylabel("Q (L1, soft pads)")
    ax.axhline(0, color="k", lw=0.5)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(2, 2, 2)
    ax.plot(ts, residual_mm, "o-", label="max contact residual")
    ax.plot(ts, penetration_mm, "s-", label="max penetration")
    if after is not None:
        ax.plot([1.0], [after[1]], "*", color="#d62728", ms=11, label=f"residual {label}")
        ax.plot([1.0], [after[2]], "P", color="#d62728", ms=8, label=f"penetration {label}")
    ax.axhline(2.0, color="r", lw=0.8, ls="--", label="2 mm success limit")
    ax.set_xlabel("t")
    ax.set_ylabel("mm")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    for j, (t, surface, hand_meshes) in enumerate(snapshots):
        ax = fig.add_subplot(2, n, n + j + 1, projection="3d")
        draw_mesh(ax, surface, color=(0.7, 0.85, 0.7), alpha=0.8)
        for m in hand_meshes:
            draw_mesh(ax, m, color=(0.72, 0.74, 0.78), alpha=0.5)
        allv = np.vstack([surface.vertices] + [m.vertices for m in hand_meshes])
        _set_equal(ax, allv.min(0), allv.max(0))
        _clean(ax, t if isinstance(t, str) else f"t = {t:g}")
    fig.subplots_adjust(left=0.07, right=0.97, top=0.92, bottom=0.04, wspace=0.25, hspace=0.25)
    return _finish(fig, path, title, tight=False)


def save_verify_figure(path: str | Path, panels: Sequence[tuple[str, trimesh.Trimesh, Sequence[trimesh.Trimesh],
                                                             np.ndarray | None]], title: str = "") -> Path:
    """Side-by-side 3-D panels ``(title, surface, hand meshes, points or None[, more points or None])`` on one
    scale: e.g. the estimate and the grasp before the verify touches, after them (the felt contacts in red, those the
    closings beside the grasp felt in orange), and the real object."""
    path = Path(path)
    n = len(panels)
    fig = plt.figure(figsize=(4.2 * n, 4.4), dpi=110)
    allv = np.vstack([m.vertices for panel in panels for m in (panel[1], *panel[2])])
    lo, hi = allv.min(0), allv.max(0)
    colors = [(0.7, 0.85, 0.7), (0.6, 0.8, 0.95), (0.85, 0.75, 0.6)]
    for j, (name, surface, hand_meshes, pts, *more) in enumerate(panels):
        ax = fig.add_subplot(1, n, j + 1, projection="3d")
        ax.computed_zorder = False  # draw in call order: the contacts stay visible over the meshes
        draw_mesh(ax, surface, color=colors[j % len(colors)], alpha=0.8)
        for m in hand_meshes:
            draw_mesh(ax, m, color=(0.72, 0.74, 0.78), alpha=0.45)
        if more and more[0] is not None and len(more[0]):
            ax.scatter(*np.asarray(more[0]).T, color="darkorange", s=18, depthshade=False, zorder=9)
        if pts is not None and len(pts):
            ax.scatter(*np.asarray(pts).T, color="red", s=40, depthshade=False, zorder=10)
        _set_equal(ax, lo, hi)
        _clean(ax, name)
    fig.subplots_adjust(left=0.02, right=0.98, top=0.84, bottom=0.02, wspace=0.05)
    return _finish(fig, path, title, tight=False)


def save_validation_figure(path: str | Path, *, traces: dict[str, tuple[Sequence[float], ...]],
                           max_displacement: float, max_rotation_deg: float, directions: Sequence[dict],
                           title: str = "", shake_max_displacement: float | None = None) -> Path:
    """Object displacement (mm) and rotation (deg) against time for each protocol phase, thresholds
    dashed (the shake's, relative to the palm, dotted over its own trace), and the worst values per
    disturbance direction (green: passed)."""
    path = Path(path)
    fig, axes = plt.subplots(2, 2, figsize=(10, 5.4), gridspec_kw={"width_ratios": [3, 1.3]}, sharex="col")
    offset = 0.0
    for name, tr in traces.items():
        ts = np.asarray(tr[0], dtype=float)
        if not len(ts):
            continue
        ts = ts - ts[0] + offset
        axes[0, 0].plot(ts, np.asarray(tr[1]) * 1000, lw=1.2, label=name)
        if shake_max_displacement is not None and name.startswith("shake"):
            axes[0, 0].hlines(shake_max_displacement * 1000, ts[0], ts[-1], color="k", ls=":", lw=0.8)
        if len(tr) > 2:
            axes[1, 0].plot(ts, np.asarray(tr[2]), lw=1.2)
        offset = float(ts[-1]) + 0.1
    axes[0, 0].axhline(max_displacement * 1000, color="k", ls="--", lw=0.8)
    axes[1, 0].axhline(max_rotation_deg, color="k", ls="--", lw=0.8)
    axes[0, 0].set_ylabel("displacement (mm)")
    axes[1, 0].set_ylabel("rotation (deg)")
    axes[1, 0].set_xlabel("time (s; phases one after another, each direction from the squeezed state)")
    axes[0, 0].legend(fontsize=7, ncol=3)
    names = [d["direction"] for d in directions]
    colors = ["tab:green" if d["passed"] else "tab:red" for d in directions]
    axes[0, 1].bar(names, [d["displacement_m"] * 1000 for d in directions], color=colors)
    axes[0, 1].axhline(max_displacement * 1000, color="k", ls="--", lw=0.8)
    axes[0, 1].set_title("worst per direction (green: pass)", fontsize=9)
    axes[1, 1].bar(names, [d["rotation_deg"] for d in directions], color=colors)
    axes[1, 1].axhline(max_rotation_deg, color="k", ls="--", lw=0.8)
    return _finish(fig, path, title)


def save_image_strip(path: str | Path, images: dict[str, np.ndarray], title: str = "") -> Path:
    """Rendered frames side by side, each with its name."""
    path = Path(path)
    fig, axes = plt.subplots(1, len(images), figsize=(2.6 * len(images), 2.4))
    for ax, (name, img) in zip(np.atleast_1d(axes), images.items()):
        ax.imshow(img)
        ax.set_title(name, fontsize=8)
        ax.axis("off")
    return _finish(fig, path, title)


def save_exploration_figure(path: str | Path, summary: dict[str, dict], *, title: str = "") -> Path:
    """Chamfer (mm) and Chamfer ratio (% of no touch) against the number of touches, mean and 95 %
    interval per strategy (``summary`` from :func:`graspmoduli.exploration.evaluate.summarise`)."""
    path = Path(path)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, s in summary.items():
        k = np.arange(len(s["mean_mm"]))
        for ax, key, lo, hi in ((axes[0], "mean_mm", "ci95_low_mm", "ci95_high_mm"),
                                (axes[1], "ratio_mean", "ratio_ci95_low", "ratio_ci95_high")):
            line, = ax.plot(k, s[key], marker="o", ms=3, lw=1.5, label=name)
            ax.fill_between(k, s[lo], s[hi], color=line.get_color(), alpha=0.18)
    axes[0].set_ylabel("Chamfer distance (mm)")
    axes[1].set_ylabel("Chamfer / Chamfer with no touch (%)")
    for ax in axes:
        ax.set_xlabel("touches")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    return _finish(fig, path, title)


def save_hand_pose(out: str | Path, hand, q) -> dict:
    """A posed hand: ``hand.png`` (two views), ``hand.glb`` (links and texels) and ``metrics.json`` (fingertips,
    texel counts) in the folder ``out``; returns the metrics."""
    import json

    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from graspmoduli.errors import InvalidArgumentError

        raise InvalidArgumentError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc
    tex = {k: v[0][0].numpy() for k, v in hand.texels(q).items()}
    tips = hand.fingertips(q)[0].numpy()
    meshes = hand.meshes(q)
    scene = trimesh.Scene()
    for i, m in enumerate(meshes):
        scene.add_geometry(m, geom_name=f"link_part_{i}")
    pts = np.vstack(list(tex.values()))
    scene.add_geometry(trimesh.PointCloud(pts, colors=np.tile([30, 80, 220, 255], (len(pts), 1))), geom_name="texels")
    scene.export(out / "hand.glb")
    fig = save_hand_figure(out / "hand.png", meshes=meshes, texels=tex, tips=tips,
                           title=f"{hand.name.upper()} at q = [{', '.join(f'{v:.2f}' for v in q[0].tolist())}] rad")
    info = {"hand": hand.name, "q": q[0].tolist(), "actuated_joints": list(hand.actuated),
            "fingertips_m": {f: tips[i].tolist() for i, f in enumerate(hand.fingers)}, "n_texels": len(pts),
            "pads": {k: len(v) for k, v in tex.items()}, "files": {"figure": fig.name, "glb": "hand.glb"}}
    (out / "metrics.json").write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return info
