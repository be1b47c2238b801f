"""The splits of the town's AV2 export: scenarios per split, and logs assigned to the splits in
order, chunk by chunk as they are generated (no log in two splits), for
:mod:`ptnet.data.sources.synthetic.export_av2`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from ptnet.config_checks import require_count

SPLITS = ("train", "val", "test")


def split_targets(num_scenarios: int, val: float, test: float) -> dict[str, int]:
    """Scenarios per split: ``round(val N)`` val, ``round(test N)`` test, the rest train.

    Raises:
        ValueError: if the fractions are outside [0, 1) or leave no training scenario.
    """
    num_scenarios = require_count("scenarios", num_scenarios, 1, noun="scenario count")
    for name, fraction in (("val", val), ("test", test)):
        if not 0.0 <= fraction < 1.0:
            raise ValueError(f"{name} must be a fraction in [0, 1), got {fraction}")
    targets = {"val": round(val * num_scenarios), "test": round(test * num_scenarios)}
    targets["train"] = num_scenarios - targets["val"] - targets["test"]
    if targets["train"] < 1:
        raise ValueError(f"val={val} and test={test} leave no training scenario")
    return {split: targets[split] for split in SPLITS}


class _SplitFiller:
    """The greedy of :func:`assign_logs`, one log at a time."""

    def __init__(self, targets: dict[str, int]) -> None:
        self.targets = targets
        self.remaining = dict(targets)

    @property
    def full(self) -> bool:
        """True once every split has its scenarios."""
        return not any(self.remaining.values())

    def take(self, windows: int) -> tuple[str, int]:
        """Split and number of windows taken of the next log, which has ``windows`` usable."""
        open_splits = [s for s in SPLITS if self.remaining[s] > 0]
        if not open_splits or windows == 0:
            return "", 0
        split = max(open_splits, key=lambda s: self.remaining[s] / self.targets[s])
        take = min(windows, self.remaining[split])
        self.remaining[split] -= take
        return split, take


def assign_logs(windows: Sequence[int], targets: dict[str, int]) -> list[tuple[str, int]]:
    """Split and number of windows taken of each log, in order, until every split is full.

    Each log goes to the split with the largest remaining share (remaining / target, ties to
    the first of :data:`SPLITS`) and gives it ``min(windows, remaining)`` windows; logs after
    all splits are full get ``("", 0)``. Log ``l``'s share depends on logs ``0 .. l`` only, so
    the logs can be assigned chunk by chunk.

    Args:
        windows: usable windows of each log.
        targets: scenarios per split.
    """
    filler = _SplitFiller(targets)
    return [filler.take(count) for count in windows]


class LogAssignment:
    """:func:`assign_logs` over the logs chunk by chunk, in order, as they are generated.

    ``first_logs`` is the number of logs the splits are expected to need (the exporter first
    generated that many and doubled it until the splits were full, which fixes the manifest's
    ``num_logs`` and the error for a town without focal vehicles).
    """

    def __init__(self, targets: dict[str, int], first_logs: int) -> None:
        self.filler = _SplitFiller(targets)
        self.first_logs = first_logs
        self.assigned_logs = 0
        self.first_logs_usable = False
        self.filling_log = -1

    @property
    def full(self) -> bool:
        """True once every split has its scenarios."""
        return self.filler.full

    def take(self, logs: range, windows: Sequence[int]) -> list[tuple[str, int]]:
        """Split and number of windows taken of each of ``logs`` (the next logs in order, with
        ``windows`` usable windows each), ``("", 0)`` once the splits are full.

        Raises:
            ValueError: once the first ``first_logs`` logs are assigned, if none of them has a
                window with a focal candidate.
        """
        taken = []
        for log, count in zip(logs, windows, strict=True):
            self.first_logs_usable |= log < self.first_logs and count > 0
            was_full = self.filler.full
            taken.append(self.filler.take(count))
            if self.filler.full and not was_full:
                self.filling_log = log
        self.assigned_logs = logs.stop
        if self.assigned_logs >= self.first_logs and not self.first_logs_usable:
            raise ValueError(
                f"no window of {self.first_logs} logs has a vehicle that moves to be focal"
            )
        return taken

    @property
    def num_logs(self) -> int:
        """``first_logs`` doubled until the log that filled the splits is among them (once
        :attr:`full`)."""
        num_logs = self.first_logs
        while num_logs <= self.filling_log:
            num_logs *= 2
        return num_logs


def log_chunks(first_logs: int, chunk_logs: int) -> Iterator[range]:
    """Consecutive ranges of at most ``chunk_logs`` logs from log 0, one of them ending at
    ``first_logs`` (the logs the splits are expected to need)."""
    start = 0
    while True:
        stop = start + chunk_logs
        if start < first_logs < stop:
            stop = first_logs
        yield range(start, stop)
        start = stop
