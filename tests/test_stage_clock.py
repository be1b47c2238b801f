"""The benchmark's cost per stage: exclusive wall times of patched functions, put back after."""

import time
from types import SimpleNamespace

from ptnet.tools.stage_clock import StageClock


class _Reader:
    @classmethod
    def read(cls) -> str:
        time.sleep(0.05)
        return cls.__name__


def test_a_stage_counts_its_own_time_only_and_every_function_comes_back():
    module = SimpleNamespace()

    def convert() -> str:
        time.sleep(0.005)
        return module.read()

    module.convert, module.read = convert, _Reader.read
    stages = {"convert": [(module, "convert")], "read": [(module, "read"), (_Reader, "read")]}
    with StageClock(stages) as clock:
        start = time.perf_counter()
        assert module.convert() == "_Reader" and _Reader.read() == "_Reader"
        total = time.perf_counter() - start
    assert module.convert is convert and module.read == _Reader.read
    assert "read" in vars(_Reader) and _Reader.read() == "_Reader"  # the class method is back
    assert clock.seconds["read"] >= 0.1  # two reads of 50 ms, one inside convert
    assert 0.005 <= clock.seconds["convert"] < 0.05  # convert's own 5 ms, not its read
    line = clock.line(total, runs=1)
    assert line.startswith("read ") and line.split(", ")[1].startswith("convert ")
    assert "other" in line
