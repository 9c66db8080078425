"""Comparing methods over seeds without distributional assumptions.

With ten seeds a method's final rewards are often bimodal (a seed solves the task or
does not), so instead of a t-test we report a bootstrap confidence interval of the
difference of means and a two-sided permutation test of it.
"""

from __future__ import annotations

import numpy as np


def _clean(x: np.ndarray | list[float]) -> np.ndarray:
    x = np.asarray(x, float)
    return x[~np.isnan(x)]


def bootstrap_diff_ci(
    a: np.ndarray | list[float],
    b: np.ndarray | list[float],
    level: float = 0.95,
    n: int = 10_000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``mean(a) - mean(b)`` (each group resampled on
    its own); NaNs are dropped, and (nan, nan) is returned if a group is empty."""
    a, b = _clean(a), _clean(b)
    if not len(a) or not len(b):
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    ma = a[rng.integers(0, len(a), (n, len(a)))].mean(1)
    mb = b[rng.integers(0, len(b), (n, len(b)))].mean(1)
    lo, hi = np.quantile(ma - mb, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def permutation_p(
    a: np.ndarray | list[float], b: np.ndarray | list[float], n: int = 20_000, seed: int = 0
) -> float:
    """Two-sided permutation test of ``mean(a) == mean(b)``: the share of random
    relabellings of the pooled values whose absolute difference of means is at least
    the observed one, ``(count + 1) / (n + 1)`` (never 0)."""
    a, b = _clean(a), _clean(b)
    if not len(a) or not len(b):
        return float("nan")
    pooled = np.concatenate([a, b])
    observed = abs(a.mean() - b.mean())
    rng = np.random.default_rng(seed)
    perm = rng.permuted(np.tile(pooled, (n, 1)), axis=1)
    diffs = np.abs(perm[:, : len(a)].mean(1) - perm[:, len(a) :].mean(1))
    return float((np.sum(diffs >= observed - 1e-12) + 1) / (n + 1))
