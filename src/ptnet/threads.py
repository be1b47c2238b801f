"""Intra-op thread counts of torch and of the fused rollout's numba, set once per process."""

from __future__ import annotations

import torch

from ptnet.config_checks import require_at_least


def set_threads(threads: int | None) -> int:
    """Set torch's intra-op thread count (and numba's, for the fused Pure Pursuit rollout) to
    ``threads``, or keep torch's default (all cores) for None; returns the count in force."""
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int):
            raise ValueError(f"threads must be a positive integer or null, got {threads!r}")
        require_at_least("threads", threads, 1)
    count = torch.get_num_threads() if threads is None else threads
    try:
        import numba

        from ptnet.models.decoders import pure_pursuit_fused  # noqa: F401  (starts numba's threads)
    except ImportError:
        pass
    else:
        numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(count)
    return torch.get_num_threads()
