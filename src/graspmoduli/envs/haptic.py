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

``Box(-5, 5, (4·D + 2,), float32)``: for each candidate k, in direction order,
``[|p_k − c| / s_max, log10(v_k) / 2, n_k · u_k, exp(−d_k / 1 cm)]`` — the predicted surface radius
along u_k (fraction of the ray length s_max), the log posterior variance at p_k, how squarely the GP
normal faces the approach direction, and the proximity d_k of p_k to the nearest touch made so far;
then ``[touches left / touches, misses / touches]``. Values are clipped to [−5, 5]. The vector is
:meth:`TouchExplorer.observation_vector() <graspmoduli.exploration.TouchExplorer.observation_vector>`.

## Rewards

``reward="shape"`` (default, privileged: simulation only): the decrease of the proxy shape error
(:meth:`~graspmoduli.exploration.TouchExplorer.proxy_error`, metres) divided by its value before the
first touch, so an episode's return is the fraction of the initial error removed. ``reward="variance"``
(no ground truth): the same with the mean candidate variance. Evaluation (``graspmoduli explore``)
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
sensor="probe", reward="shape", n_visual=200, kernel="thin_plate")``; ``object_set`` is a shipped
name (``"train"``, ``"heldout"``), a TOML path, or an :class:`~graspmoduli.exploration.ObjectSet`;
``sensor`` is ``"probe"`` (a point probe) or ``"sdh"`` (the hand closes its fingers; slower).
``info`` has ``object``, ``proxy_error_m``, ``variance_error``, ``hit``, ``contacts`` and, with
``chamfer=True`` given to ``make``, ``chamfer_m`` after every step (slow: marching cubes).

## Version History

* v0: initial version.
"""

from __future__ import annotations

import math
from typing import ClassVar

import gymnasium as gym
import numpy as np

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration.explorer import OBSERVATION_CLIP, TouchExplorer, observation_size, start_episode
from graspmoduli.exploration.object_sets import ObjectSet, load_object_set

__all__ = ["HapticExplorationEnv"]


class HapticExplorationEnv(gym.Env):
    """See the module docstring (Gymnasium's sections)."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, object_set: str | ObjectSet = "train", *, touches: int = 10, n_directions: int = 48,
                 sensor: str = "probe", reward: str = "shape", n_visual: int = 200, kernel: str = "thin_plate",
                 chamfer: bool = False, render_mode: str | None = None) -> None:
        if int(touches) != touches or touches < 1:
            raise InvalidArgumentError(f"touches must be a positive integer; received {touches!r}")
        if reward not in ("shape", "variance"):
            raise InvalidArgumentError(f"reward must be 'shape' or 'variance'; received {reward!r}")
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
        self.observation_space = gym.spaces.Box(-OBSERVATION_CLIP, OBSERVATION_CLIP,
                                                shape=(observation_size(self.n_directions),), dtype=np.float32)
        self.explorer: TouchExplorer | None = None
        self._steps = 0
        self._e0 = self._e = 1.0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obj = options.get("object") if options else None  # a given ObjectModel, as it is (no pose drawn)
        self.explorer = start_episode(self.objects, self.np_random, obj=obj, touches=self.touches,
                                      n_directions=self.n_directions, sensor=self.sensor, n_visual=self.n_visual,
                                      kernel=self.kernel)
        self._steps = 0
        self._e0 = self._e = self._error()
        return self.explorer.observation_vector(), self._info(hit=None, contacts=0)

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
        reward = (self._e - e) / max(self._e0, 1e-12)
        self._e = e
        terminated = self._steps >= self.touches
        return (self.explorer.observation_vector(), float(reward), terminated, False,
                self._info(hit=res["hit"], contacts=len(res["contacts"])))

    # ------------------------------------------------------------------ helpers
    def _error(self) -> float:
        ex = self.explorer
        return ex.proxy_error() if self.reward_mode == "shape" else ex.variance_error()

    def _info(self, *, hit, contacts: int) -> dict:
        ex = self.explorer
        info = {"object": ex.obj.name, "proxy_error_m": self._e if self.reward_mode == "shape" else math.nan,
                "variance_error": ex.variance_error(), "hit": hit, "contacts": contacts, "step": self._steps}
        if self.with_chamfer:
            info["chamfer_m"] = ex.chamfer()
        return info
