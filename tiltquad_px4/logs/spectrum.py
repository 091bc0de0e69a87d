"""Welch's power spectral density of sampled columns, in NumPy.

The vibration analysis needs one estimator, and ``scipy.signal`` costs a log report about a
second of start-up to import; this is the same estimator as ``scipy.signal.welch`` with its
defaults (periodic Hann window, half-segment overlap, each segment's mean removed, one-sided
density scaling, mean over segments), computed in the same order of operations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hann_periodic", "welch_psd"]


def hann_periodic(n: int) -> np.ndarray:
    """The periodic ("DFT-even") Hann window of ``n`` points: ``0.5 - 0.5 cos(2 pi k / n)``."""
    phase = np.linspace(-np.pi, np.pi, n + 1)
    w = np.zeros(n + 1)
    for k, a in enumerate((0.5, 0.5)):
        w += a * np.cos(k * phase)
    return w[:-1]


def welch_psd(x: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch's PSD of each column of ``x`` ``(n, m)`` sampled at ``fs`` Hz.

    Segments of ``nperseg`` samples (at most ``n``) overlapping by half, each with its mean
    removed and a periodic Hann window applied; one-sided density (unit**2/Hz).

    Returns
    -------
    f : ndarray
        Frequencies ``(nperseg // 2 + 1,)``, Hz.
    p : ndarray
        PSD ``(nperseg // 2 + 1, m)``.
    """
    x = np.asarray(x, dtype=float)
    nperseg = int(min(nperseg, x.shape[0]))
    win = hann_periodic(nperseg)
    win = win * (1 / np.sqrt(sum(win ** 2) / (1 / fs)))
    hop = nperseg - nperseg // 2
    columns = np.moveaxis(x, 0, -1)
    n_seg = (x.shape[0] - nperseg // 2) // hop
    spec = np.zeros(columns.shape[:-1] + (nperseg // 2 + 1, n_seg), dtype=complex)
    for k in range(n_seg):
        seg = columns[..., k * hop:k * hop + nperseg]
        seg = seg - np.mean(seg, -1, keepdims=True)
        spec[..., :, k] = np.fft.rfft(seg * win, n=nperseg, axis=-1)
    power = spec.real ** 2 + spec.imag ** 2
    power[..., 1:-1 if nperseg % 2 == 0 else None, :] *= 2
    return np.fft.rfftfreq(nperseg, 1 / fs), power.mean(axis=-1).T
