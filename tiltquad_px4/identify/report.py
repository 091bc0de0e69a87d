"""``model identify --report DIR``: identification.json and PNG plots of the fit."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.identify.estimate import AXES, Identification
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["write_report"]

DPI = 130


def _figure(rows: int, cols: int, height: float) -> tuple[Any, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, height), dpi=DPI, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def _fit_plot(ident: Identification, path: Path, span_s: float = 20.0) -> None:
    """Measured and fitted angular acceleration per axis over the first ``span_s``."""
    s = ident.series
    sel = s["t"] <= s["t"][0] + span_s
    fig, axes = _figure(3, 1, 6.0)
    for a, ax in enumerate(axes[:, 0]):
        ax.plot(s["t"][sel], s["measured"][sel, a], lw=0.8, label="measured")
        ax.plot(s["t"][sel], s["fitted"][sel, a], lw=0.8, ls="--", label="identified model")
        ax.set_ylabel(f"{AXES[a]} acc. [rad/s^2]")
        ax.grid(True, lw=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    fig.savefig(path)


def _bv_plot(ident: Identification, base: Vehicle, path: Path) -> None:
    """The moment rows of Bv: identified (both routes, 95 % intervals) against the base."""
    nominal = linearize(base).Bv
    x = np.arange(len(ident.actuators))
    fig, axes = _figure(3, 1, 6.5)
    for a, ax in enumerate(axes[:, 0]):
        for k, (sp, lab) in enumerate(((ident.bv, "identified model"),
                                       (ident.bv_regression, "regression"))):
            ax.errorbar(x + 0.15 * (k - 0.5), sp.value[a], yerr=sp.hi[a] - sp.value[a],
                        fmt="o", ms=3, capsize=2, label=lab)
        ax.plot(x, nominal[a], "k_", ms=12, label=base.name)
        ax.set_ylabel(f"{AXES[a]} [rad/s^2/us]")
        ax.set_xticks(x, ident.actuators)
        ax.grid(True, lw=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=3)
    fig.savefig(path)


def write_report(ident: Identification, base: Vehicle, out: Path) -> list[Path]:
    """identification.json, fit.png and bv.png in ``out``; the files written."""
    from tiltquad_px4.identify.run import to_json

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot create the report folder: {exc.strerror}") from None
    files = [out / "identification.json", out / "fit.png", out / "bv.png"]
    files[0].write_text(to_json(ident), encoding="utf-8")
    _fit_plot(ident, files[1])
    _bv_plot(ident, base, files[2])
    return files
