"""Samples of an uncertainty file's distributions: a seeded Latin hypercube or plain random
samples in the unit cube, mapped through each distribution's quantile function."""

from __future__ import annotations

import numpy as np

from .uncertainty import Uncertainty

__all__ = ["lhs_unit", "random_unit", "sample"]


def lhs_unit(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Latin hypercube in [0, 1)^d: in every dimension exactly one of the n samples
    in each stratum [k/n, (k+1)/n), placed uniformly inside it, strata paired at random."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def random_unit(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Plain random samples in [0, 1)^d."""
    return rng.random((n, d))


def sample(unc: Uncertainty, n: int, seed: int = 0, sampler: str = "lhs") -> np.ndarray:
    """``n`` samples (n, len(unc.names)) of the file's distributions, file units.
    The same seed gives the same samples."""
    if sampler not in ("lhs", "random"):
        raise ValueError(f"sampler must be 'lhs' or 'random', got {sampler!r}")
    rng = np.random.default_rng(seed)
    d = len(unc.parameters)
    u = lhs_unit(n, d, rng) if sampler == "lhs" else random_unit(n, d, rng)
    return np.column_stack([dist.ppf(u[:, j]) for j, dist in enumerate(unc.parameters)]) if d else u
