"""Compare touch strategies on the same objects and seeds: per-touch Chamfer curves with 95 % intervals.

Episode e starts with :func:`~graspmoduli.exploration.explorer.start_episode` on
``np.random.default_rng(seed + e)`` for every strategy — the episode that
``HapticExplorationEnv.reset(seed=seed + e)`` starts — so all strategies see the same objects, poses
and depth views; only the touches differ. Episodes run on the
:class:`~graspmoduli.exploration.TouchExplorer` directly (no environment, no reward computed). After
the depth view and after every touch the GP's 0-level set is extracted (marching cubes,
``chamfer_resolution`` per axis) and scored against the true mesh: Chamfer distance, mean L2 both
directions, in mm. The interval is the Student-t 95 % interval of the mean over episodes. ``ratio`` is
the Smith et al. (NeurIPS 2021) figure: Chamfer after k touches divided by Chamfer with no touch, ×100
(lower is better).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration.explorer import TouchExplorer, start_episode
from graspmoduli.exploration.object_sets import ObjectSet, load_object_set
from graspmoduli.exploration.strategies import TouchStrategy
from graspmoduli.objects import ObjectModel

__all__ = ["ExplorationResult", "evaluate_strategies", "explore_object", "summarise"]


@dataclass
class ExplorationResult:
    """Per strategy: ``chamfer_mm[name]`` ``(E, K+1)``; ``objects`` per episode; timings
    (``env_steps_per_s``: touches executed per second, :meth:`TouchExplorer.touch` — sensing and the GP
    update — without the strategy's choice or the Chamfer scoring)."""

    chamfer_mm: dict[str, np.ndarray]
    objects: list[str]
    seeds: list[int]
    touches: int
    env_steps_per_s: float
    wall_s: float
    summary: dict = field(default_factory=dict)


def _interval(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = x.mean(axis=0)
    if x.shape[0] < 2:
        return m, m, m
    h = stats.t.ppf(0.975, x.shape[0] - 1) * x.std(axis=0, ddof=1) / np.sqrt(x.shape[0])
    return m, m - h, m + h


def summarise(chamfer_mm: dict[str, np.ndarray], at: int = 5) -> dict:
    """Mean and 95 % interval per touch, and the figures after ``at`` touches, per strategy."""
    out = {}
    for name, x in chamfer_mm.items():
        m, lo, hi = _interval(x)
        ratio = 100 * x / x[:, :1]
        rm, rlo, rhi = _interval(ratio)
        k = min(at, x.shape[1] - 1)
        out[name] = {"mean_mm": m.tolist(), "ci95_low_mm": lo.tolist(), "ci95_high_mm": hi.tolist(),
                     "ratio_mean": rm.tolist(), "ratio_ci95_low": rlo.tolist(), "ratio_ci95_high": rhi.tolist(),
                     f"after_{k}_mm": float(m[k]), f"after_{k}_ci95_mm": [float(lo[k]), float(hi[k])],
                     f"ratio_after_{k}": float(rm[k])}
    return out


def evaluate_strategies(strategies: dict[str, TouchStrategy], objects: ObjectSet, *, touches: int = 10,
                        episodes: int = 20, seed: int = 0, n_directions: int = 48, sensor: str = "probe",
                        progress=None) -> ExplorationResult:
    """Run every strategy for ``episodes`` episodes of ``touches`` touches (module docstring).

    Raises:
        InvalidArgumentError: no strategies, ``episodes``/``touches`` < 1, or a negative ``seed``.
    """
    if not strategies:
        raise InvalidArgumentError("evaluate_strategies needs at least one strategy")
    if episodes < 1 or touches < 1:
        raise InvalidArgumentError(f"episodes and touches must be >= 1; received {episodes} and {touches}")
    if seed < 0:  # the seeds seed + e go to np.random.default_rng, as to Gymnasium's reset
        raise InvalidArgumentError(f"seed must be >= 0; received {seed}")
    curves = {name: np.zeros((episodes, touches + 1)) for name in strategies}
    objs: list[str] = []
    seeds = [seed + e for e in range(episodes)]
    t_env, n_env = 0.0, 0
    t0 = time.perf_counter()
    total, done = episodes * len(strategies), 0
    for e, s in enumerate(seeds):
        for name, strat in strategies.items():
            ex = start_episode(objects, np.random.default_rng(s), touches=touches, n_directions=n_directions,
                               sensor=sensor)
            if name == next(iter(strategies)):
                objs.append(ex.obj.name)
            strat.reset(s)
            curves[name][e, 0] = ex.chamfer() * 1000
            for k in range(touches):
                a = strat.choose(ex)
                t = time.perf_counter()
                ex.touch(a)
                t_env += time.perf_counter() - t
                n_env += 1
                curves[name][e, k + 1] = ex.chamfer() * 1000
            done += 1
            if progress:
                progress(done, total, f"{name} on {ex.obj.name}")
    res = ExplorationResult(chamfer_mm=curves, objects=objs, seeds=seeds, touches=touches,
                            env_steps_per_s=n_env / max(t_env, 1e-9), wall_s=time.perf_counter() - t0)
    res.summary = summarise(curves)
    return res


def explore_object(obj: ObjectModel, strategy: TouchStrategy, *, touches: int = 5, seed: int = 0,
                   n_visual: int = 200, n_directions: int = 48, sensor: str = "probe",
                   kernel: str = "thin_plate") -> TouchExplorer:
    """One episode on a given object (its pose as it is) with ``strategy``; returns the final
    :class:`~graspmoduli.exploration.TouchExplorer` (its GP and :meth:`observation_with_touches`).

    The episode is the one ``HapticExplorationEnv(touches=touches, ...).reset(seed=seed,
    options={"object": obj})`` starts: :func:`start_episode` on the ``train`` set (the environment's
    default), whose draw only advances the generator before the episode seed.
    """
    ex = start_episode(load_object_set("train"), np.random.default_rng(seed), obj=obj, touches=touches,
                       n_directions=n_directions, sensor=sensor, n_visual=n_visual, kernel=kernel)
    strategy.reset(seed)
    for _ in range(touches):
        ex.touch(strategy.choose(ex))
    return ex
