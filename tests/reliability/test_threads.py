"""One seed, one result: reconstruct + plan, the GP's rank-k update and a transfer give bit-identical results with
one and two torch threads.

Each run is a fresh process (``torch.set_num_threads`` and ``OMP_NUM_THREADS`` set before any work, as a user
would), so nothing is shared between them but the code. Before the sections were pinned to one thread
(graspmoduli._threads), MKL's Cholesky factor of the GP and its ``Xᵀ α`` sums differed in the last bits and
the planner and the transfer ended at other grasps.
"""

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import copy, json, sys
import numpy as np
import torch
n = int(sys.argv[1])
torch.set_num_threads(n)
import graspmoduli as gm
from graspmoduli.planning import plan_grasp, transfer_hand
from graspmoduli.surfaces.paths import fit_shape_pair

def bits(t):
    return t.detach().contiguous().numpy().tobytes().hex()

out = {}
rec = gm.reconstruct("cylinder", seed=0)
gp = rec.surface
x, obj, info = plan_grasp(gp, gp.frame.bounds_world(), chains=4, iters=20, refine=30, seed=0)
with torch.no_grad():
    terms = obj.terms(x)
out["plan_x"], out["plan_Q"] = bits(x), float(obj.quality(terms)[0]).hex()
out["plan_energy"] = float(info["energy"]).hex()
grown = copy.deepcopy(gp)  # a verify round's rank-k update: felt contacts as new surface points
grown.add_observations(rec.observation.points[:12] + 0.003)
out["update_alpha"] = bits(grown.alpha)

src, tgt = gm.reconstruct("box", seed=0), gm.reconstruct("cylinder", seed=1)
path = fit_shape_pair(src.observation, tgt.observation, kernel=src.kernel)
x0, _, _ = plan_grasp(path.at(0.0), path.frame.bounds_world(), chains=2, iters=5, refine=10, seed=0)
trace = transfer_hand(path, x0, np.linspace(0.0, 1.0, 4), iters=8, track=True)
out["transfer_x"] = [bits(s.x) for s in trace]
out["transfer_Q"] = [float(s.quality[0]).hex() for s in trace]
out["threads_after"] = torch.get_num_threads()
print("RESULT " + json.dumps(out))
"""


def _start(threads: int) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return subprocess.Popen([sys.executable, "-c", CHILD, str(threads)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _result(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


@pytest.mark.slow
def test_one_and_two_threads_give_the_same_bits():
    procs = [_start(1), _start(2)]  # side by side: the pinned sections use one core each
    one, two = (_result(p) for p in procs)
    assert one["threads_after"] == 1 and two["threads_after"] == 2  # the caller's count is restored
    for key in ("plan_x", "plan_Q", "plan_energy", "update_alpha", "transfer_x", "transfer_Q"):
        assert one[key] == two[key], key


def test_fixed_threads_restores_the_callers_count():
    import torch

    from graspmoduli._threads import REPRODUCIBLE_THREADS, fixed_threads, reproducible

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with fixed_threads():
            assert torch.get_num_threads() == REPRODUCIBLE_THREADS
        assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError), fixed_threads():
            raise RuntimeError("inside")
        assert torch.get_num_threads() == 2
        assert reproducible(torch.get_num_threads)() == REPRODUCIBLE_THREADS
    finally:
        torch.set_num_threads(before)
