"""Wilson score intervals of success rates."""

import pytest

from flymimic.common.stats import wilson_interval


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        (0, 20, 0.0, 0.1611),
        (20, 20, 0.8389, 1.0),
        (10, 20, 0.2993, 0.7007),
        (1, 5, 0.0362, 0.6245),
    ],
)
def test_wilson_interval_matches_published_values(k, n, lo, hi):
    # values of the Wilson score interval at z = 1.96
    # (e.g. statsmodels proportion_confint(method="wilson"))
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_wilson_interval_contains_the_estimate_and_narrows_with_n():
    for n in (5, 20, 100):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert wilson_interval(0, 0) == (0.0, 1.0)
    widths = [(lambda c: c[1] - c[0])(wilson_interval(n // 2, n)) for n in (10, 40, 160)]
    assert widths[0] > widths[1] > widths[2]
