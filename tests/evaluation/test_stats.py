"""Paired bootstrap comparisons: coverage, ties, formatting."""

from __future__ import annotations

import numpy as np
import pytest

from topotorch.evaluation.stats import (
    format_comparison,
    format_mean_difference,
    format_number,
    format_percent,
    group_codes,
    paired_bootstrap,
    paired_bootstrap_columns,
    paired_mean_difference,
    paired_share_difference,
    resampled_medians,
    weighted_medians,
)


def test_ci_covers_the_true_median_difference_in_at_least_90_percent():
    # paired data whose per-track difference has a known population median (0.3):
    # baseline = ours + d, d ~ 0.3 + Laplace(0, 0.5) (median 0.3), ours heavy-tailed
    true_median = 0.3
    covered = 0
    for rep in range(200):
        rng = np.random.default_rng(rep)
        ours = rng.gamma(2.0, 1.0, size=120)
        d = true_median + rng.laplace(0.0, 0.5, size=120)
        c = paired_bootstrap(ours + d, ours, n_resamples=1000, seed=rep)
        lo, hi = c.median_diff_ci
        covered += lo <= true_median <= hi
    assert covered >= 180, covered


def test_a_clear_improvement_is_not_a_tie_and_no_difference_is():
    rng = np.random.default_rng(0)
    base = rng.gamma(2.0, 1.0, size=300)
    better = paired_bootstrap(base, 0.7 * base, seed=1)
    assert not better.tie and better.ci[0] > 0
    assert better.improvement == pytest.approx(0.3)
    assert better.better_share == 1.0
    noise = paired_bootstrap(base, base + rng.normal(0, 0.01, size=300), seed=1)
    assert noise.tie and noise.ci[0] <= 0 <= noise.ci[1]


def test_values_equal_but_for_rounding_are_no_win():
    """A track both sides predict alike, up to the last bits of a different order of
    operations, is no win for either: the share counts only real differences."""
    rng = np.random.default_rng(4)
    base = rng.gamma(2.0, 1.0, size=200)
    rounded = base * (1 + rng.choice([-1, 1], size=200) * 4e-16)
    assert (rounded != base).any()
    assert paired_bootstrap(base, rounded, seed=0).better_share == 0.0
    mixed = np.where(np.arange(200) < 50, 0.9 * base, rounded)  # a quarter truly better
    assert paired_bootstrap(base, mixed, seed=0).better_share == 0.25


def test_seeded_and_nan_pairs_left_out():
    rng = np.random.default_rng(3)
    a, b = rng.random(50), rng.random(50)
    assert paired_bootstrap(a, b, seed=5) == paired_bootstrap(a, b, seed=5)
    assert paired_bootstrap(a, b, seed=5) != paired_bootstrap(a, b, seed=6)
    a[:10] = np.nan
    c = paired_bootstrap(a, b, seed=5)
    assert c.n == 40 and np.isfinite(c.ci).all()
    empty = paired_bootstrap([np.nan], [1.0])
    assert empty.n == 0 and empty.tie


def test_columns_and_bad_shapes():
    rng = np.random.default_rng(0)
    base = rng.random((40, 3)) + 1
    comps = paired_bootstrap_columns(base, base * np.array([1.0, 0.5, 2.0]), n_resamples=200)
    assert [round(c.improvement, 6) for c in comps] == [0.0, 0.5, -1.0]
    with pytest.raises(ValueError, match="shapes"):
        paired_bootstrap([1.0, 2.0], [1.0])


def test_small_numbers_keep_significant_digits():
    assert format_number(0.000342) == "0.000342"
    assert format_number(5.57e-07) == "5.57e-07"
    assert format_number(3.4912) == "3.49"
    assert format_number(0.0) == "0"
    assert format_number(float("nan")) == "nan"
    assert format_percent(0.061) == "+6.1%"
    c = paired_bootstrap(np.full(20, 4e-7), np.full(20, 1e-7), n_resamples=50)
    line = format_comparison("kld", "50%", c)
    assert line.startswith("KLD 50%: +75.0% [+75.0, +75.0], ours better on 100%")
    assert "1e-07 vs 4e-07" in line


# --- the grouped bootstrap: whole groups resampled (the windows of one pedestrian) -----


