"""``graspmoduli/HapticExploration-v0``: learn where to touch so the GP shape gets right fastest.

## Description

Each episode draws an object and a pose from an object set (``envs/train.toml`` by default), looks at it
once with the simulated depth camera (200 points), and fits the GP implicit surface (thin plate). Then
the agent makes ``touches`` haptic touches, one per step; each updates the GP by a rank-k Cholesky
update. The D candidate touches are points on the GP's current zero level set along D fixed
equal-area directions from the visual cloud's centre, approached along the GP normal (see
:mod:`graspmoduli.exploration.explorer` for the exact construction).

## Action Space

``Discrete(n_directions)`` (default 48): touch candidate k. Touching a candidate twice is allowed
(and usually wasteful: the ``touched`` feature tells the agent).

## Observation Space

``Box(-5, 5, (4·D + 2,), float32)``: for each candidate k, in direction order,
``[|p_k − c| / s_max, log10(v_k) / 2, n_k · u_k, exp(−d_k / 1 cm)]`` — the predicted surface radius
along u_k (fraction of the ray length s_max), the log posterior variance at p_k, how squarely the GP
normal faces the approach direction, and the proximity d_k of p_k to the nearest touch made so far;
then ``[touches left / touches, misses / touches]``. Values are clipped to [−5, 5].

## Rewards

``reward="shape"`` (default, privileged: simulation only): the decrease of the proxy shape error
(:meth:`~graspmoduli.exploration.TouchExplorer.proxy_error`, metres) divided by its value before the
first touch, so an episode's return is the fraction of the initial error removed. ``reward="variance"``
(no ground truth): the same with the mean candidate variance. Evaluation (``graspmoduli explore``)
reports the Chamfer distance, never the proxy.

## Starting State

One depth view, no touch; the object set, the object's sizes, yaw and offset, and the depth noise are
drawn from the ``seed`` given to ``reset`` (the same seed gives the same episode).
``reset(options={"object": obj})`` starts on a given :class:`~graspmoduli.objects.ObjectModel` instead.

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
from graspmoduli.exploration.explorer import TouchExplorer
from graspmoduli.exploration.object_sets import ObjectSet, load_object_set

__all__ = ["HapticExplorationEnv"]

_CLIP = 5.0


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
        if sensor not in ("probe", "sdh"):
            raise InvalidArgumentError(f"sensor must be 'probe' or 'sdh'; received {sensor!r}")
        if render_mode is not None:
            raise InvalidArgumentError(f"this environment does not render; received render_mode={render_mode!r}")
        self.objects = object_set if isinstance(object_set, ObjectSet) else load_object_set(object_set)
        self.touches, self.n_directions = int(touches), int(n_directions)
        self.sensor, self.reward_mode, self.n_visual, self.kernel = sensor, reward, int(n_visual), kernel
        self.with_chamfer = bool(chamfer)
        self.render_mode = None
        self.action_space = gym.spaces.Discrete(self.n_directions)
        self.observation_space = gym.spaces.Box(-_CLIP, _CLIP, shape=(4 * self.n_directions + 2,), dtype=np.float32)
        self.explorer: TouchExplorer | None = None
        self._steps = 0
        self._e0 = self._e = 1.0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obj = self.objects.sample(self.np_random)
        if options and options.get("object") is not None:
            obj = options["object"]  # a given ObjectModel, as it is (no pose drawn)
        ep_seed = int(self.np_random.integers(2**31 - 1))
        self.explorer = TouchExplorer(obj, n_directions=self.n_directions, sensor=self.sensor, n_visual=self.n_visual,
                                      kernel=self.kernel, seed=ep_seed)
        self._steps = 0
        self._e0 = self._e = self._error()
        return self._obs(), self._info(hit=None, contacts=0)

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
        return self._obs(), float(reward), terminated, False, self._info(hit=res["hit"], contacts=len(res["contacts"]))

    # ------------------------------------------------------------------ helpers
    def _error(self) -> float:
        ex = self.explorer
        return ex.proxy_error() if self.reward_mode == "shape" else ex.variance_error()

    def _obs(self) -> np.ndarray:
        ex = self.explorer
        c = ex.candidates()
        s_max = ex.ray_length
        if ex.haptic:
            h = np.asarray(ex.haptic)
            d = np.linalg.norm(c.points[:, None, :] - h[None], axis=-1).min(axis=1)
            near = np.exp(-d / 0.01)
        else:
            near = np.zeros(len(c.points))
        feats = np.stack([c.radius / s_max, np.log10(np.maximum(c.variance, 1e-12)) / 2,
                          np.einsum("ij,ij->i", c.normals, ex.directions), near], axis=1).ravel()
        extra = [(self.touches - self._steps) / self.touches, ex.misses / self.touches]
        return np.clip(np.concatenate([feats, extra]), -_CLIP, _CLIP).astype(np.float32)

    def _info(self, *, hit, contacts: int) -> dict:
        ex = self.explorer
        info = {"object": ex.obj.name, "proxy_error_m": self._e if self.reward_mode == "shape" else math.nan,
                "variance_error": ex.variance_error(), "hit": hit, "contacts": contacts, "step": self._steps}
        if self.with_chamfer:
            info["chamfer_m"] = ex.chamfer()
        return info
