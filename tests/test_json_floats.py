"""Floats in the JSON outputs are the values computed, written in their shortest repr, without the noise of
the arithmetic that got there: a time on the sample grid is its sample count over the rate (2.639, not
2.6390000000000002), 10 % of 0.4 s is 0.04, the mean of equal values is that value."""

from __future__ import annotations

import numpy as np

from drsc_rt import scenario as S
from drsc_rt.study import outputs, tune


def test_a_span_of_samples_is_its_count_over_the_rate():
    assert 2639 * 0.001 != 2.639  # the noise the helper removes
    assert S._samples_s(2639 * 0.001, 0.001) == 2.639
    assert S._samples_s(0.0, 0.001) == 0.0
    assert S._samples_s(3 * 0.00025, 0.00025) == 0.00075
    dt = 1 / 3000.7  # not a whole number of hertz: n * dt
    assert S._samples_s(7 * dt, dt) == 7 * dt


def test_the_summary_times_are_on_the_grid_in_their_shortest_repr():
    s = S.summary(S.simulate(S.load("path1")))
    for key in ("settle_time_s", "added_time_s"):
        ms = round(s[key] * 1000)
        assert s[key] == ms / 1000, (key, s[key])  # a whole number of 1 ms samples, written as such
        assert len(repr(s[key])) <= 6, (key, s[key])


def test_the_saturation_limit_and_means_carry_no_noise():
    tuner = tune.Tuner("path1", controller="drsc", params=tune.parse_params("k", "drsc"), trials=1)
    assert tuner.move_s == 0.4 and tuner.move_s * tune.SATURATION_SHARE == 0.04000000000000001
    assert tuner.saturation_limit_s == 0.04
    for value, n in ((1.847, 3), (0.1, 3), (0.3, 10), (0.7, 3)):
        assert np.full(n, value).mean() != value  # numpy's sum carries the noise
        assert outputs._stats(np.full(n, value))["mean"] == value
