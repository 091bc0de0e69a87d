"""Motor and servo time constants and the dead time, by Gauss-Newton on the rotational rows.

Per axis the angular acceleration is the rotors' moment per unit KT times KT / I plus their
reaction torque per unit KQ times KQ / I plus a constant (eqs. 2.5.16-2.5.17); the regressors
depend on the lags through the actuator states (eqs. 2.3.4-2.3.5).  Each iteration linearises
the regressors in (log tau_motor, log tau_servo, dead time) by finite differences and solves
the augmented least squares for the linear coefficients and the lag step together.  At the
optimum the same augmented fit, jackknifed over blocks, gives the spread of the lags and of
the coefficients with their correlation: the linearised delete-a-block jackknife.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.identify.lsq import BlockSums, block_sums, solve

__all__ = ["LAG_BOUNDS", "LagFit", "fit_lags"]

#: bounds of (log tau_motor, log tau_servo, dead time) inside which a fit is accepted
LAG_BOUNDS = ((np.log(0.005), np.log(1.0)), (np.log(0.005), np.log(1.0)), (-0.01, 0.05))
_STEP = np.array([0.02, 0.02, 0.0005])
_MAX_MOVE = np.array([0.3, 0.3, 0.005])
_NAMES = ("motor time constant", "servo time constant", "dead time")


@dataclass
class LagFit:
    """The lags found and the augmented normal equations at them.

    ``theta``: (log tau_motor, log tau_servo, dead time s), the point the last
    linearisation was made at (the estimate is ``theta`` plus the fitted lag columns'
    coefficients); ``active``: which of them were fitted (no servos: no servo time
    constant); ``sums``: block sums of the stacked, axis-weighted rows on columns
    [3 coefficients per axis, one per active lag];
    ``sigma``: each axis' residual rms, rad/s^2.
    """

    theta: np.ndarray
    active: list[int]
    sums: BlockSums
    sigma: np.ndarray
    iterations: int


def _stack_axes(x_axes: list[np.ndarray], extra: np.ndarray | None, y: np.ndarray,
                sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the three axes one after the other, each divided by its sigma; columns the
    block-diagonal axis coefficients, then the ``extra`` (lag) columns."""
    n = y.shape[0]
    parts = []
    for a, xa in enumerate(x_axes):
        block = np.zeros((n, 9))
        block[:, 3 * a : 3 * a + 3] = xa
        parts.append(block / sigma[a])
    big = np.vstack(parts)
    if extra is not None:
        big = np.hstack([big, extra])
    return big, (y / sigma).T.reshape(-1)


def fit_lags(design: Callable[[np.ndarray], list[np.ndarray]], y: np.ndarray,
             blocks: np.ndarray, theta0: np.ndarray, active: list[int],
             max_iter: int = 15) -> LagFit:
    """Gauss-Newton for the lags; ``design(theta)`` gives the three axes' (n, 3) regressors
    for lags ``theta``, ``y`` the (n, 3) angular accelerations, ``blocks`` their jackknife
    block numbers.  Raises UserError when the lags leave :data:`LAG_BOUNDS`."""
    theta = np.array(theta0, dtype=float)
    sigma = np.maximum(y.std(axis=0), 1e-9)
    rows_blocks = np.tile(blocks, 3)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        x = design(theta)
        beta = [np.linalg.lstsq(xa, y[:, a], rcond=None)[0] for a, xa in enumerate(x)]
        sigma = np.maximum(np.array([np.std(y[:, a] - x[a] @ beta[a]) for a in range(3)]),
                           1e-9)
        cols = []
        for k in active:
            th = theta.copy()
            th[k] += _STEP[k]
            xh = design(th)
            cols.append(np.concatenate([(xh[a] - x[a]) @ beta[a] / _STEP[k] / sigma[a]
                                        for a in range(3)]))
        big, target = _stack_axes(x, np.column_stack(cols), y, sigma)
        sums = block_sums(big, target, rows_blocks)
        coef, _ = solve(sums.total())
        move = np.clip(coef[9:, 0], -_MAX_MOVE[active], _MAX_MOVE[active])
        if np.all(np.abs(move) < 0.05 * _STEP[active]):
            break
        theta[active] += move
        _check_bounds(theta, active)
    return LagFit(theta, list(active), sums, sigma, it)


def _check_bounds(theta: np.ndarray, active: list[int]) -> None:
    for k in active:
        lo, hi = LAG_BOUNDS[k]
        if not lo <= theta[k] <= hi:
            shown = np.exp if k < 2 else float
            raise UserError(f"{_NAMES[k]}: the fit leaves the plausible range "
                            f"({shown(lo):.3g} .. {shown(hi):.3g} s): the logs do not "
                            "determine it")
