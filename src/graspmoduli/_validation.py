"""Input checks shared by the public boundaries (private module).

All checks raise the library's own exceptions (:mod:`graspmoduli.errors`) with the expected and the
received value; none uses ``assert`` (``python -O`` would strip it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from graspmoduli.errors import DegenerateInputError, InvalidArgumentError, InvalidPointsError


def as_points(
    points: Any,
    name: str = "points",
    *,
    min_count: int = 1,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
    batched: bool = False,
) -> torch.Tensor:
    """Validate and convert a point array to a tensor.

    Args:
        points: array-like of shape ``(N, 3)`` (or ``(*B, N, 3)`` when ``batched``).
        name: the argument's name, quoted in error messages.
        min_count: the least number N of points accepted.
        dtype: the returned tensor's dtype.
        device: the returned tensor's device (default: the input's, or CPU).
        batched: accept leading batch dimensions.

    Returns:
        A tensor of shape ``(N, 3)`` (or ``(*B, N, 3)``) with the requested dtype.

    Raises:
        InvalidPointsError: wrong shape, non-numeric dtype, fewer than ``min_count`` points, or NaN/inf.
    """
    if isinstance(points, torch.Tensor):
        t = points
    else:
        try:
            arr = np.asarray(points)
        except Exception as exc:  # ragged lists and the like
            raise InvalidPointsError(f"{name} must be an array of shape (N, 3); could not convert: {exc}") from exc
        if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
            raise InvalidPointsError(f"{name} must be numeric with shape (N, 3); received dtype {arr.dtype}")
        t = torch.as_tensor(arr)
    if t.is_complex() or t.dtype == torch.bool:
        raise InvalidPointsError(f"{name} must be real-valued; received dtype {t.dtype}")
    shape_txt = "(*B, N, 3)" if batched else "(N, 3)"
    if (t.ndim < 2) or (not batched and t.ndim != 2) or t.shape[-1] != 3:
        raise InvalidPointsError(f"{name} must have shape {shape_txt}; received shape {tuple(t.shape)}")
    if t.shape[-2] < min_count:
        raise InvalidPointsError(
            f"{name} must have shape {shape_txt} with N >= {min_count}; received shape {tuple(t.shape)}"
        )
    t = t.to(dtype=dtype, device=device if device is not None else t.device)
    finite = torch.isfinite(t).all(dim=-1)
    if not bool(finite.all()):
        bad = int((~finite).sum())
        first = tuple(int(i) for i in torch.nonzero(~finite)[0].tolist())
        raise InvalidPointsError(
            f"{name} must be finite; {bad} of {finite.numel()} points contain NaN or inf (first at index {first})"
        )
    return t


def check_spread(points: torch.Tensor, name: str = "points", *, rel_tol: float = 1e-6) -> None:
    """Raise if points are all duplicated or all collinear (rank < 2 after centring).

    Args:
        points: ``(N, 3)`` tensor.
        name: quoted in the message.
        rel_tol: singular values below ``rel_tol * largest`` count as zero.

    Raises:
        DegenerateInputError: fewer than two distinct points, or all points on one line.
    """
    centred = points - points.mean(dim=0, keepdim=True)
    s = torch.linalg.svdvals(centred)
    if s.numel() == 0 or float(s[0]) <= 1e-12:
        raise DegenerateInputError(
            f"{name} must contain at least 2 distinct points; all {points.shape[0]} points coincide"
        )
    rank = int((s > rel_tol * s[0]).sum())
    if rank < 2:
        raise DegenerateInputError(
            f"{name} must span at least a plane; all {points.shape[0]} points are collinear "
            f"(singular values {[round(float(v), 9) for v in s]})"
        )


def as_positive_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite positive float or raise :class:`InvalidArgumentError`."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(f"{name} must be a positive number; received {value!r}") from exc
    if not np.isfinite(v) or v <= 0:
        raise InvalidArgumentError(f"{name} must be a positive finite number; received {value!r}")
    return v
