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


FP16_PRECISIONS = ("16-mixed", "16")
"""Lightning's precisions with a gradient scaler (``16`` is ``16-mixed``'s old name): a fused
optimizer unscales the gradients by itself there. ``16-true`` and ``bf16-mixed`` scale
nothing."""


def check_fused_clipping(fused: bool, precision: str, gradient_clip_val: float | None) -> None:
    """Raises, naming the settings, where the optimizer is ``fused``
    (``model.module.optimizer.fused``) and the run clips gradients (``trainer.gradient_clip_val``)
    at a float16 ``precision``: Lightning cannot clip the gradients a fused optimizer unscales
    inside its step."""
    if fused and precision in FP16_PRECISIONS and (gradient_clip_val or 0) > 0:
        raise ValueError(
            f"model.module.optimizer.fused=true cannot train with trainer.precision={precision} "
            f"and trainer.gradient_clip_val={gradient_clip_val}: the fused optimizer unscales "
            "the float16 gradients inside its step, so they cannot be clipped before it; set "
            "model.module.optimizer.fused=false (or trainer.gradient_clip_val=0)"
        )
