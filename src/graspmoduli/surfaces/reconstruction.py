"""End-to-end jobs on top of the pieces: sense an object, fit a GP surface, extract and score it.

These are what the command line and the scripts call (they stay thin wrappers).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.objects.model import ObjectModel
from graspmoduli.sensing.observation import Observation, observe
from graspmoduli.surfaces.gp import GPImplicitSurface, KernelName
from graspmoduli.surfaces.level_sets import LevelSet, extract_level_set
from graspmoduli.surfaces.metrics import ShapeMetrics, shape_metrics
from graspmoduli.surfaces.paths import ShapePath, fit_shape_pair

__all__ = ["Deformation", "Reconstruction", "deform", "reconstruct"]


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A fitted surface with its data, its zero level set and its scores against the ground truth."""

    object: ObjectModel
    observation: Observation
    surface: GPImplicitSurface
    level_set: LevelSet
    metrics: ShapeMetrics
    timings: dict[str, float] = field(default_factory=dict)


def reconstruct(
    obj: ObjectModel,
    *,
    kernel: KernelName = "thin_plate",
    touches: int = 5,
    n_visual: int = 200,
    resolution: int = 64,
    seed: int = 0,
    fit_hyperparameters: bool = False,
    sensor=None,
    observation: Observation | None = None,
    **gp_kwargs,
) -> Reconstruction:
    """See an object once, touch it ``touches`` times at random, fit a GPIS and score its zero level set.

    Args:
        obj: the object (ground truth for the scores).
        kernel: ``"thin_plate"`` or ``"matern32"``.
        touches: number of random probe touches.
        n_visual: depth points kept after subsampling.
        resolution: marching-cubes grid points per axis.
        seed: seeds the sensing.
        fit_hyperparameters: fit the Matérn length-scale by marginal likelihood first.
        sensor: the touch sensor (default the point probe; e.g. ``graspmoduli.hands.SDHTouch()``).
        observation: use these observations instead of sensing (e.g. touches chosen by a strategy of
            :mod:`graspmoduli.exploration`); ``touches``, ``n_visual`` and ``sensor`` are then unused.
        **gp_kwargs: further :class:`GPImplicitSurface` arguments.
    """
    t0 = time.perf_counter()
    obs = observation if observation is not None else observe(obj.mesh, n_visual=n_visual, touches=touches,
                                                               seed=seed, sensor=sensor)
    t1 = time.perf_counter()
    gp = GPImplicitSurface(obs, kernel=kernel, **gp_kwargs)
    if fit_hyperparameters:
        gp.fit_hyperparameters()
    t2 = time.perf_counter()
    ls = extract_level_set(gp, resolution=_odd_resolution(resolution))
    t3 = time.perf_counter()
    m = shape_metrics(ls.mesh, obj.mesh, seed=seed)
    t4 = time.perf_counter()
    return Reconstruction(obj, obs, gp, ls, m, {"sense_s": t1 - t0, "fit_s": t2 - t1, "level_set_s": t3 - t2,
                                                  "metrics_s": t4 - t3})


def _odd_resolution(n: int) -> int:
    """Round a resolution to 4k + 1 so the narrow band's coarse grid aligns with the fine one."""
    n = int(n)
    if n < 8:
        raise InvalidArgumentError(f"resolution must be >= 8; received {n}")
    return 4 * round((n - 1) / 4) + 1


@dataclass(frozen=True, eq=False)
class Deformation:
    """Level sets of γ(t) for several t, per kernel, between two observed objects."""

    source: ObjectModel
    target: ObjectModel
    observations: tuple[Observation, Observation]
    paths: dict[str, ShapePath]
    ts: tuple[float, ...]
    level_sets: dict[str, list[LevelSet]]
    end_metrics: dict[str, dict[str, ShapeMetrics]]


def deform(
    source: ObjectModel,
    target: ObjectModel,
    *,
    ts: Sequence[float] = (0.0, 0.06, 0.12, 0.5, 1.0),
    kernels: Sequence[KernelName] = ("matern32", "thin_plate"),
    touches: int = 5,
    n_visual: int = 200,
    resolution: int = 64,
    seed: int = 0,
    progress=None,
) -> Deformation:
    """The seed's Fig. 2 experiment: observe both objects, fit GPs in one frame, extract γ(t) level sets.

    Args:
        source, target: the two objects (world placement as given; built-ins share the table origin).
        ts: the path parameters, each in [0, 1].
        kernels: one row of shapes per kernel.
        touches, n_visual, seed: sensing of each object (the target uses ``seed + 1``).
        resolution: marching-cubes grid points per axis.
        progress: optional callable ``progress(done, total, label)``.
    """
    ts = tuple(float(t) for t in ts)
    if not ts or any(not 0.0 <= t <= 1.0 for t in ts):
        raise InvalidArgumentError(f"every t must lie in [0, 1]; received {list(ts)}")
    obs1 = observe(source.mesh, n_visual=n_visual, touches=touches, seed=seed)
    obs2 = observe(target.mesh, n_visual=n_visual, touches=touches, seed=seed + 1)
    res = _odd_resolution(resolution)
    paths, sets, ends = {}, {}, {}
    total, done = len(kernels) * len(ts), 0
    for k in kernels:
        path = fit_shape_pair(obs1, obs2, kernel=k)
        paths[k] = path
        sets[k] = []
        for t in ts:
            sets[k].append(extract_level_set(path.start, resolution=res,
                                             value_fn=lambda x, t=t, p=path: p.value(x, t)))
            done += 1
            if progress is not None:
                progress(done, total, f"{k} t={t:g}")
        ends[k] = {}
        if 0.0 in ts:
            ends[k]["source"] = shape_metrics(sets[k][ts.index(0.0)].mesh, source.mesh, seed=seed)
        if 1.0 in ts:
            ends[k]["target"] = shape_metrics(sets[k][ts.index(1.0)].mesh, target.mesh, seed=seed)
    return Deformation(source, target, (obs1, obs2), paths, ts, sets, ends)
