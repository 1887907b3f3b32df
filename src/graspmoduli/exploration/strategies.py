"""Touch-selection strategies behind one interface: ``choose(explorer, obs=None) -> candidate index``.

All of them pick among the same D candidates of a :class:`~graspmoduli.exploration.TouchExplorer`
(:mod:`graspmoduli.exploration.explorer`), so they are compared on equal terms. With the Gymnasium
environment, pass its explorer: ``strategy.choose(env.unwrapped.explorer, obs)``.

* :class:`RandomStrategy` — a candidate uniformly at random (its own generator, seeded per episode).
* :class:`MaxVarianceStrategy` — the seed's heuristic (Björkman et al., the seed's ref. [3]): **the
  candidate whose point p_k on the current zero level set has the highest posterior variance of the
  latent f** (ties: the lowest index), touched along its GP normal −n_k. The D = 48 candidates sample
  the zero level set along 48 equal-area directions from the visual cloud's centre.
* :class:`PolicyStrategy` — a stable-baselines3 policy loaded from a ``.zip``; deterministic actions on
  the observation vector (:meth:`~graspmoduli.exploration.TouchExplorer.observation_vector`, the
  environment's observation).
* :class:`GreedyOracleStrategy` — privileged reference (uses the true mesh): the best one-step touch.

:func:`make_strategy` turns ``"random"``, ``"max_variance"`` or a path into one of them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration.explorer import PER_CANDIDATE, TouchExplorer, observation_size

__all__ = ["GraspOracleStrategy", "GraspVarianceStrategy", "GreedyOracleStrategy", "MaxVarianceStrategy", "PolicyStrategy",
           "RandomStrategy", "TouchStrategy", "make_strategy", "refuse_grasp_rules"]


class TouchStrategy(Protocol):
    """``name``; ``reset(seed)`` at the start of an episode; ``choose(explorer, obs)`` → the index of
    the candidate to touch next, in [0, D). ``obs`` is the explorer's
    :meth:`~graspmoduli.exploration.TouchExplorer.observation_vector` where the caller has it already
    (the environment's observation); strategies that need it compute it when it is None."""

    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int: ...


class RandomStrategy:
    """Uniformly random candidate."""

    name = "random"

    def __init__(self, seed: int | None = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng([seed, 11])

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int:
        return int(self._rng.integers(explorer.n_directions))


class MaxVarianceStrategy:
    """Highest posterior variance on the zero level set (module docstring)."""

    name = "max_variance"

    def reset(self, seed: int | None = None) -> None:
        pass

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int:
        return int(np.argmax(explorer.candidates().variance))


class GreedyOracleStrategy:
    """Privileged reference, not a strategy a robot can run: the candidate whose touch lowers the proxy
    shape error most (one-step look-ahead against the true mesh; Smith et al.'s "Oracle" is the same idea
    with the Chamfer distance). Shows the headroom any touch-selection rule has in this action space."""

    name = "oracle"

    def reset(self, seed: int | None = None) -> None:
        pass

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int:
        return int(np.argmin(explorer.lookahead_errors()))


class GraspVarianceStrategy:
    """For the grasp that will be executed: the candidate whose touch removes the most posterior variance at the
    grasp's points (its contacts and the hand's collision samples near the surface, weighted; what
    :meth:`TouchExplorer.aim` set, :meth:`TouchExplorer.grasp_gain`). A touch at candidate p lowers the variance at x by
    ``cov(x, p)² / (v(p) + σ²)`` (the rank-1 update of the GP, exact for one noisy point; no ground truth)."""

    name = "grasp_variance"
    task = "grasp"

    def reset(self, seed: int | None = None) -> None:
        pass

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int:
        return int(np.argmax(explorer.grasp_gain()))


class GraspOracleStrategy:
    """Privileged reference for grasp-targeted touches, not a strategy a robot can run: the candidate whose touch
    (simulated on the true mesh) brings the estimate nearest the real surface where the grasp touches it — the
    mean first-order distance of the updated GP's surface at the real surface points nearest the grasp's contacts
    (:meth:`TouchExplorer.grasp_error`; ``truth`` given to :meth:`TouchExplorer.aim`). One-step look-ahead, as :class:`GreedyOracleStrategy` for
    shape error."""

    name = "grasp_oracle"
    task = "grasp"

    def reset(self, seed: int | None = None) -> None:
        pass

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int:
        return int(np.argmin(explorer.lookahead_errors(explorer.grasp_error)))


class PolicyStrategy:
    """A trained stable-baselines3 policy (``.zip``)."""

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if not p.exists():
            raise InvalidArgumentError(f"policy file {str(p)!r} not found")
        from stable_baselines3 import PPO

        try:
            self.model = PPO.load(str(p), device="cpu")
        except Exception as exc:
            raise InvalidArgumentError(f"cannot load policy {str(p)!r}: {type(exc).__name__}: {exc}") from exc
        self.name = p.stem

    def reset(self, seed: int | None = None) -> None:
        pass

    @property
    def n_directions(self) -> int:
        """D, the number of candidates the policy was trained with (the scorer's; else from the observation size
        with 4 features per candidate)."""
        scorer = getattr(self.model.policy, "mlp_extractor", None)
        if hasattr(scorer, "n"):
            return int(scorer.n)
        return (int(self.model.observation_space.shape[0]) - 2) // 4

    @property
    def task(self) -> str:
        """``"shape"`` or ``"grasp"``: the environment task the policy was trained for (the scorer's features per
        candidate: 6 for the grasp task, 4 for the shape task; a policy of another class is a shape-task one)."""
        scorer = getattr(self.model.policy, "mlp_extractor", None)
        return "grasp" if getattr(scorer, "per", 4) == PER_CANDIDATE["grasp"] else "shape"

    def choose(self, explorer: TouchExplorer, obs: np.ndarray | None = None) -> int:
        """The policy's deterministic action on ``obs`` (``explorer.observation_vector(policy.task)`` when None).

        Raises:
            InvalidArgumentError: the policy was trained for another observation size than the
                explorer's (another number of candidates), or ``obs`` has another shape.
        """
        expected = tuple(self.model.observation_space.shape)
        got = (observation_size(explorer.n_directions, self.task),)
        if expected != got:
            raise InvalidArgumentError(
                f"policy {self.name!r} expects observations of shape {expected}; the explorer gives {got} "
                f"({explorer.n_directions} candidates: different n_directions?)")
        if obs is None:
            obs = explorer.observation_vector(self.task)
        elif np.shape(obs) != expected:
            raise InvalidArgumentError(
                f"policy {self.name!r} expects observations of shape {expected}; received obs of shape {np.shape(obs)}")
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)


def refuse_grasp_rules(strategy, where: str) -> None:
    """Raise :class:`InvalidArgumentError` if ``strategy`` chooses touches for a grasp (``task == "grasp"``: the
    grasp rules and policies trained for the grasp task read an explorer aimed at a grasp), which ``where``
    (a job that touches for the shape) cannot give it."""
    if getattr(strategy, "task", "shape") == "grasp":
        raise InvalidArgumentError(f"{strategy.name!r} chooses touches for a grasp, not for the shape that {where} "
                                   f"builds; use it as `graspmoduli grasp --touch-rule {strategy.name}`")


def make_strategy(spec: str | Path, seed: int | None = 0) -> TouchStrategy:
    """``"random"``, ``"max_variance"``, ``"oracle"`` (privileged reference), ``"grasp_variance"`` and
    ``"grasp_oracle"`` (for a grasp: they read what :meth:`TouchExplorer.aim` set), a path to an SB3 policy
    ``.zip``, or ``"touch_ppo"`` / ``"grasp_ppo"`` (or with ``.zip``) for the shipped policies (``models/policies/``;
    ``grasp_ppo`` was trained for the grasp task and reads an explorer aimed at a grasp, :meth:`TouchExplorer.aim`).

    Raises:
        InvalidArgumentError: anything else, or a policy file that cannot be loaded.
    """
    s = str(spec)
    if s == "random":
        return RandomStrategy(seed)
    if s == "max_variance":
        return MaxVarianceStrategy()
    if s == "oracle":
        return GreedyOracleStrategy()
    if s == "grasp_variance":
        return GraspVarianceStrategy()
    if s == "grasp_oracle":
        return GraspOracleStrategy()
    if s in ("touch_ppo", "grasp_ppo") or s.endswith(".zip") or Path(s).exists():
        p = Path(s if s.endswith(".zip") or Path(s).exists() else s + ".zip")
        if not p.exists():  # the shipped policy, also from an installed wheel: models/policies/<name>
            from graspmoduli._resources import data_path
            from graspmoduli.errors import GraspModuliError

            try:
                p = data_path(f"models/policies/{p.name}")
            except GraspModuliError:
                pass  # PolicyStrategy reports the path as given
        return PolicyStrategy(p if p.exists() else s)
    raise InvalidArgumentError(
        f"strategy must be 'random', 'max_variance', 'oracle', 'grasp_variance', 'grasp_oracle' or a policy .zip "
        f"file; received {s!r}")
