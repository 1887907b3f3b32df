"""Results that do not depend on the thread count: numerically sensitive sections run with one torch thread.

torch's CPU kernels, and MKL's BLAS and LAPACK (which ``torch.set_num_threads`` also sets), split some
computations among threads and so sum in another order with another thread count. Measured on the pipeline
(1 against 2 threads, MKL 2024.2): the Cholesky factor of a GP's 221 x 221 kernel matrix differs by 2e-12,
the product ``Xᵀ α`` of a path's 442 training points by 9e-17, and the planner and the transfer amplify
such bits into another grasp (reconstruct cylinder + plan at the defaults: Q 0.0988 with one thread, 0.1059
with two); dot products and sums differ too beyond a few thousand elements or with more threads. The kernel
matrices, the row-parallel matrix products, the hand kinematics and the annealing's arithmetic agree bit
for bit.

So the library's result-making sections — GP factorisations, the planner, the transfer, the grasp objective
and the optimisers — run under :func:`fixed_threads` (:func:`reproducible` for a whole function): one
thread, whatever the caller's ``torch.set_num_threads``, which is restored afterwards. What that costs and
saves on the 2-core development machine: docs/design/optimizers.md ("Thread count").
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import torch

__all__ = ["REPRODUCIBLE_THREADS", "fixed_threads", "reproducible"]

#: the intra-op thread count of the sections whose results would otherwise depend on it
REPRODUCIBLE_THREADS = 1

F = TypeVar("F", bound=Callable)


@contextmanager
def fixed_threads(n: int = REPRODUCIBLE_THREADS) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)`` and restore the caller's count afterwards (on an
    exception too); nested blocks cost one ``get_num_threads`` call (~1 µs; switching ~3 µs). The count is
    process-wide: torch work in other Python threads meanwhile runs with ``n`` threads too."""
    before = torch.get_num_threads()
    if before == n:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def reproducible(fn: F) -> F:
    """``fn`` run under :func:`fixed_threads` (its result then does not depend on the caller's thread count)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with fixed_threads():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
