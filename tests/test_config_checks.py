"""The shared value checks: whole-number settings name the setting and the range."""

from __future__ import annotations

import math

import pytest

from ptnet.config_checks import require_count


@pytest.mark.parametrize(("value", "expected"), [(0, 0), (3, 3), (3.0, 3), (6, 6)])
def test_a_whole_number_in_range_is_returned_as_an_int(value, expected):
    count = require_count("modes", value, 0, 6, "mode count")
    assert count == expected and type(count) is int


@pytest.mark.parametrize("value", [-1, 7, 1.5, True, False, math.nan, math.inf, "3", None])
def test_anything_else_is_refused_naming_the_setting_and_the_range(value):
    with pytest.raises(ValueError, match=r"^modes must be a mode count from 0 to 6, got "):
        require_count("modes", value, 0, 6, "mode count")


def test_without_an_upper_bound_the_message_gives_the_minimum():
    assert require_count("workers", 10**9, 1) == 10**9
    with pytest.raises(ValueError, match=r"^workers must be a whole number >= 1, got 0$"):
        require_count("workers", 0, 1)


def test_an_upper_bound_of_zero_is_a_bound():
    assert require_count("retries", 0, 0, 0) == 0
    with pytest.raises(ValueError, match=r"^retries must be a whole number from 0 to 0, got 1$"):
        require_count("retries", 1, 0, 0)


def test_ranked_modes_must_be_a_whole_count():
    from ptnet.metrics.leaderboards import Av2Suite

    with pytest.raises(ValueError, match=r"^modes must be a mode count >= 1, got 6.5$"):
        Av2Suite(modes=6.5)
