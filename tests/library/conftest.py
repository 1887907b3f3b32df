"""A tiny grasp library, built once per test run (four shapes of the training set, two candidates)."""

from __future__ import annotations

import pytest

from graspmoduli.library import BuildSettings, build_library

#: a tiny build: four shapes of the training set, two candidates, a short planner
TINY = BuildSettings(shapes=4, candidates=2, neighbours=1, grasps=2, prototypes=2, chains=8, iters=40, refine=60)


@pytest.fixture(scope="session")
def serial_library(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial_library")
    build_library("train", out, TINY, serial=True, progress=False)
    return out
