"""Least squares from per-block sums, and the delete-one-block jackknife for its uncertainty.

A log is cut into K contiguous blocks; every fit is a function of the blocks' summed normal
equations (X'X, X'Y, Y'Y), so leaving a block out is a subtraction.  The jackknife variance
(K - 1) / K sum (theta_-k - mean)^2 is honest about residuals that are correlated in time or
not white (Efron and Stein; blocks longer than the correlation time), which the textbook
sigma^2 (X'X)^-1 is not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["BLOCKS", "BlockSums", "Spread", "block_ids", "block_sums", "jackknife",
           "solve", "student_t95"]

#: the number of jackknife blocks
BLOCKS = 10


def block_ids(n: int, k: int = BLOCKS) -> np.ndarray:
    """Block number (0 .. k-1) of each of ``n`` rows, contiguous and about equal."""
    return np.minimum((np.arange(n) * k) // max(n, 1), k - 1)


@dataclass
class BlockSums:
    """Normal equations per block: ``gram`` (K, p, p), ``xty`` (K, p, q), ``yty`` (K, q),
    ``n`` (K,) rows."""

    gram: np.ndarray
    xty: np.ndarray
    yty: np.ndarray
    n: np.ndarray

    def total(self, leave_out: int | None = None) -> BlockSums:
        """The sums over all blocks, or all but ``leave_out`` (arrays without the K axis)."""
        def s(a: np.ndarray) -> np.ndarray:
            t = a.sum(axis=0)
            return t if leave_out is None else t - a[leave_out]
        return BlockSums(s(self.gram), s(self.xty), s(self.yty), s(self.n))


def block_sums(x: np.ndarray, y: np.ndarray, blocks: np.ndarray, k: int = BLOCKS) -> BlockSums:
    """Per-block X'X, X'Y, Y'Y of rows ``x`` (n, p) and targets ``y`` (n, q)."""
    y = y.reshape(y.shape[0], -1)
    p, q = x.shape[1], y.shape[1]
    gram = np.zeros((k, p, p))
    xty = np.zeros((k, p, q))
    yty = np.zeros((k, q))
    n = np.zeros(k)
    for b in range(k):
        sel = blocks == b
        xb, yb = x[sel], y[sel]
        gram[b] = xb.T @ xb
        xty[b] = xb.T @ yb
        yty[b] = np.einsum("ij,ij->j", yb, yb)
        n[b] = sel.sum()
    return BlockSums(gram, xty, yty, n)


def solve(s: BlockSums, cols: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (p, q) and residual sums of squares (q,) of the fit on columns ``cols``
    (all when None) of summed normal equations ``s``."""
    g, xy = (s.gram, s.xty) if cols is None else (s.gram[np.ix_(cols, cols)], s.xty[cols])
    scale = np.sqrt(np.maximum(np.diag(g), 1e-300))
    gs = g / np.outer(scale, scale)
    b = np.linalg.lstsq(gs, xy / scale[:, None], rcond=1e-12)[0] / scale[:, None]
    ssr = s.yty - np.einsum("pq,pq->q", b, xy)
    return b, ssr


@dataclass
class Spread:
    """An estimate with its jackknife standard error and 95 % interval."""

    value: np.ndarray
    se: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def student_t95(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t with ``dof`` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def jackknife(f: Callable[[int | None], np.ndarray], k: int = BLOCKS) -> Spread:
    """``f(None)`` (the estimate from every block) with the delete-one-block jackknife over
    ``f(0) .. f(k-1)``; the interval uses Student's t with k - 1 degrees of freedom."""
    full = np.asarray(f(None), dtype=float)
    reps = np.array([np.asarray(f(b), dtype=float) for b in range(k)])
    se = np.sqrt((k - 1) / k * ((reps - reps.mean(axis=0)) ** 2).sum(axis=0))
    h = student_t95(k - 1) * se
    return Spread(full, se, full - h, full + h)
