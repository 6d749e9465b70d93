"""Paired two-sample tests in R's conventions: Student's t and Wilcoxon's signed rank.

:func:`signed_rank_test` reproduces R's ``wilcox.test(x, y, paired = TRUE)`` (two-sided):
its statistic V is the sum of the ranks of |d| over the positive differences d = x - y,
zeros dropped and ties given average ranks. ``scipy.stats.wilcoxon`` reports
min(V, n(n+1)/2 - V) for a two-sided test instead; the p-values agree. The exact p-value
(the null distribution of V by enumeration of the 2^n sign patterns, as R's ``psignrank``)
is used when there are fewer than 50 non-zero differences, no ties and no zeros; otherwise
the normal approximation with the tie-corrected variance
n(n+1)(2n+1)/24 - sum(t^3 - t)/48 and a continuity correction of 0.5, as R does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..errors import InputError

__all__ = ["EXACT_LIMIT", "SignedRankResult", "paired_t_test", "signed_rank_test"]

#: R computes the exact signed-rank p-value below this many non-zero differences.
EXACT_LIMIT = 50


@dataclass(frozen=True)
class SignedRankResult:
    """Wilcoxon signed-rank test of paired differences (two-sided), R's convention.

    Attributes
    ----------
    V : float
        Sum of the ranks of |d| over the positive differences (R's statistic).
    n : int
        Number of non-zero differences (those ranked).
    p_value : float
        Two-sided p-value.
    p_method : {"exact", "normal-approximation"}
    z : float
        Standardised statistic of the normal approximation (NaN when exact).
    rank_biserial : float
        Matched-pairs rank-biserial correlation (W+ - W-) / (W+ + W-) (Kerby 2014), in [-1, 1].
    ties, zeros : bool
        Whether tied |d| or zero differences were present.
    """

    V: float
    n: int
    p_value: float
    p_method: str
    z: float
    rank_biserial: float
    ties: bool
    zeros: bool

    @property
    def scipy_statistic(self) -> float:
        """min(W+, W-): the statistic ``scipy.stats.wilcoxon`` reports for a two-sided test."""
        return min(self.V, self.n * (self.n + 1) / 2.0 - self.V)


def paired_t_test(differences) -> tuple[float, float, float]:
    """Paired Student t-test on differences: (t, df, two-sided p).

    t = mean(d) / (sd(d) / sqrt(n)), df = n - 1, p = 2 P(T_df >= |t|) (Student 1908).
    """
    d = _finite_array(differences, "differences")
    n = len(d)
    if n < 2:
        raise InputError("the paired t-test needs at least 2 differences")
    sd = float(np.std(d, ddof=1))
    if sd == 0.0:
        raise InputError("the paired t-test is undefined when every difference is the same")
    t = float(np.mean(d) / (sd / math.sqrt(n)))
    df = float(n - 1)
    return t, df, float(min(1.0, 2.0 * stats.t.sf(abs(t), df)))


def signed_rank_test(differences, *, exact: bool | None = None, correct: bool = True) -> SignedRankResult:
    """Wilcoxon signed-rank test in R's convention (``wilcox.test(d)``, two-sided).

    Parameters
    ----------
    differences : (n,) array_like of float
        Paired differences; zeros are dropped (Wilcoxon 1945, R's default).
    exact : bool, optional
        Force (True) or forbid (False) the exact p-value; by default exact when there are
        fewer than 50 non-zero differences, no ties and no zeros (R's rule). Exact with
        ties or zeros is refused, as R refuses it.
    correct : bool
        Continuity correction (0.5) of the normal approximation.

    Returns
    -------
    SignedRankResult
    """
    d = _finite_array(differences, "differences")
    zeros = bool(np.any(d == 0))
    d = d[d != 0]
    n = len(d)
    if n == 0:
        raise InputError("the signed-rank test needs at least one non-zero difference")
    ranks = stats.rankdata(np.abs(d))  # average ranks for ties
    v = float(ranks[d > 0].sum())
    total = n * (n + 1) / 2.0
    _, tie_counts = np.unique(np.abs(d), return_counts=True)
    ties = bool(np.any(tie_counts > 1))
    use_exact = (n < EXACT_LIMIT and not ties and not zeros) if exact is None else bool(exact)
    if use_exact and (ties or zeros):
        raise InputError("the exact signed-rank p-value is not defined with ties or zero differences")
    if use_exact:
        counts = _signed_rank_counts(n)
        cumulative = np.cumsum(counts) / counts.sum()
        k = int(round(v))
        # Two-sided exact p as R's psignrank: double the smaller tail, at most 1.
        lower = cumulative[k]
        upper = 1.0 - (cumulative[k - 1] if k > 0 else 0.0)
        p_value, z, p_method = min(1.0, 2.0 * min(lower, upper)), math.nan, "exact"
    else:
        centred = v - total / 2.0
        sigma = math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0 - float(np.sum(tie_counts**3 - tie_counts)) / 48.0)
        correction = 0.5 * np.sign(centred) if correct else 0.0
        z = float((centred - correction) / sigma)
        p_value, p_method = float(min(1.0, 2.0 * stats.norm.sf(abs(z)))), "normal-approximation"
    rank_biserial = float((2.0 * v - total) / total)
    return SignedRankResult(v, n, float(p_value), p_method, z, rank_biserial, ties, zeros)


def _signed_rank_counts(n: int) -> np.ndarray:
    """Number of subsets of {1..n} with each rank sum 0..n(n+1)/2 (the exact null of V)."""
    counts = np.zeros(n * (n + 1) // 2 + 1)
    counts[0] = 1.0
    for rank in range(1, n + 1):
        # Each rank is either positive (adds rank to V) or negative: polynomial product.
        counts[rank:] = counts[rank:] + counts[:-rank].copy()
    return counts


def _finite_array(values, name) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name}: contains NaN or infinite values")
    return array
