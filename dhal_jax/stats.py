"""How sure a success rate is: intervals and tests for the evaluation's episode counts.

A success rate from 100 episodes near 50 % is known to about +-10 points (95 %), so two
evaluations can differ by several points without any change in the policy or the world.
``wilson`` is the interval of one rate (scipy's Wilson score interval), ``difference`` the
interval of the difference of two independent rates (Newcombe's hybrid score method, built
from the two Wilson intervals; Newcombe, Statistics in Medicine 17, 1998, method 10), and
``mcnemar`` the exact test of paired episodes (same seeds, hence the same starting states
and randomisation): only the episodes whose outcome flips carry information.
"""

import math

from scipy import stats

#: Confidence level of every interval here.
LEVEL = 0.95


def wilson(successes: int, n: int) -> tuple:
    """95 % Wilson score interval (low, high) of ``successes`` out of ``n`` trials."""
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=LEVEL, method="wilson")
    return float(ci.low), float(ci.high)


def difference(k_a: int, n_a: int, k_b: int, n_b: int) -> tuple:
    """(estimate, low, high): 95 % interval of rate b - rate a (Newcombe's hybrid score)."""
    p_a, p_b = k_a / n_a, k_b / n_b
    lo_a, hi_a = wilson(k_a, n_a)
    lo_b, hi_b = wilson(k_b, n_b)
    d = p_b - p_a
    return d, d - math.hypot(p_b - lo_b, hi_a - p_a), d + math.hypot(hi_b - p_b, p_a - lo_a)


def mcnemar(outcomes_a: str, outcomes_b: str) -> dict:
    """Exact McNemar test of two paired outcome strings ("1" success, "0" failure per episode):
    the episodes that only a or only b won, and the two-sided p-value that both rates agree."""
    if len(outcomes_a) != len(outcomes_b):
        raise ValueError(f"paired outcomes need equal episode counts, got {len(outcomes_a)} and {len(outcomes_b)}")
    only_a = sum(a == "1" and b == "0" for a, b in zip(outcomes_a, outcomes_b))
    only_b = sum(a == "0" and b == "1" for a, b in zip(outcomes_a, outcomes_b))
    p = stats.binomtest(only_a, only_a + only_b).pvalue if only_a + only_b else 1.0
    return {"only_a": only_a, "only_b": only_b, "p_value": float(p)}


def episodes_for(rate: float, tolerance: float) -> int:
    """Least episodes per evaluation for which two evaluations that both score ``rate`` get a
    ``difference`` interval within +-``tolerance`` (rates, not points)."""
    def resolved(n: int) -> bool:
        k = int(round(rate * n))
        d, low, high = difference(k, n, k, n)
        return high - d <= tolerance and d - low <= tolerance

    lo, hi = 0, 16                  # resolved(hi) and not resolved(lo) (n = 0 never is)
    while not resolved(hi):
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if resolved(mid) else (mid, hi)
    return hi
