# SPDX-License-Identifier: BSD-3-Clause
"""Small argument checks shared by the public API; each raises ParameterError naming the
argument and its value."""

from __future__ import annotations

import math
from typing import Any

from shearcast.errors import ParameterError

__all__ = ["finite", "unit"]


def finite(x: Any, name: str) -> float:
    """``x`` as a finite float (bools are rejected)."""
    if isinstance(x, bool):
        raise ParameterError(f"{name} must be a number, got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {v!r}")
    return v


def unit(x: Any, name: str) -> float:
    """``x`` as a float in [0, 1]."""
    v = finite(x, name)
    if not 0.0 <= v <= 1.0:
        raise ParameterError(f"{name} must be in [0, 1], got {v!r}")
    return v
