"""The Wilcoxon signed-rank statistic with the normal approximation, shared by the docs' table
scripts (fidelity-table.py, testbed-table.py). The sweeps compute their own p-values in Rust
(orchestrator/src/sweep/stats.rs); these scripts re-pair rows across sweeps.
"""

import math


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
