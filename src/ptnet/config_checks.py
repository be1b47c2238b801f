"""Value checks that name the parameter and the allowed range."""

from __future__ import annotations


def require_at_least(name: str, value: float, minimum: float) -> None:
    """Raise ``ValueError`` naming the parameter ``name`` unless ``value >= minimum``."""
    if not value >= minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
