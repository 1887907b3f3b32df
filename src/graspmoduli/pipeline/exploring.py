"""The pipeline's exploration step: touch strategies compared on an object set."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.pipeline.results import ExplorationReport

__all__ = ["explore"]


def _object_set(objects):
    from graspmoduli.exploration import ObjectSet, load_object_set
    from graspmoduli.objects import MESH_SUFFIXES

    if isinstance(objects, ObjectSet):
        return objects
    items = [objects] if isinstance(objects, (str, Path)) else list(objects)
    if items and all(Path(o).suffix.lower() in MESH_SUFFIXES for o in items):
        return ObjectSet.from_meshes(items)
    if len(items) == 1:
        return load_object_set(items[0])
    raise InvalidArgumentError(f"objects must be one object set (name or TOML) or mesh files; received {items}")


def explore(strategies: Sequence[str] | str = ("random", "max_variance"), objects="heldout", *, touches: int = 10,
            episodes: int = 20, seed: int = 0, n_directions: int = 48, sensor: str = "probe",
            progress: Callable[[int, int, str], None] | None = None) -> ExplorationReport:
    """Compare touch strategies: Chamfer error after each touch, the same objects and seeds for every strategy.

    Args:
        strategies: names for :func:`graspmoduli.exploration.make_strategy` (``random``, ``max_variance``,
            ``oracle``, ``touch_ppo``, a policy ``.zip``) or strategy objects.
        objects: an object set (``"train"``, ``"heldout"``, a TOML path, an
            :class:`~graspmoduli.exploration.ObjectSet`) or a list of mesh files.
        touches, episodes, seed: each episode e uses seed ``seed + e``.
        n_directions: candidate touches per step (must match a learned policy's).
        sensor: ``"probe"`` or ``"sdh"``.

    Raises:
        InvalidArgumentError: ``episodes`` or ``touches`` < 1, no strategy, or bad objects (the first two
            from :func:`~graspmoduli.exploration.evaluate.evaluate_strategies`).
    """
    from graspmoduli.exploration import make_strategy
    from graspmoduli.exploration.evaluate import evaluate_strategies
    from graspmoduli.exploration.strategies import refuse_grasp_rules

    if n_directions < 1:
        raise InvalidArgumentError(f"n_directions must be >= 1; received {n_directions}")
    objs = _object_set(objects)
    chosen = {}
    for spec in [strategies] if isinstance(strategies, str) else strategies:
        st = make_strategy(spec, seed=seed) if isinstance(spec, (str, Path)) else spec
        refuse_grasp_rules(st, "explore")
        chosen[st.name] = st
    # evaluate_strategies checks the strategies, episodes and touches
    r = evaluate_strategies(chosen, objs, touches=touches, episodes=episodes, seed=seed, n_directions=n_directions,
                            sensor=sensor, progress=progress)
    return ExplorationReport(objs.name, objs.source, list(chosen), touches, episodes, seed, sensor, n_directions,
                             r.objects, r.seeds, r.chamfer_mm, r.summary, r.env_steps_per_s, r.wall_s)
