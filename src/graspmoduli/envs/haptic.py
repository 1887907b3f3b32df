"""``graspmoduli/HapticExploration-v0``: learn where to touch so the GP shape gets right fastest.

## Description

Each episode draws an object and a pose from an object set (``envs/train.toml`` by default), looks at it
once with the simulated depth camera (200 points), and fits the GP implicit surface (thin plate). Then
the agent makes ``touches`` haptic touches, one per step; each updates the GP by a rank-k Cholesky
update. The D candidate touches are points on the GP's current zero level set along D fixed
equal-area directions from the visual cloud's centre, approached along the GP normal (see
:mod:`graspmoduli.exploration.explorer` for the exact construction). The episode's state is a
:class:`~graspmoduli.exploration.TouchExplorer`, ``env.unwrapped.explorer``; touch strategies
(:mod:`graspmoduli.exploration.strategies`) act on it: ``strategy.choose(env.unwrapped.explorer, obs)``.

## Action Space

``Discrete(n_directions)`` (default 48): touch candidate k. Touching a candidate twice is allowed
(and usually wasteful: the ``touched`` feature tells the agent).

## Observation Space

``Box(-5, 5, (F·D + 2,), float32)``, F = 4 (shape task) or 6 (grasp task): for each candidate k, in direction order,
``[|p_k − c| / s_max, log10(v_k) / 2, n_k · u_k, exp(−d_k / 1 cm)]`` — the predicted surface radius
along u_k (fraction of the ray length s_max), the log posterior variance at p_k, how squarely the GP
normal faces the approach direction, and the proximity d_k of p_k to the nearest touch made so far;
then ``[touches left / touches, misses / touches]``; the grasp task's two more per candidate come after the four. Values are clipped to [−5, 5]. The vector is
:meth:`TouchExplorer.observation_vector() <graspmoduli.exploration.TouchExplorer.observation_vector>`.

## Tasks

``task="shape"`` (default): the touches serve the whole shape. ``task="grasp"``: they serve one grasp. At reset,
after the view, the nearest prototypes of the grasp library (the shipped ``models/grasp_library`` or
``library=``) are carried onto the view's estimate, as ``graspmoduli grasp`` does for its first grasp, and the
explorer is aimed at the best one (:meth:`~graspmoduli.exploration.TouchExplorer.aim`: its contacts and the hand's
collision samples within 1 cm of the estimate). The observation then has 6 features per candidate (the two more:
the variance its touch removes at the grasp's points over the largest, and its nearness to the grasp's nearest
contact). The carry is ``graspmoduli grasp``'s: ``tries`` prototypes at most (default 2) and the objective's spread
term ``spread_weight`` (default ``grasp``'s, 0). An object none of whose prototypes' grasps settles is redrawn
(at most 10 draws per reset). A start with its first grasp costs seconds (the carry), a touch ~0.02 s;
``reuse_starts=R`` lets each freshly made start serve the next R − 1 resets that give neither a seed nor an object
(a copy each time) — for training; a reset with a seed or an object always makes a fresh start.

## Rewards

``reward="shape"`` (the shape task's default, privileged: simulation only): the decrease of the proxy shape error
(:meth:`~graspmoduli.exploration.TouchExplorer.proxy_error`, metres) divided by its value before the
first touch, so an episode's return is the fraction of the initial error removed. ``reward="variance"``
(no ground truth): the same with the mean candidate variance. ``task="grasp"`` (privileged): the decrease of the
grasp error (:meth:`~graspmoduli.exploration.TouchExplorer.grasp_error`: how far the estimate's surface is,
to first order, from the real surface points nearest the grasp's contacts — where the grasp carried onto the
touched estimate will put its contacts) over its value before the first touch (at least 1 mm). Evaluation (``graspmoduli explore``)
reports the Chamfer distance, never the proxy.

## Starting State

One depth view, no touch; the object set, the object's sizes, yaw and offset, and the depth noise are
drawn from the ``seed`` given to ``reset`` (the same seed gives the same episode) by
:func:`~graspmoduli.exploration.explorer.start_episode`, which the evaluation
(``graspmoduli explore``) uses too. ``reset(options={"object": obj})`` starts on a given
:class:`~graspmoduli.objects.ObjectModel` instead, as it is (no pose drawn).

## Episode End

The episode terminates after ``touches`` steps (default 10). There is no truncation.

## Arguments

``gymnasium.make("graspmoduli/HapticExploration-v0", object_set="train", touches=10, n_directions=48,
sensor="probe", reward=None, n_visual=200, kernel="thin_plate", task="shape", library=None, reuse_starts=1,
spread_weight=0.0, tries=2)``; ``reward`` defaults to the task's
(``"shape"``; the grasp task's is ``"grasp"``, the only one it takes); ``object_set`` is a shipped
name (``"train"``, ``"heldout"``), a TOML path, or an :class:`~graspmoduli.exploration.ObjectSet`;
``sensor`` is ``"probe"`` (a point probe) or ``"sdh"`` (the hand closes its fingers; slower).
``info`` has ``object``, ``proxy_error_m``, ``variance_error``, ``hit``, ``contacts`` (the grasp task also
``grasp_error_m`` and ``prototype``) and, with
``chamfer=True`` given to ``make``, ``chamfer_m`` after every step (slow: marching cubes).

## Version History

* v0: initial version; the ``task`` argument (``"grasp"``) added without changing the shape task.
"""

