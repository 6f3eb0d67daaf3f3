"""Table 1: feature values of tracks and the L1 distance of their histograms."""

import numpy as np
import pytest

from flymimic.flies.eval.histograms import (
    BIN_SIZES,
    FEATURES,
    feature_values,
    histogram_l1,
    histogram_pair,
)


def test_histogram_l1_of_identical_data_is_0_and_of_disjoint_data_is_2():
    rng = np.random.default_rng(0)
    a = rng.normal(10, 3, 500)
    assert histogram_l1(a, a.copy()) == 0.0
    assert histogram_l1(a, a + 1000) == pytest.approx(2.0)
    assert 0 < histogram_l1(a, rng.normal(11, 3, 500)) < 2


def test_bins_are_one_unit_wide_and_aligned():
    edges, pa, pb = histogram_pair(np.array([0.2, 0.7, 2.5]), np.array([1.1]))
    np.testing.assert_array_equal(edges, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(pa, [2 / 3, 0, 1 / 3])
    np.testing.assert_allclose(pb, [0, 1, 0])
    assert set(BIN_SIZES) == set(FEATURES) and set(BIN_SIZES.values()) == {1.0}
    # 0.4 px apart: one bin; 0.4 rad apart is 23 degrees: different bins
    assert histogram_l1([5.1], [5.5]) == 0.0


def test_features_use_pixels_and_degrees():
    s = np.zeros((2, 3, 9))  # two flies, three frames
    s[0, :, 0] = [0.0, 3.0, 3.0]  # fly 0 moves 3 px then stops
    s[0, :, 2] = [0.0, 0.0, np.pi / 2]  # then turns 90 degrees
    s[1, :, 0] = 10.0
    s[0, :, 4] = -np.pi / 6
    f = feature_values(s, 65.0)
    np.testing.assert_allclose(f["speed"], [3, 0, 0, 0])
    np.testing.assert_allclose(f["ang_speed"], [0, 90, 0, 0])
    np.testing.assert_allclose(f["wing_l_ang"][:3], -30)
    np.testing.assert_allclose(f["dist_flies"], [10, 7, 7])
    np.testing.assert_allclose(f["dist_wall"][3:], 55)
