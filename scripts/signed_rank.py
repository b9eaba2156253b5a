"""The Wilcoxon signed-rank statistic, shared by the docs' table scripts (fidelity-table.py,
testbed-table.py), which re-pair rows across sweeps.

`wilcoxon_less` is the sweeps' own one-tailed test (orchestrator/src/sweep/stats.rs, scipy's
`wilcoxon(a, b, alternative="less")`): the exact null distribution when at most 50 differences
are left with no zero and no tied magnitudes, else the normal approximation with zero
differences dropped, tie-corrected variance and no continuity correction. The other helpers
serve the two-sided normal approximations of fidelity-table.py's "effect" tables.
"""

import math

# The largest sample for which the exact null distribution is used (as the sweep, and scipy).
EXACT_MAX_N = 50


def ranks_of(d):
    """Average ranks of |d| (ties share the mean rank) and the tie correction sum(t^3 - t)."""
    n = len(d)
    order = sorted(range(n), key=lambda i: abs(d[i]))
    ranks = [0.0] * n
    tie_term = 0.0
    i = 0
    while i < n:
        j = i
        while j + 1 < n and abs(d[order[j + 1]]) == abs(d[order[i]]):
            j += 1
        for k in range(i, j + 1):
            ranks[order[k]] = (i + j) / 2 + 1
        t = j - i + 1
        tie_term += t ** 3 - t
        i = j + 1
    return ranks, tie_term


def variance(n, tie_term):
    """The variance of W under the null hypothesis, tie-corrected."""
    return n * (n + 1) * (2 * n + 1) / 24 - tie_term / 48


def w_minus(d, ranks):
    """The sum of the ranks of the negative differences."""
    return sum(r for r, x in zip(ranks, d) if x < 0)


def w_plus(d, ranks):
    """The sum of the ranks of the positive differences."""
    return sum(r for r, x in zip(ranks, d) if x > 0)


def exact_cdf(n, r_plus):
    """P(R+ <= r_plus) when each of the ranks 1..n is positive with probability 1/2: the number of
    subsets of {1..n} with sum at most r_plus, over 2^n (the sweep's knapsack count)."""
    largest = n * (n + 1) // 2
    counts = [0] * (largest + 1)
    counts[0] = 1
    for rank in range(1, n + 1):
        for total in range(rank * (rank + 1) // 2, rank - 1, -1):
            counts[total] += counts[total - rank]
    return sum(counts[: min(r_plus, largest) + 1]) / 2 ** n


def wilcoxon_less(pairs):
    """One-tailed p for "a < b" over (a, b) pairs, as the sweep computes it; None when every
    difference is zero."""
    all_d = [a - b for a, b in pairs]
    zeros = sum(1 for x in all_d if x == 0)
    d = [x for x in all_d if x != 0]
    n = len(d)
    if n == 0:
        return None
    ranks, tie_term = ranks_of(d)
    r_plus = w_plus(d, ranks)
    if n <= EXACT_MAX_N and zeros == 0 and tie_term == 0:
        # Without ties every rank is an integer, so R+ is too.
        return exact_cdf(n, int(r_plus))
    z = (r_plus - n * (n + 1) / 4) / math.sqrt(variance(n, tie_term))
    return 0.5 * math.erfc(-z / math.sqrt(2))


if __name__ == "__main__":
    # `python3 scripts/signed_rank.py` checks wilcoxon_less against the SciPy 1.17.1 values that
    # orchestrator/src/sweep/stats.rs's tests hold, so the scripts and the sweep give one p.
    def quarter_steps(n, positive):
        return [(100 + (1 if positive(i) else -1) * (i + 1) * 0.25, 100.0) for i in range(n)]

    cases = [
        ("exact n=5", list(zip([10, 12, 9, 15, 11], [11, 14, 8.5, 18, 11.7])), 0.0625),
        ("exact n=25", quarter_steps(25, lambda i: (i * 7) % 5 < 2), 0.162695974111557),
        ("exact n=50, small p", quarter_steps(50, lambda i: (i * 3) % 7 < 1), 5.225910093109576e-06),
        ("asymptotic n=51", quarter_steps(51, lambda i: (i * 7) % 5 < 2), 0.1468985331805579),
        ("integer ties n=40", [(500 + (i * 37) % 41, 510 + (i * 53) % 43) for i in range(40)], 0.00018790818569250698),
        ("zeros dropped", list(zip(range(1, 16), [1.0, 2.5, 3.0, 5.0, 4.2, 6.0, 9.0, 8.0, 8.7, 13.0, 11.0, 12.5, 16.0, 14.0, 19.0])),
         0.01890687650420323),
    ]
    for name, pairs, expected in cases:
        got = wilcoxon_less(pairs)
        assert abs(got - expected) <= 1e-9 * expected, f"{name}: got {got!r}, expected {expected!r}"
    assert wilcoxon_less([(1, 1), (2, 2)]) is None
    print(f"signed_rank: {len(cases) + 1} checks against SciPy passed")
