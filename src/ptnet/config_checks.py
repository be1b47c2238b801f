"""Config-value checks that name the key and the allowed range."""

from __future__ import annotations


def require_at_least(key: str, value: float, minimum: float) -> None:
    """Raise ``ValueError`` naming ``key`` unless ``value >= minimum``."""
    if not value >= minimum:
        raise ValueError(f"{key} must be >= {minimum}, got {value}")