def test_one_item_per_group_is_the_plain_bootstrap_draw_for_draw():
    rng = np.random.default_rng(4)
    a, b = rng.gamma(2.0, 1.0, 61), rng.gamma(2.0, 1.0, 61)
    groups = [f"ped{i}" for i in range(61)]
    assert paired_bootstrap(a, b, 300, seed=2, groups=groups) == paired_bootstrap(a, b, 300,
                                                                                 seed=2)
    # the means, up to the order of summation
    assert paired_mean_difference(a, b, 300, 2, groups=groups).ci == \
        pytest.approx(paired_mean_difference(a, b, 300, 2).ci, rel=1e-12)
    assert paired_share_difference(a > 2, b > 2, 300, 2, groups=groups).ci == \
        pytest.approx(paired_share_difference(a > 2, b > 2, 300, 2).ci, rel=1e-12)


def test_copies_within_a_group_count_once():
    # 15 pedestrians, each seen in 8 identical windows: resampling pedestrians gives the
    # intervals of the 15 values themselves, exactly; resampling windows would pretend
    # there were 120 independent values and give narrower ones
    rng = np.random.default_rng(7)
    base, ours = rng.gamma(2.0, 1.0, 15), rng.gamma(2.0, 1.0, 15)
    rep = np.repeat(np.arange(15), 8)
    groups = [f"p{g}" for g in rep]
    grouped = paired_bootstrap(base[rep], ours[rep], 500, seed=3, groups=groups)
    assert grouped.ci == paired_bootstrap(base, ours, 500, seed=3).ci
    assert grouped.median_diff_ci == paired_bootstrap(base, ours, 500, seed=3).median_diff_ci
    means = paired_mean_difference(base[rep], ours[rep], 500, 3, groups=groups)
    assert means.ci == pytest.approx(paired_mean_difference(base, ours, 500, 3).ci)
    naive = paired_mean_difference(base[rep], ours[rep], 500, 3)
    assert naive.ci[1] - naive.ci[0] < 0.6 * (means.ci[1] - means.ci[0])


def test_weighted_medians_are_the_medians_of_the_expanded_samples():
    rng = np.random.default_rng(0)
    values = rng.normal(size=9)
    counts = rng.integers(0, 4, size=(200, 9))
    counts[:, 0] += 1  # every row holds something
    got = weighted_medians(values, counts)
    want = [np.median(np.repeat(values, c)) for c in counts]
    np.testing.assert_array_equal(got, want)
    codes, n = group_codes(["b", "a", "b", "c", "a"])
    assert codes.tolist() == [0, 1, 0, 2, 1] and n == 3  # numbered by first appearance


@pytest.mark.parametrize("n", [1, 2, 7, 8])
def test_resampled_medians_are_numpys_medians_of_the_resamples(n):
    rng = np.random.default_rng(n)
    values = np.round(rng.normal(size=n), 1)  # ties among the values
    idx = rng.integers(0, n, size=(300, n))
    np.testing.assert_array_equal(resampled_medians(values, idx),
                                  np.median(values[idx], axis=1))


def test_groups_of_unequal_size_left_out_with_their_nan_pairs():
    rng = np.random.default_rng(1)
    a, b = rng.random(40), rng.random(40)
    groups = [f"g{i % 7}" for i in range(40)]
    a[:5] = np.nan
    c = paired_bootstrap(a, b, 200, seed=1, groups=groups)
    assert c.n == 35 and np.isfinite(c.ci).all()
    with pytest.raises(ValueError, match="one label per item"):
        paired_bootstrap(a, b, groups=groups[:-1])
    d = paired_mean_difference(a, b, 200, 1, groups=groups)
    assert d.n == 35 and d.difference == pytest.approx(np.nanmean(a) - np.mean(b[5:]))
    line = format_mean_difference("ade", "t=8", d, "linear")
    assert line.startswith("mean ADE t=8 vs linear: ours ")


def test_values_equal_but_for_rounding_pair_as_a_tie():
    """The same predictions summed in another order differ in the last bits: every paired
    comparison calls them equal, a tie with a zero interval, not a difference of 1e-16."""
    rng = np.random.default_rng(5)
    base = rng.uniform(0.5, 2.0, size=200)
    ours = base * (1.0 - 2e-16 * rng.integers(1, 4, size=200))  # lower by an ulp or so
    assert (ours < base).any()
    med = paired_bootstrap(base, ours)
    assert med.tie and med.ci == (0.0, 0.0) and med.better_share == 0.0
    mean = paired_mean_difference(base, ours)
    assert mean.tie and mean.ci == (0.0, 0.0) and mean.difference == 0.0
    assert paired_share_difference(base, ours).ci == (0.0, 0.0)
    # a real difference, however small against the values, is still one
    assert not paired_mean_difference(base, base * (1.0 - 1e-6)).tie
