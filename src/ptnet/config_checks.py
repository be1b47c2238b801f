"""Value checks that name the parameter and the allowed range."""

from __future__ import annotations

import math
from numbers import Real


def require_at_least(name: str, value: float, minimum: float) -> None:
    """Raise ``ValueError`` naming the parameter ``name`` unless ``value >= minimum``."""
    if not value >= minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")


def require_count(
    name: str, value, minimum: int = 0, maximum: int | None = None, noun: str = "whole number"
) -> int:
    """``value`` as an ``int``; raises ``ValueError`` naming the parameter ``name`` (``"{name}
    must be a {noun} >= {minimum}, got ..."``) unless it is a whole number from ``minimum`` to
    ``maximum`` (None: no upper bound): an int, or a float without a fraction (a YAML ``3.0``),
    never a bool."""
    whole = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    top = math.inf if maximum is None else maximum
    if not (whole and value == int(value) and minimum <= value <= top):
        span = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"
        raise ValueError(f"{name} must be a {noun} {span}, got {value!r}")
    return int(value)
