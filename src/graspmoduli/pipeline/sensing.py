"""The pipeline's first steps: observe an object, reconstruct its surface, deform one shape into another."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.registry import load_touch_sensor
from graspmoduli.objects.model import ObjectModel
from graspmoduli.objects.registry import resolve_object
from graspmoduli.pipeline.results import Deformation, Reconstruction, odd_resolution
from graspmoduli.sensing.observation import Observation
from graspmoduli.sensing.observation import observe as _sense
from graspmoduli.surfaces.gp import GPImplicitSurface, KernelName
from graspmoduli.surfaces.level_sets import extract_level_set
from graspmoduli.surfaces.metrics import shape_metrics
from graspmoduli.surfaces.paths import ShapePath, fit_shape_pair
from graspmoduli.surfaces.shape_spaces import SHAPE_MODELS, CoefficientPath, fit_shape_model, fit_shape_model_pair

__all__ = ["as_object", "check_shape_model", "deform", "fit_pair", "observe", "reconstruct"]

Progress = Callable[[int, int, str], None]


def as_object(obj: ObjectModel | str | Path, *, scale: float = 1.0, pose: str = "table",
              table: bool = True) -> ObjectModel:
    """An :class:`ObjectModel` from itself, a built-in name or a mesh path (``scale``, ``pose`` and ``table``
    place a mesh file: :func:`~graspmoduli.objects.load_mesh`)."""
    return obj if isinstance(obj, ObjectModel) else resolve_object(obj, scale=scale, pose=pose, table=table)


def check_shape_model(shape_model: str) -> str:
    """``shape_model`` if it names one of :data:`~graspmoduli.surfaces.shape_spaces.SHAPE_MODELS`, else
    :class:`InvalidArgumentError`."""
    if shape_model not in SHAPE_MODELS:
        raise InvalidArgumentError(f"unknown shape model {shape_model!r}; choose one of {', '.join(SHAPE_MODELS)}")
    return shape_model


def fit_pair(source: Reconstruction, target: Reconstruction) -> ShapePath | CoefficientPath:
    """The path γ(t) between two reconstructions' shapes, both fitted again in one shared frame with the source's
    shape model: a GP pair with its kernel (γ(t) = (1 − t) m₁ + t m₂), or two parametrised shapes with one centre or
    axis, joined by the straight line of their coefficients (:class:`CoefficientPath`)."""
    if (source.shape_model, source.kernel) != (target.shape_model, target.kernel):
        raise InvalidArgumentError(
            f"source and target must share a shape model and kernel; received {source.shape_model}/{source.kernel} "
            f"and {target.shape_model}/{target.kernel}")
    if source.shape_model == "gp":
        return fit_shape_pair(source.observation, target.observation, kernel=source.kernel)
    return CoefficientPath(*fit_shape_model_pair(source.observation, target.observation, source.shape_model))


def observe(obj: ObjectModel | str | Path, *, touches: int = 5, seed: int = 0, n_visual: int = 200,
            hand: str | None = None) -> Observation:
    """One depth view of ``obj`` and ``touches`` random touches (a point probe, or the fingers of ``hand``)."""
    obj = as_object(obj)
    sensor = None if hand in (None, "none") else load_touch_sensor(hand)
    return _sense(obj.mesh, n_visual=n_visual, touches=touches, seed=seed, sensor=sensor)


def reconstruct(obj: ObjectModel | str | Path, *, touches: int = 5, seed: int = 0, kernel: KernelName = "thin_plate",
                strategy: str = "random", hand: str | None = None, n_visual: int = 200, resolution: int = 64,
                fit_hyperparameters: bool = False, observation: Observation | None = None,
                shape_model: str = "gp") -> Reconstruction:
    """See ``obj`` once, touch it ``touches`` times and fit a GP implicit surface (mean and variance everywhere), or
    with ``shape_model`` one of the parametrised shapes (``"sph"``, ``"cyl"``, ``"rev"``:
    :func:`~graspmoduli.surfaces.shape_spaces.fit_shape_model`, its default basis; a mean shape, no variance).

    Args:
        obj: the object (its mesh is the ground truth the reconstruction is scored against), a built-in name or
            a mesh path.
        touches: haptic touches after the depth view.
        seed: seeds the sensing (depth noise, subsampling, touch directions).
        kernel: ``"thin_plate"`` (default) or ``"matern32"``.
        strategy: where the touches go: ``"random"`` (random approach rays), or a strategy of
            :func:`graspmoduli.exploration.make_strategy` (``"max_variance"``, ``"oracle"``, a policy ``.zip``)
            choosing among the GP's candidate touches.
        hand: ``None`` touches with a point probe; a hand name (``"sdh"``) closes that hand's fingers.
        n_visual: depth points kept after subsampling.
        resolution: marching-cubes grid per axis for the level set (rounded to 4k + 1).
        fit_hyperparameters: fit the kernel's hyper-parameters by marginal likelihood first.
        observation: use this observation instead of sensing (``touches``, ``strategy``, ``hand`` unused).
        shape_model: ``"gp"`` (default), ``"sph"``, ``"cyl"`` or ``"rev"`` (``kernel`` and ``fit_hyperparameters``
            are the GP's).
    """
    check_shape_model(shape_model)
    if shape_model != "gp" and (fit_hyperparameters or kernel != "thin_plate"):
        raise InvalidArgumentError("the kernel and its hyperparameters are the GP's; the parametrised shapes have none")
    obj = as_object(obj)
    res = odd_resolution(resolution)
    t0 = time.perf_counter()
    if observation is None and strategy != "random":
        from graspmoduli.exploration import make_strategy
        from graspmoduli.exploration.evaluate import explore_object
        from graspmoduli.exploration.strategies import refuse_grasp_rules

        chooser = make_strategy(strategy, seed=seed)
        refuse_grasp_rules(chooser, "reconstruct")
        explorer = explore_object(obj, chooser, touches=touches, seed=seed,
                                  n_visual=n_visual, kernel=kernel, sensor="probe" if hand in (None, "none") else hand)
        observation = explorer.observation_with_touches()
    if observation is None:
        observation = observe(obj, touches=touches, seed=seed, n_visual=n_visual, hand=hand)
    t1 = time.perf_counter()
    if shape_model == "gp":
        surface = GPImplicitSurface(observation, kernel=kernel)
        if fit_hyperparameters:
            surface.fit_hyperparameters()
    else:
        surface, kernel = fit_shape_model(observation, shape_model), shape_model
    t2 = time.perf_counter()
    return Reconstruction(obj, observation, surface, kernel, touches, seed, strategy, None if hand == "none" else hand,
                          res, {"sense_s": t1 - t0, "fit_s": t2 - t1}, shape_model)


def deform(source: ObjectModel | str | Path, target: ObjectModel | str | Path, *,
           ts: Sequence[float] = (0.0, 0.06, 0.12, 0.5, 1.0), kernels: Sequence[KernelName] = ("matern32", "thin_plate"),
           touches: int = 5, n_visual: int = 200, resolution: int = 64, seed: int = 0,
           shape_models: Sequence[str] = ("gp",), progress: Progress | None = None) -> Deformation:
    """The seed's Fig. 2: observe both objects (the target with ``seed + 1``), fit GPs in one shared model frame
    per kernel, and extract the zero level sets of γ(t) = (1 − t)·m₁ + t·m₂ at each t. ``shape_models``: the rows,
    ``"gp"`` (one per kernel) and any of the parametrised shapes ``"sph"``, ``"cyl"``, ``"rev"`` (one each: the two
    shapes fitted with one centre or axis, γ(t) the convex combination of their coefficients and heights)."""
    shape_models = [check_shape_model(m) for m in shape_models]
    if not shape_models:
        raise InvalidArgumentError("deform needs at least one shape model")
    source, target = as_object(source), as_object(target)
    ts = tuple(float(t) for t in ts)
    if not ts or any(not 0.0 <= t <= 1.0 for t in ts):
        raise InvalidArgumentError(f"every t must lie in [0, 1]; received {list(ts)}")
    t0 = time.perf_counter()
    obs1 = observe(source, n_visual=n_visual, touches=touches, seed=seed)
    obs2 = observe(target, n_visual=n_visual, touches=touches, seed=seed + 1)
    res = odd_resolution(resolution)
    paths, sets, ends = {}, {}, {}
    rows = [*(kernels if "gp" in shape_models else []), *(m for m in shape_models if m != "gp")]
    total, done = len(rows) * len(ts), 0
    for k in rows:
        path = (CoefficientPath(*fit_shape_model_pair(obs1, obs2, k)) if k in SHAPE_MODELS
                else fit_shape_pair(obs1, obs2, kernel=k))
        paths[k], sets[k] = path, []
        for t in ts:
            sets[k].append(extract_level_set(path.start, resolution=res, value_fn=lambda x, t=t, p=path: p.value(x, t)))
            done += 1
            if progress is not None:
                progress(done, total, f"{k} t={t:g}")
        ends[k] = {}
        if 0.0 in ts:
            ends[k]["source"] = shape_metrics(sets[k][ts.index(0.0)].mesh, source.mesh, seed=seed)
        if 1.0 in ts:
            ends[k]["target"] = shape_metrics(sets[k][ts.index(1.0)].mesh, target.mesh, seed=seed)
    return Deformation(source, target, (obs1, obs2), paths, ts, sets, ends, touches, seed, time.perf_counter() - t0)
