"""Statistics of a batch study, written without scipy: the standard normal's CDF and quantile
(:func:`norm_cdf`, :func:`norm_ppf`, for the truncated normal of an uncertainty file), binomial
intervals of a success probability (:func:`wilson_interval`, :func:`clopper_pearson_interval`)
and rank statistics of the drivers (:func:`rankdata`, :func:`spearman`, :func:`binned_failure_rates`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Z95", "norm_cdf", "norm_ppf", "wilson_interval", "clopper_pearson_interval", "rankdata", "spearman",
           "binned_failure_rates"]

Z95 = 1.959963984540054  # the 97.5 % quantile of the standard normal


def norm_cdf(x) -> np.ndarray:
    """Standard normal CDF."""
    x = np.asarray(x, float)
    return 0.5 * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


def norm_ppf(p) -> np.ndarray:
    """Standard normal quantile: Acklam's rational approximation (relative error
    1.2e-9) refined by two Newton steps on :func:`norm_cdf` (then to round-off)."""
    p = np.asarray(p, float)
    a = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
         -3.066479806614716e+01, 2.506628277459239e+00)
    b = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
         -1.328068155288572e+01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
         4.374664141464968e+00, 2.938163982698783e+00)
    dd = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
    pc = np.clip(p, 1e-300, 1 - 1e-16)
    q = np.where(pc < 0.5, pc, 1.0 - pc)
    tail = q < 0.02425
    r = np.sqrt(-2.0 * np.log(np.where(tail, q, 0.5)))
    xt = (((((c[0] * r + c[1]) * r + c[2]) * r + c[3]) * r + c[4]) * r + c[5]) / \
        ((((dd[0] * r + dd[1]) * r + dd[2]) * r + dd[3]) * r + 1.0)
    s = q - 0.5
    t = s * s
    xc = (((((a[0] * t + a[1]) * t + a[2]) * t + a[3]) * t + a[4]) * t + a[5]) * s / \
        (((((b[0] * t + b[1]) * t + b[2]) * t + b[3]) * t + b[4]) * t + 1.0)
    x = np.where(tail, xt, xc)  # x is the quantile of q (<= 0.5): negative
    x = np.where(pc < 0.5, x, -x)
    for _ in range(2):
        x = x - (norm_cdf(x) - pc) * math.sqrt(2 * math.pi) * np.exp(0.5 * x * x)
    return np.where(p <= 0, -np.inf, np.where(p >= 1, np.inf, x))


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (95 % for the default z)."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p), summed in logs."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    i = np.arange(k + 1)
    logc = math.lgamma(n + 1) - np.array([math.lgamma(j + 1) + math.lgamma(n - j + 1) for j in i])
    terms = logc + i * math.log(p) + (n - i) * math.log1p(-p)
    mx = terms.max()
    return float(min(1.0, math.exp(mx) * np.sum(np.exp(terms - mx))))


def _bisect(f, lo=0.0, hi=1.0, iters=200) -> float:
    """Root of a decreasing f on [lo, hi] (f(lo) > 0 > f(hi))."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


def clopper_pearson_interval(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval: lower L with P(X >= k | L) = alpha/2, upper U
    with P(X <= k | U) = alpha/2 (L = 0 for k = 0, U = 1 for k = n)."""
    if n <= 0:
        return (0.0, 1.0)
    lo = 0.0 if k == 0 else _bisect(lambda p: alpha / 2 - (1.0 - _binom_cdf(k - 1, n, p)))
    hi = 1.0 if k == n else _bisect(lambda p: _binom_cdf(k, n, p) - alpha / 2)
    return (lo, hi)


def rankdata(x) -> np.ndarray:
    """Ranks 1..n, ties given their average rank (NaN ranks as +inf: the worst)."""
    x = np.nan_to_num(np.asarray(x, float), nan=np.inf)
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    ranks = np.empty(len(x))
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def spearman(x, y) -> float:
    """Spearman rank correlation: the Pearson correlation of the ranks (ties averaged).
    NaN when either has no spread."""
    rx, ry = rankdata(x), rankdata(y)
    if len(rx) < 2:
        return float("nan")
    dx, dy = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt(float(np.sum(dx * dx) * np.sum(dy * dy)))
    return float(np.sum(dx * dy) / den) if den > 0 else float("nan")


def binned_failure_rates(x, failed, bins: int = 5) -> np.ndarray:
    """Failure rate in each of ``bins`` equal-count bins of x (sorted by x; ties in run order).

    Its range (max - min) is the sensitivity index of :func:`report`: unlike a rank
    correlation it sees a parameter that fails runs at both ends of its range.
    """
    x, f = np.asarray(x, float), np.asarray(failed, float)
    n = len(x)
    if n < bins:
        return np.full(bins, np.nan)
    order = np.argsort(x, kind="mergesort")
    which = np.arange(n) * bins // n
    return np.array([f[order[which == b]].mean() for b in range(bins)])
