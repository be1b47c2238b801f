"""The benchmark's report line never fails on a figure: a zero or missing reference prints
"n/a" and the verdict follows the target's direction."""

from ptnet.tools.bench import report


def test_a_zero_or_missing_reference_prints_n_a_and_goes_on(capsys):
    assert "ratio   n/a" in report("peak memory", 12.0, 0.0, None, unit="MiB")
    assert "ratio   n/a" in report("peak memory", 5.46, 0.0039, None, unit="MiB")  # prints 0.00
    assert "ratio   n/a" in report("peak memory", None, 3.0, 1.3, unit="MiB")
    line = report("missing", 1.0, None, 1.3)
    assert "n/a" in line and "MISSES" not in line
    assert capsys.readouterr().out.count("n/a") >= 3


def test_targets_read_at_most_or_at_least():
    assert report("step", 0.012, 0.010, 1.3).endswith("(target <= 1.3) ok")
    assert report("step", 0.020, 0.010, 1.3).endswith("MISSES 1.3x")
    assert report("it/s", 9.0, 10.0, 0.95, unit="it/s", at_least=True).endswith("MISSES 0.95x")
    assert report("it/s", 9.8, 10.0, 0.95, unit="it/s", at_least=True).endswith(
        "(target >= 0.95) ok"
    )