from __future__ import annotations

import copy
import math
from typing import ClassVar

import gymnasium as gym
import numpy as np

from graspmoduli._defaults import GRASP_SPREAD_WEIGHT
from graspmoduli.errors import GraspModuliError, InvalidArgumentError
from graspmoduli.exploration.explorer import OBSERVATION_CLIP, TASKS, TouchExplorer, observation_size, start_episode
from graspmoduli.exploration.object_sets import ObjectSet, load_object_set

__all__ = ["HapticExplorationEnv"]


class HapticExplorationEnv(gym.Env):
    """See the module docstring (Gymnasium's sections)."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, object_set: str | ObjectSet = "train", *, touches: int = 10, n_directions: int = 48,
                 sensor: str = "probe", reward: str | None = None, n_visual: int = 200, kernel: str = "thin_plate",
                 chamfer: bool = False, render_mode: str | None = None, task: str = "shape", library=None,
                 reuse_starts: int = 1, spread_weight: float = GRASP_SPREAD_WEIGHT, tries: int = 2) -> None:
        if int(touches) != touches or touches < 1:
            raise InvalidArgumentError(f"touches must be a positive integer; received {touches!r}")
        if task not in TASKS:
            raise InvalidArgumentError(f"task must be one of {', '.join(TASKS)}; received {task!r}")
        reward = ("shape" if task == "shape" else "grasp") if reward is None else reward
        if task == "shape" and reward not in ("shape", "variance"):
            raise InvalidArgumentError(f"reward must be 'shape' or 'variance'; received {reward!r}")
        if task == "grasp" and reward != "grasp":
            raise InvalidArgumentError(f"the grasp task's reward is the grasp error ('grasp'); received reward={reward!r}")
        if not (isinstance(spread_weight, (int, float)) and spread_weight >= 0) or int(tries) != tries or tries < 1:
            raise InvalidArgumentError(f"spread_weight must be >= 0 and tries a positive integer; received "
                                       f"{spread_weight!r} and {tries!r}")
        self.spread_weight, self.tries = float(spread_weight), int(tries)
        from graspmoduli.hands.registry import HANDS

        if sensor != "probe" and sensor not in HANDS:
            raise InvalidArgumentError(f"sensor must be 'probe' or a hand ({', '.join(sorted(HANDS))}); "
                                       f"received {sensor!r}")
        if render_mode is not None:
            raise InvalidArgumentError(f"this environment does not render; received render_mode={render_mode!r}")
        self.objects = object_set if isinstance(object_set, ObjectSet) else load_object_set(object_set)
        self.touches, self.n_directions = int(touches), int(n_directions)
        self.sensor, self.reward_mode, self.n_visual, self.kernel = sensor, reward, int(n_visual), kernel
        self.with_chamfer = bool(chamfer)
        self.render_mode = None
        self.action_space = gym.spaces.Discrete(self.n_directions)
        self.task = task
        if int(reuse_starts) != reuse_starts or reuse_starts < 1:
            raise InvalidArgumentError(f"reuse_starts must be a positive integer; received {reuse_starts!r}")
        self.reuse_starts, self._start, self._uses = int(reuse_starts), None, 0
        self.observation_space = gym.spaces.Box(-OBSERVATION_CLIP, OBSERVATION_CLIP,
                                                shape=(observation_size(self.n_directions, task),), dtype=np.float32)
        self._library, self._hand, self._first = library, None, None
        if task == "grasp":
            from graspmoduli.hands.registry import load_hand
            from graspmoduli.library import GraspLibrary

            self._library = library if isinstance(library, GraspLibrary) else GraspLibrary.load(library)
            self._hand = load_hand(None)
            self._library.prototypes[0].grasps.check_hand(self._hand)
        self.explorer: TouchExplorer | None = None
        self._steps = 0
        self._e0 = self._e = 1.0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obj = options.get("object") if options else None  # a given ObjectModel, as it is (no pose drawn)
        if seed is None and obj is None and self._start is not None and self._uses < self.reuse_starts:
            self._uses += 1
            self.explorer, self._first = copy.deepcopy(self._start)
        else:
            self._fresh_start(obj)
        self._steps = 0
        self._e0 = self._e = self._error()
        return self.explorer.observation_vector(self.task), self._info(hit=None, contacts=0)

    def _fresh_start(self, obj) -> None:
        """Draw an object and pose (or take ``obj``), see it, and for the grasp task aim the explorer at its first
        grasp (redrawing up to 10 times); kept for ``reuse_starts``."""
        for _ in range(10 if self.task == "grasp" and obj is None else 1):
            self.explorer = start_episode(self.objects, self.np_random, obj=obj, touches=self.touches,
                                          n_directions=self.n_directions, sensor=self.sensor, n_visual=self.n_visual,
                                          kernel=self.kernel)
            if self.task == "shape" or self._aim():
                break
        else:
            name = self.explorer.obj.name
            self.explorer, self._first, self._start = None, None, None
            raise GraspModuliError("no prototype's grasp settled on the estimate of "
                                   + (f"the given object {name}" if obj is not None else "any of 10 drawn objects")
                                   + "; the grasp task needs a first grasp")
        if self.reuse_starts > 1:
            self._start, self._uses = copy.deepcopy((self.explorer, self._first)), 1

    def step(self, action):
        if self.explorer is None:
            raise InvalidArgumentError("call reset() before step()")
        if self._steps >= self.touches:
            raise InvalidArgumentError(f"the episode is over ({self.touches} touches made); call reset()")
        a = np.asarray(action)
        if a.size != 1 or not np.issubdtype(a.dtype, np.integer) or not self.action_space.contains(int(a.reshape(()))):
            raise InvalidArgumentError(
                f"action must be an integer in [0, {self.n_directions}); received {action!r}")
        res = self.explorer.touch(int(a.reshape(())))
        self._steps += 1
        e = self._error()
        reward = (self._e - e) / max(self._e0, 1e-3 if self.task == "grasp" else 1e-12)
        self._e = e
        terminated = self._steps >= self.touches
        return (self.explorer.observation_vector(self.task), float(reward), terminated, False,
                self._info(hit=res["hit"], contacts=len(res["contacts"])))

    # ------------------------------------------------------------------ helpers
    def _aim(self) -> bool:
        """The grasp task: aim the explorer at the library's best grasp on the view's estimate, as ``grasp`` does
        (:func:`~graspmoduli.library.aim_at_first_grasp`); False when no prototype's grasp settled."""
        from graspmoduli.library.matching import aim_at_first_grasp

        ex = self.explorer
        kw = {"w_spread": self.spread_weight} if self.spread_weight else {}
        aimed = aim_at_first_grasp(ex, self._library, self._hand, ex.gp, ex.obj.table_height, tries=self.tries,
                                   objective_kw=kw)
        if aimed is None:
            return False
        self._first = {"prototype": aimed[0], "quality": aimed[1]}
        return True

    def _error(self) -> float:
        ex = self.explorer
        if self.reward_mode == "grasp":
            return ex.grasp_error()
        return ex.proxy_error() if self.reward_mode == "shape" else ex.variance_error()

    def _info(self, *, hit, contacts: int) -> dict:
        ex = self.explorer
        info = {"object": ex.obj.name, "proxy_error_m": self._e if self.reward_mode == "shape" else math.nan,
                "variance_error": ex.variance_error(), "hit": hit, "contacts": contacts, "step": self._steps}
        if self.task == "grasp":
            info.update(grasp_error_m=self._e, prototype=self._first["prototype"])
        if self.with_chamfer:
            info["chamfer_m"] = ex.chamfer()
        return info
