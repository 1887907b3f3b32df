import os
import subprocess
import sys

import numpy as np
import pytest

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration import load_object_set, make_strategy, start_episode
from graspmoduli.exploration.evaluate import evaluate_strategies, explore_object
from graspmoduli.objects import make_object


def test_exploration_does_not_import_the_environments():
    code = ("import sys, graspmoduli.exploration, graspmoduli.exploration.evaluate, graspmoduli.exploration.policy; "
            "print(sorted(m for m in sys.modules if m.startswith('graspmoduli.envs')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ.copy(),
                         check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_evaluate_strategies_runs_start_episode_per_seed():
    objects = load_object_set("heldout")
    strategies = {"random": make_strategy("random"), "max_variance": make_strategy("max_variance")}
    r = evaluate_strategies(strategies, objects, touches=2, episodes=2, seed=3)
    assert r.seeds == [3, 4] and set(r.chamfer_mm) == {"random", "max_variance"}
    for x in r.chamfer_mm.values():
        assert x.shape == (2, 3) and np.isfinite(x).all() and (x > 0).all()
    # every strategy starts from the same depth view of the same object
    assert np.array_equal(r.chamfer_mm["random"][:, 0], r.chamfer_mm["max_variance"][:, 0])
    # episode 1 by hand: start_episode on default_rng(seed + 1), max-variance touches
    ex = start_episode(objects, np.random.default_rng(4), touches=2)
    assert r.objects[1] == ex.obj.name
    curve = [ex.chamfer() * 1000]
    for _ in range(2):
        ex.touch(int(np.argmax(ex.candidates().variance)))
        curve.append(ex.chamfer() * 1000)
    assert np.array_equal(r.chamfer_mm["max_variance"][1], curve)
    with pytest.raises(InvalidArgumentError, match="at least one strategy"):
        evaluate_strategies({}, objects)
    with pytest.raises(InvalidArgumentError, match="episodes and touches"):
        evaluate_strategies(strategies, objects, episodes=0)
    with pytest.raises(InvalidArgumentError, match="seed must be"):
        evaluate_strategies(strategies, objects, seed=-1)


def test_explore_object_touches_the_given_object():
    box = make_object("box")
    ex = explore_object(box, make_strategy("max_variance"), touches=3, seed=1)
    assert ex.obj is box and len(ex.touched) == 3 and ex.observation_with_touches().n_haptic == len(ex.haptic) > 0
    with pytest.raises(InvalidArgumentError, match="touches"):
        explore_object(box, make_strategy("random"), touches=0)
